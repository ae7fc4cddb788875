"""The [motion] section: schema, errors, the table file, and the arguments handed to the core."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import CASE_2D, CASE_3D
from rsmps import CaseError
from rsmps.case import load_case

TABLE = "t,x,pitch\n0.0,0.0,0.0\n0.25,0.01,1.0\n0.5,0.0,2.0\n0.75,-0.01,1.0\n"


def with_motion(base: str, motion: str) -> str:
    return base + "\n[motion]\n" + motion + "\n"


def test_harmonics_resolve_with_defaults_and_period(write_case):
    text = with_motion(
        CASE_3D,
        "sway = { amplitude = 0.02, omega = 5.82 }\n"
        "surge = { amplitude = 0.01, period = 2.0, phase = 90.0, ramp = 0.5 }\n"
        "roll = { amplitude = 3.0, omega = 2.0 }",
    )
    motion = load_case(write_case(text)).motion
    assert motion is not None and motion.table is None and motion.pivot == (0.0, 0.0, 0.0)
    sway, surge, roll = motion.harmonics
    assert (sway.dof, sway.amplitude, sway.omega, sway.phase, sway.ramp) == (
        "sway",
        0.02,
        5.82,
        0.0,
        0.0,
    )
    assert surge.omega == pytest.approx(math.pi) and surge.phase == 90.0 and surge.ramp == 0.5
    assert roll.amplitude == 3.0  # deg, as written


def test_core_harmonics_are_si_and_radians(write_case):
    text = with_motion(
        CASE_3D,
        "surge = { amplitude = 0.01, period = 2.0, phase = 90.0, ramp = 0.5 }\n"
        "yaw = { amplitude = 3.0, omega = 2.0, phase = -45.0 }\n"
        "pivot = [0.0, 0.0, 0.1]",
    )
    harmonics, table, pivot = load_case(write_case(text)).motion.core_arguments()
    assert table is None and pivot == [0.0, 0.0, 0.1]
    surge, yaw = harmonics
    assert surge == {
        "dof": "surge",
        "amplitude": 0.01,  # m: translations are not converted
        "omega": pytest.approx(math.pi),
        "phase": pytest.approx(math.pi / 2),
        "ramp": 0.5,
    }
    assert yaw["amplitude"] == pytest.approx(math.radians(3.0))
    assert yaw["phase"] == pytest.approx(-math.pi / 4)


def test_table_is_read_and_handed_over_in_radians(write_case):
    write_case(TABLE, name="motion.csv")
    text = with_motion(replace_end(CASE_2D, 0.75), 'table = "motion.csv"')
    case = load_case(write_case(text))
    assert case.motion.table.columns == (("t", "t"), ("x", "x"), ("pitch", "pitch"))
    harmonics, table, pivot = case.motion.core_arguments()
    assert harmonics == [] and pivot == [0.0, 0.0]
    assert set(table) == {"time", "x", "pitch"}
    np.testing.assert_array_equal(table["time"], [0.0, 0.25, 0.5, 0.75])
    np.testing.assert_array_equal(table["x"], [0.0, 0.01, 0.0, -0.01])
    np.testing.assert_allclose(table["pitch"], np.radians([0.0, 1.0, 2.0, 1.0]))


def test_table_columns_map_and_scale_flips_a_sign(write_case):
    write_case("time_s,angle_deg,unused\n0,0,9\n1,2.0,9\n", name="m.csv")
    text = with_motion(
        replace_end(CASE_2D, 1.0),
        'table = "m.csv"\ntable_columns = { t = "time_s", pitch = "angle_deg" }\n'
        "table_scale = { pitch = -1.0 }",
    )
    case = load_case(write_case(text))
    assert case.motion.table.columns == (("t", "time_s"), ("pitch", "angle_deg"))
    _, table, _ = case.motion.core_arguments()
    assert set(table) == {"time", "pitch"}
    np.testing.assert_allclose(table["pitch"], [0.0, -math.radians(2.0)])


def test_table_path_is_relative_to_the_case_file(tmp_path, write_case):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "m.csv").write_text(TABLE)
    text = with_motion(replace_end(CASE_2D, 0.5), 'table = "data/m.csv"')
    case = load_case(write_case(text))
    assert case.motion.table.path == tmp_path / "data" / "m.csv"


def test_rsmps_data_prefix_is_expanded_from_the_environment(tmp_path, write_case, monkeypatch):
    (tmp_path / "ref" / "set").mkdir(parents=True)
    (tmp_path / "ref" / "set" / "m.csv").write_text(TABLE)
    monkeypatch.setenv("RSMPS_DATA", str(tmp_path / "ref"))
    text = with_motion(replace_end(CASE_2D, 0.5), 'table = "${RSMPS_DATA}/set/m.csv"')
    case = load_case(write_case(text))
    assert case.motion.table.path == tmp_path / "ref" / "set" / "m.csv"
    assert case.motion.table.file == "${RSMPS_DATA}/set/m.csv"


def test_rsmps_data_defaults_to_the_shared_data_beside_the_repo():
    from rsmps.case_schema import default_data_dir

    assert default_data_dir() == Path(__file__).resolve().parents[1].parent / "shared" / "data"


def test_rsmps_data_unset_in_an_installed_wheel_is_one_line_saying_to_set_it(
    tmp_path, write_case, monkeypatch
):
    import rsmps.motion_table
    from rsmps.case_schema import default_data_dir

    installed = tmp_path / "venv" / "lib" / "python3.11" / "site-packages" / "rsmps"
    installed.mkdir(parents=True)
    (tmp_path / "venv" / "lib" / "pyproject.toml").write_text("")  # not a checkout's python/
    assert default_data_dir(installed) is None
    monkeypatch.delenv("RSMPS_DATA", raising=False)
    monkeypatch.setattr(rsmps.motion_table, "default_data_dir", lambda: default_data_dir(installed))
    text = with_motion(replace_end(CASE_2D, 0.5), 'table = "${RSMPS_DATA}/set/m.csv"')
    with pytest.raises(
        CaseError, match=r"motion\.table = .*RSMPS_DATA is not set .*set RSMPS_DATA"
    ):
        load_case(write_case(text))


@pytest.mark.parametrize(
    ("motion", "needle"),
    [
        ("sway = { amplitude = 0.02, omega = 5.0, period = 1.0 }", "exactly one of omega"),
        ("sway = { amplitude = 0.02 }", "exactly one of omega"),
        ("sway = { omega = 5.0 }", r"motion\.sway\.amplitude is required"),
        ("sway = { amplitude = 0.02, omega = -5.0 }", r"motion\.sway\.omega = -5\.0"),
        ("sway = { amplitude = 0.02, omega = 5.0, ramp = -1.0 }", r"motion\.sway\.ramp"),
        (
            "sway = { amplitude = 0.02, omega = 5.0, colour = 1 }",
            r"unknown key motion\.sway\.colour",
        ),
        ("sway = 0.02", r"motion\.sway = 0\.02: expected an inline table"),
        ("swing = { amplitude = 0.02, omega = 5.0 }", r"unknown key motion\.swing.*sway, surge"),
        ('sway = { amplitude = "big", omega = 5.0 }', r"motion\.sway\.amplitude = \"big\""),
        ("table_scale = { x = 2.0 }", r"motion\.table_scale.*needs motion\.table"),
    ],
)
def test_bad_harmonics_name_the_key(write_case, motion, needle):
    with pytest.raises(CaseError, match=needle) as e:
        load_case(write_case(with_motion(CASE_3D, motion)))
    assert str(e.value).startswith(str(e.value).split(":")[0]) and "case.toml" in str(e.value)


@pytest.mark.parametrize("dof", ["surge", "roll", "yaw"])
def test_2d_case_rejects_out_of_plane_motion(write_case, dof):
    text = with_motion(CASE_2D, f"{dof} = {{ amplitude = 0.02, omega = 5.0 }}")
    with pytest.raises(CaseError, match=rf"motion\.{dof} = .*2D case.*sway, heave, pitch"):
        load_case(write_case(text))


def test_2d_table_columns_reject_out_of_plane_names(write_case):
    write_case(TABLE, name="m.csv")
    text = with_motion(CASE_2D, 'table = "m.csv"\ntable_columns = { y = "x" }')
    with pytest.raises(CaseError, match=r"motion\.table_columns\.y.*t, x, z, pitch"):
        load_case(write_case(text))


def test_2d_table_ignores_out_of_plane_columns(write_case):
    write_case("t,x,y,roll\n0,0,1,1\n1,0.01,1,1\n", name="m.csv")
    case = load_case(write_case(with_motion(replace_end(CASE_2D, 1.0), 'table = "m.csv"')))
    assert [c for c, _ in case.motion.table.columns] == ["t", "x"]


def test_non_monotonic_table_names_the_file_and_row(write_case):
    path = write_case("t,x\n0.0,0\n0.5,0\n0.5,0\n1.0,0\n", name="bad.csv")
    with pytest.raises(CaseError) as e:
        load_case(write_case(with_motion(replace_end(CASE_2D, 0.5), 'table = "bad.csv"')))
    msg = str(e.value)
    assert str(path) in msg and "not strictly increasing at row 3 (line 4)" in msg, msg


def test_table_must_cover_the_end_time(write_case):
    write_case(TABLE, name="m.csv")
    with pytest.raises(CaseError, match=r"motion\.table = \"m\.csv\".*covers t = 0\.0 to 0\.75"):
        load_case(write_case(with_motion(replace_end(CASE_2D, 1.0), 'table = "m.csv"')))
    late = "t,x\n0.1,0\n1.0,0\n"
    write_case(late, name="late.csv")
    with pytest.raises(CaseError, match="covers t = 0.1"):
        load_case(write_case(with_motion(replace_end(CASE_2D, 0.5), 'table = "late.csv"')))


def test_end_override_is_checked_against_the_table(write_case):
    write_case(TABLE, name="m.csv")
    path = write_case(with_motion(replace_end(CASE_2D, 0.5), 'table = "m.csv"'))
    assert load_case(path).motion is not None
    with pytest.raises(CaseError, match=r"time\.end = 2"):
        load_case(path, end=2.0)


@pytest.mark.parametrize(
    ("csv_text", "motion", "needle"),
    [
        ("t,x\n0,0\n", "", "1 rows, at least 2"),
        ("t,x\n0,0\n1,nan\n", "", r"row 2 \(line 3\), column 'x' = 'nan'"),
        ("t,x\n0,0\n1,abc\n", "", "expected a finite number"),
        ("time,x\n0,0\n1,0\n", "", "no time column"),
        ("t,q\n0,0\n1,0\n", "", "no motion column"),
        ("t,x\n0,0\n1,0\n", 'table_columns = { z = "height" }', r"table_columns\.z = \"height\""),
        ("t,x\n0,0\n1,0\n", "table_scale = { pitch = -1.0 }", "has no column pitch"),
    ],
)
def test_bad_tables_are_named(write_case, csv_text, motion, needle):
    write_case(csv_text, name="m.csv")
    text = with_motion(replace_end(CASE_2D, 1.0), 'table = "m.csv"\n' + motion)
    with pytest.raises(CaseError, match=needle):
        load_case(write_case(text))


def test_missing_table_file_is_a_case_error(write_case):
    with pytest.raises(CaseError, match=r"motion\.table = \"nope\.csv\": cannot read"):
        load_case(write_case(with_motion(CASE_2D, 'table = "nope.csv"')))


def test_motion_round_trips_through_to_dict(write_case):
    write_case(TABLE, name="m.csv")
    text = with_motion(
        replace_end(CASE_2D, 0.5),
        'table = "m.csv"\ntable_scale = { x = 2.0 }\nsway = { amplitude = 0.01, period = 1.0 }\n'
        "pivot = [0.0, 0.1]",
    )
    case = load_case(write_case(text))
    d = case.to_dict()["motion"]
    assert d["sway"]["omega"] == pytest.approx(2 * math.pi)
    assert d["table_scale"] == {"x": 2.0} and d["pivot"] == [0.0, 0.1]
    assert Path(d["table"]).is_absolute()


def replace_end(text: str, end: float) -> str:
    assert "end = 0.5" in text or "end = 0.1" in text
    return text.replace("end = 0.5", f"end = {end}").replace("end = 0.1", f"end = {end}")
