"""Case files: loading, defaults, and one clear error per kind of mistake."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from conftest import CASE_2D, CASE_3D, CASES, case_id, load_shipped
from rsmps import CaseError, RsmpsError
from rsmps.case import load_case
from rsmps.case_schema import HARMONIC, SCHEMA, schema_rows
from rsmps.geometry import build_tank, count_particles
from rsmps.run import create_simulation


def replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def test_valid_case_loads_with_defaults(write_case):
    case = load_case(write_case(CASE_2D))
    assert case.name == "box 2d"
    assert case.dimension == 2
    assert case.tank.size == (0.4, 0.3) and case.tank.closed
    assert case.fluid.depth == 0.1 and case.fluid.blocks is None
    assert (case.fluid.density, case.fluid.viscosity, case.fluid.gravity) == (1000.0, 1.01e-6, 9.81)
    assert case.time.step == 5e-4 and case.time.end == 0.5 and case.time.steps == 1000
    for name, key in SCHEMA["solver"].items():
        assert getattr(case.solver, name) == key.default
    (probe,) = case.probes
    assert probe.normal == (1.0, 0.0)  # inward normal of the left wall
    assert probe.radius == pytest.approx(2.1 * 0.01) and probe.diameter == 0.005
    assert case.output.probe_rate == pytest.approx(1 / 5e-4)
    assert case.output.snapshot_interval == 0.0


def test_name_defaults_to_file_stem(write_case):
    case = load_case(write_case(replace(CASE_3D, 'name = "box 3d"\n', ""), name="my_tank.toml"))
    assert case.name == "my_tank"


def test_case_error_is_a_value_error_and_an_rsmps_error():
    assert issubclass(CaseError, ValueError) and issubclass(CaseError, RsmpsError)


def test_unknown_key_is_named_with_the_allowed_keys(write_case):
    path = write_case(replace(CASE_2D, "depth = 0.1", "dept = 0.1"))
    with pytest.raises(CaseError) as e:
        load_case(path)
    msg = str(e.value)
    assert str(path) in msg and "fluid.dept" in msg and "depth" in msg and "\n" not in msg


def test_unknown_section_is_named(write_case):
    with pytest.raises(CaseError, match=r"unknown section \[motions\]"):
        load_case(write_case(CASE_2D + "\n[motions]\nsway = 1.0\n"))


def test_unknown_probe_key_is_named_with_its_index(write_case):
    with pytest.raises(CaseError, match=r"probes\[0\]\.colour"):
        load_case(write_case(CASE_2D + 'colour = "red"\n'))


def test_unknown_block_key_is_named(write_case):
    text = replace(
        CASE_2D, "depth = 0.1", "blocks = [{ min = [-0.2, 0.0], max = [0, 0.1], z = 1 }]"
    )
    with pytest.raises(CaseError, match=r"fluid\.blocks\[0\]\.z"):
        load_case(write_case(text))


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        ("spacing = 0.01", 'spacing = "0.01"', "particles.spacing", "expected a number"),
        ("[fluid]\n", "[fluid]\ndensity = true\n", "fluid.density", "expected a number"),
        ("dimension = 2", "dimension = 2.0", "case.dimension", "expected 2 or 3"),
        ("closed = true", "closed = 1", "tank.closed", "expected true or false"),
        ("size = [0.4, 0.3]", "size = [0.4, 0.3, 0.2]", "tank.size", "expected a list of 2"),
        ("size = [0.4, 0.3]", 'size = [0.4, "x"]', "tank.size[1]", "expected a number"),
        ('name = "P1"', "name = 1", "probes[0].name", "expected a string"),
        ("end = 0.5", "end = nan", "time.end", "finite"),
    ],
)
def test_wrong_type_names_key_value_and_type(write_case, old, new, key, expected):
    with pytest.raises(CaseError) as e:
        load_case(write_case(replace(CASE_2D, old, new)))
    msg = str(e.value)
    assert f"{key} = " in msg and expected in msg, msg


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ("[particles]\nspacing = -0.01", "particles.spacing"),
        ("[time]\nstep = 0.0\nend = 0.5", "time.step"),
        ("[time]\nend = -1.0", "time.end"),
        ("[time]\nstep = 1.0\nend = 0.5", "time.step"),
        ("[solver]\nsurface_n_low = 0.0", "solver.surface_n_low"),
        ("[solver]\nsurface_n_high = 1.2", "solver.surface_n_high"),
        ("[solver]\nsurface_n_low = 0.97\nsurface_n_high = 0.9", "solver.surface_n_low"),
        ("[solver]\npcg_tolerance = 0.0", "solver.pcg_tolerance"),
        ("[solver]\npcg_max_iterations = 0", "solver.pcg_max_iterations"),
        ('[solver]\npreconditioner = "ilu"', "solver.preconditioner"),
        ("[solver]\ncollision_distance = 1.5", "solver.collision_distance"),
        ("[solver]\ncollision_distance = 1.0", "solver.collision_distance"),
        ("[solver]\nre_laplacian = 1.0", "solver.re_laplacian"),
        ("[solver]\ncourant_max = inf", "solver.courant_max"),
        ("[solver]\ncompressibility = nan", "solver.compressibility"),
        ("[solver]\nre_laplacian = 0.9", "solver.re_laplacian"),
        ("[fluid]\ndepth = 0.1\nviscosity = -1e-6", "fluid.viscosity"),
        ("[output]\nprobe_rate = 4000.0", "output.probe_rate"),
        ("[tank]\nsize = [0.4, -0.3]", "tank.size[1]"),
    ],
)
def test_out_of_range_names_the_key(write_case, extra, key):
    # Replace the section the extra text redefines, keeping the rest of the case.
    section = extra.split("\n", 1)[0]
    lines, out, skip = CASE_2D.splitlines(), [], False
    for line in lines:
        if line.startswith("["):
            skip = line == section
        if not skip:
            out.append(line)
    with pytest.raises(CaseError) as e:
        load_case(write_case("\n".join(out) + "\n" + extra + "\n"))
    assert f"{key} = " in str(e.value), str(e.value)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("solver.collision_distance", 0.0),
        ("solver.wall_clearance", 0.0),
        ("solver.surface_n_low", 0.97),
        ("solver.re_laplacian", 6.0),
    ],
)
def test_the_ends_of_a_range_the_core_takes_are_taken(write_case, key, value):
    """A value the core's parameter table accepts passes the case check, and the core takes
    it: 0 switches the collision and the wall guard off; surface_n_low may equal
    surface_n_high."""
    case = load_case(write_case(CASE_2D), set={key: value})
    sim = create_simulation(case, build_tank(case))
    assert sim.n_particles > 0


def test_missing_required_key_is_named(write_case):
    with pytest.raises(CaseError, match=r"particles\.spacing is required"):
        load_case(write_case(replace(CASE_2D, "spacing = 0.01", "")))


def test_invalid_toml_is_a_case_error(write_case):
    with pytest.raises(CaseError, match="invalid TOML"):
        load_case(write_case(CASE_2D + "\nthis is not toml\n"))


def test_probe_off_the_wall_is_rejected(write_case):
    with pytest.raises(CaseError) as e:
        load_case(write_case(replace(CASE_2D, "[-0.2, 0.05]", "[-0.1, 0.05]")))
    assert "probes[0].position" in str(e.value) and "not on a tank wall" in str(e.value)


def test_a_sensor_face_is_positive_and_no_larger_than_the_tank(write_case):
    faced = replace(CASE_2D, "position = [-0.2, 0.05]", "position = [-0.2, 0.05]\ndiameter = 0.02")
    assert load_case(write_case(faced)).probes[0].diameter == 0.02
    for bad, why in (("0.0", "must be > 0"), ("0.5", "at most the tank's largest size, 0.4 m")):
        text = faced.replace("diameter = 0.02", f"diameter = {bad}")
        with pytest.raises(CaseError, match=f"probes\\[0\\]\\.diameter = {bad}.*{why}"):
            load_case(write_case(text))


@pytest.mark.parametrize("name", [".", "..", ".hidden", "-x"])
def test_a_probe_name_begins_with_a_letter_digit_or_underscore(write_case, name):
    """A probe is an HDF5 group of results.h5: "." and ".." name no group of their own (a probe
    named "." crashed the writer after results.h5 was opened; issue 22 item 5)."""
    with pytest.raises(CaseError, match=r"probes\[0\]\.name = .*begin with a letter"):
        load_case(write_case(replace(CASE_2D, 'name = "P1"', f'name = "{name}"')))


def test_probe_outside_the_tank_is_rejected(write_case):
    with pytest.raises(CaseError, match="not on a tank wall"):
        load_case(write_case(replace(CASE_2D, "[-0.2, 0.05]", "[-0.2, 0.5]")))


def test_probe_within_half_a_spacing_of_the_wall_is_accepted(write_case):
    case = load_case(write_case(replace(CASE_2D, "[-0.2, 0.05]", "[-0.196, 0.05]")))
    assert case.probes[0].position == (-0.196, 0.05)  # not snapped


def test_probe_on_the_roof_of_a_closed_tank_faces_down(write_case):
    case = load_case(write_case(replace(CASE_2D, "[-0.2, 0.05]", "[0.0, 0.3]")))
    assert case.probes[0].normal == (0.0, -1.0)


def test_probe_on_the_missing_roof_of_an_open_tank_is_rejected(write_case):
    text = replace(
        replace(CASE_2D, "[-0.2, 0.05]", "[0.0, 0.3]"), "closed = true", "closed = false"
    )
    with pytest.raises(CaseError, match="not on a tank wall"):
        load_case(write_case(text))


def test_unknown_probe_kind_names_the_kinds(write_case):
    with pytest.raises(CaseError) as e:
        load_case(write_case(replace(CASE_2D, 'kind = "pressure"', 'kind = "velocity"')))
    msg = str(e.value)
    assert "probes[0].kind" in msg and "pressure, elevation, force" in msg


def test_probe_normal_is_normalised_and_must_point_inwards(write_case):
    case = load_case(write_case(CASE_2D + "normal = [2.0, 0.0]\n"))
    assert case.probes[0].normal == (1.0, 0.0)
    with pytest.raises(CaseError, match=r"probes\[0\]\.normal.*into the tank"):
        load_case(write_case(CASE_2D + "normal = [-1.0, 0.0]\n"))


def test_probe_in_a_corner_needs_a_normal(write_case):
    corner = replace(CASE_2D, "[-0.2, 0.05]", "[-0.2, 0.0]")
    with pytest.raises(CaseError, match="give probes"):
        load_case(write_case(corner))
    case = load_case(write_case(corner + "normal = [1.0, 1.0]\n"))
    assert case.probes[0].normal == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))


def test_duplicate_probe_names_are_rejected(write_case):
    second = '\n[[probes]]\nname = "P1"\nkind = "pressure"\nposition = [0.2, 0.05]\n'
    with pytest.raises(CaseError, match="duplicate probe name"):
        load_case(write_case(CASE_2D + second))


def test_fluid_deeper_than_the_tank_is_rejected(write_case):
    with pytest.raises(CaseError, match=r"fluid\.depth = 0\.5.*outside the tank"):
        load_case(write_case(replace(CASE_2D, "depth = 0.1", "depth = 0.5")))


def test_fluid_block_outside_the_tank_is_rejected(write_case):
    text = replace(CASE_2D, "depth = 0.1", "blocks = [{ min = [-0.3, 0.0], max = [0.0, 0.1] }]")
    with pytest.raises(CaseError, match=r"fluid\.blocks\[0\].*outside the tank"):
        load_case(write_case(text))


def test_fluid_needs_depth_xor_blocks(write_case):
    both = replace(
        CASE_2D, "depth = 0.1", "depth = 0.1\nblocks = [{ min = [0, 0], max = [0.1, 0.1] }]"
    )
    with pytest.raises(CaseError, match="exactly one of"):
        load_case(write_case(both))
    with pytest.raises(CaseError, match="exactly one of"):
        load_case(write_case(replace(CASE_2D, "depth = 0.1", "")))


def test_too_few_particles_names_the_spacing(write_case):
    with pytest.raises(CaseError, match=r"particles\.spacing = 0\.1\b.*fluid particles"):
        load_case(write_case(CASE_2D), spacing=0.1)


def test_too_many_particles_names_the_spacing(write_case):
    with pytest.raises(CaseError, match=r"particles\.spacing = 0\.0002.*GiB"):
        load_case(write_case(CASE_3D), spacing=0.0002)


def test_short_overrides_replace_keys_and_move_derived_defaults(write_case):
    case = load_case(write_case(CASE_2D), spacing=0.005, end=1.0, step=None)
    assert case.spacing == 0.005 and case.time.end == 1.0 and case.time.step == 5e-4
    assert case.probes[0].radius == pytest.approx(2.1 * 0.005)


def test_dotted_overrides_are_validated_like_the_file(write_case):
    path = write_case(CASE_2D)
    case = load_case(path, set={"time.end": 2.0, "solver.preconditioner": "jacobi"})
    assert case.time.end == 2.0 and case.solver.preconditioner == "jacobi"
    with pytest.raises(CaseError, match=r"time\.end = \"x\" \(from override\): expected a number"):
        load_case(path, set={"time.end": "x"})
    with pytest.raises(CaseError, match="cannot override 'time.ending'"):
        load_case(path, set={"time.ending": 1.0})
    with pytest.raises(CaseError, match="unknown override 'spacin'"):
        load_case(path, spacin=0.01)


def test_to_json_holds_every_resolved_key(write_case):
    case = load_case(write_case(CASE_2D))
    data = json.loads(case.to_json())
    for section, keys in SCHEMA.items():
        if section == "probes":
            assert set(data["probes"][0]) == set(keys) - {"wall"}
            continue
        if section in ("motion", "obstacles"):
            assert section not in data, "absent when the case has none"
            continue
        missing = set(keys) - set(data[section]) - {"blocks"}
        assert not missing, (section, missing)
    assert data["solver"]["re_laplacian"] == 2.1
    assert data["output"]["probe_rate"] == pytest.approx(2000.0)


def test_resolved_case_written_back_loads_to_the_same_case(write_case):
    case = load_case(write_case(CASE_2D))
    toml = _to_toml(case.to_dict())
    again = load_case(write_case(toml, name="again.toml"))
    assert again.to_dict() == case.to_dict()


def test_every_key_in_the_schema_table_has_a_meaning():
    rows = schema_rows()
    assert len(rows) == sum(len(k) for k in SCHEMA.values()) + len(HARMONIC)
    assert all(meaning for *_, meaning in rows)


@pytest.mark.parametrize("path", CASES, ids=[case_id(p) for p in CASES])
def test_every_case_file_loads(path: Path):
    case = load_shipped(path)
    assert case.probes, "every shipped case has at least one probe"
    assert case.source and case.description


def _to_toml(data: dict) -> str:
    """A minimal TOML writer for the shapes of `Case.to_dict()`."""

    def value(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    out = []
    for section, table in data.items():
        if section in ("probes", "obstacles"):
            for item in table:
                out.append(f"[[{section}]]")
                out += [f"{k} = {value(v)}" for k, v in item.items()]
            continue
        out.append(f"[{section}]")
        out += [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"


GAUGE = '\n[[probes]]\nname = "W1"\nkind = "elevation"\nposition = [0.1]\n'
FORCE = '\n[[probes]]\nname = "F1"\nkind = "force"\nwall = "x+"\n'


def test_elevation_and_force_probes_resolve(write_case):
    case = load_case(write_case(CASE_2D + GAUGE + FORCE))
    _, gauge, force = case.probes
    assert (gauge.kind, gauge.position, gauge.normal) == ("elevation", (0.1,), ())
    assert gauge.radius == pytest.approx(1.2 * 0.01)
    assert (force.kind, force.wall, force.position, force.radius) == ("force", "x+", (), None)
    assert force.axis_side(2) == (0, 1)
    data = case.to_dict()["probes"]
    assert data[1] == {"name": "W1", "kind": "elevation", "position": [0.1], "radius": 0.012}
    assert data[2] == {"name": "F1", "kind": "force", "wall": "x+"}


@pytest.mark.parametrize(
    ("wall", "dim", "axis_side"),
    [("x-", 3, (0, -1)), ("y+", 3, (1, 1)), ("z-", 3, (2, -1)), ("z+", 2, (1, 1))],
)
def test_force_probe_axis_and_side(write_case, wall, dim, axis_side):
    base = CASE_2D if dim == 2 else CASE_3D
    case = load_case(write_case(base + FORCE.replace('"x+"', f'"{wall}"')))
    assert case.probes[-1].axis_side(dim) == axis_side


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (FORCE.replace('"x+"', '"y+"'), r"probes\[1\]\.wall = \"y\+\": no such wall in this 2D"),
        (FORCE.replace('"x+"', '"up"'), r"probes\[1\]\.wall = \"up\": expected one of"),
        (FORCE + "position = [0.2, 0.05]\n", r"probes\[1\]\.position is not a key of a force"),
        (FORCE.replace('wall = "x+"\n', ""), r"probes\[1\]\.wall is required"),
        (GAUGE + "normal = [1.0, 0.0]\n", r"probes\[1\]\.normal is not a key of a elevation"),
        (
            GAUGE.replace("[0.1]", "[0.1, 0.0]"),
            r"probes\[1\]\.position = .*list of 1 numbers \[x\]",
        ),
        (GAUGE.replace("[0.1]", "[0.2]"), r"wave gauge 'W1' is not inside the tank"),
    ],
)
def test_bad_elevation_and_force_probes_are_named(write_case, extra, needle):
    with pytest.raises(CaseError, match=needle):
        load_case(write_case(CASE_2D + extra))


def test_force_probe_on_the_missing_roof_is_rejected(write_case):
    text = CASE_2D.replace("closed = true", "closed = false") + FORCE.replace('"x+"', '"z+"')
    with pytest.raises(CaseError, match="open tank; one of x-, x\\+, z-"):
        load_case(write_case(text))


OBSTACLE_2D = "\n[[obstacles]]\nmin = [0.05, 0.0]\nmax = [0.1, 0.04]\n"


def test_pressure_probe_on_an_obstacle_face_gets_its_outward_normal(write_case):
    face = CASE_2D + OBSTACLE_2D + '\n[[probes]]\nname = "O1"\nkind = "pressure"\n'
    case = load_case(write_case(face + "position = [0.05, 0.02]\n"))
    assert case.probes[-1].normal == (-1.0, 0.0)
    case = load_case(write_case(face + "position = [0.08, 0.043]\n"))
    assert case.probes[-1].normal == (0.0, 1.0)
    with pytest.raises(CaseError, match="not on a tank wall or an obstacle face"):
        load_case(write_case(face + "position = [0.0, 0.02]\n"))


def test_wave_gauge_over_an_obstacle_is_rejected(write_case):
    text = CASE_2D + OBSTACLE_2D + GAUGE.replace("[0.1]", "[0.07]")
    with pytest.raises(CaseError, match=r"probes\[1\]\.position.*over obstacles\[0\]"):
        load_case(write_case(text))


@pytest.mark.parametrize(
    ("box", "needle"),
    [
        ("min = [0.15, 0.0]\nmax = [0.25, 0.04]", "overlaps the tank walls"),
        ("min = [0.05, -0.01]\nmax = [0.1, 0.04]", "overlaps the tank walls"),
        ("min = [0.1, 0.0]\nmax = [0.05, 0.04]", "min must be below max"),
        ("min = [0.05, 0.0]\nmax = [0.053, 0.04]", "thinner than one particles.spacing"),
        ("min = [0.05, 0.0]\nmax = [0.1, 0.04]\nheight = 1", r"unknown key obstacles\[0\]\.height"),
        ("min = [0.05, 0.0]", r"obstacles\[0\]\.max is required"),
    ],
)
def test_bad_obstacles_are_named(write_case, box, needle):
    with pytest.raises(CaseError, match=needle):
        load_case(write_case(CASE_2D + f"\n[[obstacles]]\n{box}\n"))


def test_obstacle_flush_with_a_wall_is_allowed(write_case):
    flush = "\n[[obstacles]]\nmin = [-0.2, 0.0]\nmax = [-0.1, 0.03]\n"
    case = load_case(write_case(CASE_2D + flush))
    assert case.obstacles[0].min == (-0.2, 0.0)
    assert count_particles(case) == build_tank(case).counts()


def test_pressure_probe_buried_in_an_obstacle_is_rejected(write_case):
    flush = "\n[[obstacles]]\nmin = [-0.2, 0.0]\nmax = [-0.1, 0.08]\n"
    with pytest.raises(CaseError, match=r"probe 'P1' is inside obstacles\[0\]"):
        load_case(write_case(CASE_2D + flush))  # P1 on the wall x = -0.2 behind the box


BLOCK = "\n[fluid]\nblocks = [{ min = [-0.3, 0.0], max = [0.0, 0.1] }]\n"


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("depth = 0.1", "depth = 0.1\ndept = 0.2"), "unknown key fluid.dept = 0.2"),
        (("[fluid]", "[fluids]\nx = 1\n[fluid]"), "unknown section [fluids] = { x = 1 }"),
        (('kind = "pressure"', 'kind = "pressure"\nradiu = 0.1'), "probes[0].radiu = 0.1"),
        (("spacing = 0.01", 'spacing = "fine"'), 'particles.spacing = "fine": expected a number'),
        (("closed = true", "closed = 1"), "tank.closed = 1: expected true or false"),
        (("depth = 0.1", "depth = 0.1\ndensity = -5"), "fluid.density = -5: must be > 0"),
        (("[time]", "[solver]\nre_laplacian = 7.0\n[time]"), "solver.re_laplacian = 7.0: must be"),
        (("[time]", '[solver]\npreconditioner = "ilu"\n[time]'), 'preconditioner = "ilu"'),
        (("[-0.2, 0.05]", "[0.5, 0.05]"), "probes[0].position = [0.5, 0.05]: probe 'P1' is not"),
        (("depth = 0.1", "depth = 0.5"), "fluid.depth = 0.5: fluid outside the tank"),
        (
            ("[fluid]\ndepth = 0.1", BLOCK),
            "fluid.blocks[0] = { min = [-0.3, 0.0], max = [0.0, 0.1]",
        ),
        (("end = 0.5", "end = 0.5\nstep = 1e-12"), "time.step = 1e-12: gives 5e+11 steps"),
        (("spacing = 0.01", "spacing = 1e-300"), "particles.spacing = 1e-300: gives the walls"),
        (("size = [0.4, 0.3]", "size = [1e300, 1e300]"), "particles.spacing = 0.01: gives the"),
    ],
)
def test_errors_name_the_file_the_key_and_the_value(write_case, edit, needle):
    path = write_case(replace(CASE_2D, *edit))
    with pytest.raises(CaseError) as e:
        load_case(path)
    message = str(e.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert needle in message


def test_gauge_outside_the_tank_names_the_value(write_case):
    gauge = '\n[[probes]]\nname = "W"\nkind = "elevation"\nposition = [0.25]\n'
    with pytest.raises(
        CaseError, match=r"probes\[1\]\.position = \[0\.25\]: wave gauge 'W' is not"
    ):
        load_case(write_case(CASE_2D + gauge))


def test_a_huge_tank_is_rejected_before_any_array_is_built(write_case, monkeypatch):
    """1e6 m at 1 mm would be 1e9 nodes per axis: the bound is checked from the numbers alone."""
    import rsmps.geometry

    def no_arrays(*args, **kwargs):
        raise AssertionError("count_particles called for a case that cannot fit in memory")

    monkeypatch.setattr(rsmps.geometry, "count_particles", no_arrays)
    huge = replace(replace(CASE_3D, "[0.2, 0.1, 0.15]", "[1e6, 1e6, 10.0]"), "0.01", "0.001")
    with pytest.raises(CaseError, match=r"particles\.spacing = 0\.001: gives the walls at least"):
        load_case(write_case(huge))
    obstacle = CASE_3D + "\n[[obstacles]]\nmin = [-0.05, -0.05, 0.0]\nmax = [0.05, 0.05, 0.1]\n"
    monkeypatch.setattr("rsmps.case_schema.MAX_MEMORY_BYTES", 1200 * 1024)  # walls 1,008 fit
    with pytest.raises(
        CaseError, match=r"obstacles\[0\] = \[-0\.05, -0\.05, 0\.0\]: holds 1,331 particles"
    ):
        load_case(write_case(obstacle))


def test_nested_overrides_reach_harmonics_and_probes(write_case):
    text = CASE_2D + "\n[motion]\nsway = { amplitude = 0.005, omega = 8.0 }\n"
    case = load_case(
        write_case(text), set={"motion.sway.amplitude": 0.01, "probes[0].radius": 0.03}
    )
    assert case.motion is not None and case.motion.harmonics[0].amplitude == 0.01
    assert case.motion.harmonics[0].omega == 8.0 and case.probes[0].radius == 0.03
    with pytest.raises(CaseError, match=r"motion\.sway\.omega = -1\.0 \(from override\)"):
        load_case(write_case(text), set={"motion.sway.omega": -1.0})
    with pytest.raises(CaseError, match=r"motion\.heave = \{ amplitude = 0\.01 \} \(from override"):
        load_case(write_case(text), set={"motion.heave.amplitude": 0.01})
    with pytest.raises(CaseError, match=r"probes\[0\]\.radius = 0 \(from override\): must be > 0"):
        load_case(write_case(text), set={"probes[0].radius": 0})


def test_a_file_that_is_not_utf8_is_a_case_error(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b'[case]\nname = "\xff\xfe"\n')
    with pytest.raises(CaseError, match="not a text file in UTF-8"):
        load_case(path)


# Malformed inputs of the kinds tests/test_fuzz_case.py generates.


def test_probe_kind_that_is_not_a_string_is_a_case_error(write_case):
    """`kind = []` (an unhashable list) is an unknown probe kind named by its key, not a
    TypeError."""
    with pytest.raises(CaseError, match=r"probes\[0\]\.kind = \[\]: unknown probe kind"):
        load_case(write_case(replace(CASE_2D, 'kind = "pressure"', "kind = []")))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("depth = 0.1", 'depth = 0.1\n"0\\n" = false'), r'unknown key fluid."0\n" = false'),
        (('name = "box 2d"', 'name = { "a\\nb" = 1 }'), r'case.name = { "a\nb" = 1 }'),
        (('name = "P1"', 'name = "P1\\n"'), r'probes[0].name = "P1\n": use letters'),
    ],
)
def test_keys_and_values_with_newlines_stay_on_one_line(write_case, edit, needle):
    """A quoted TOML key or a value with a newline stays on the message's one line (and "P1\\n"
    fails the probe-name check)."""
    with pytest.raises(CaseError) as e:
        load_case(write_case(replace(CASE_2D, *edit)))
    assert "\n" not in str(e.value) and needle in str(e.value)


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ('"bad\\u0000path.csv"', "cannot read"),
        ('"~no_such_user_rsmps/m.csv"', "motion.table"),
        ('"binary.csv"', "cannot read"),
    ],
)
def test_unreadable_motion_tables_are_case_errors(write_case, tmp_path, table, needle):
    """A NUL in the path (ValueError), an unknown ~user (RuntimeError) and a file that is not
    UTF-8 (UnicodeDecodeError) are CaseErrors, not tracebacks."""
    (tmp_path / "binary.csv").write_bytes(b"t,x\n0,\xff\xfe\n")
    text = CASE_2D + f"\n[motion]\ntable = {table}\n"
    with pytest.raises(CaseError, match=needle):
        load_case(write_case(text))
