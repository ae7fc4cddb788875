"""Tank particles: counts against hand formulas, placement rules, order, dummy layers."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from conftest import CASE_2D, CASE_3D, CASES, ROOT, case_id, load_shipped
from rsmps.case import load_case
from rsmps.geometry import DUMMY, FLUID, WALL, build_tank, count_particles, dummy_layers_for

SEED = ROOT / "cases" / "seed" / "seed_case1_sway.toml"


def box_counts(n: tuple[int, ...], d: int, closed: bool, fluid_layers: int) -> tuple[int, ...]:
    """(fluid, wall, dummy) by hand: fluid fills every interior column up to `fluid_layers`;
    the wall is the tank box's node shell; the dummies fill the outer box around it."""
    *horizontal, nz = n
    fluid = math.prod(k - 1 for k in horizontal) * fluid_layers
    tank_box = math.prod(k + 1 for k in n)
    interior = math.prod(k - 1 for k in horizontal) * (nz - 1 if closed else nz)
    outer = math.prod(k + 1 + 2 * d for k in horizontal) * (nz + 1 + (2 * d if closed else d))
    return fluid, tank_box - interior, outer - tank_box


def test_seed_tank_has_the_papers_fluid_count():
    counts = build_tank(load_case(SEED)).counts()
    assert counts.fluid == 159 * 69 * 49 == 537_579
    # One wall layer and two dummy layers around a closed 160 x 70 x 100 lattice. The seed paper
    # says 750,793 particles in all; our shell gives 32 more (750,825): the paper's wall and
    # dummy construction is not described, so the hand formula is the reference here.
    assert (counts.fluid, counts.wall, counts.dummy) == box_counts((160, 70, 100), 2, True, 49)
    assert counts.total == 750_825


@pytest.mark.heavy
def test_seed_tank_positions_are_unique_and_ordered():
    p = build_tank(load_case(SEED))
    assert p.positions.shape == (750_825, 3) and p.positions.dtype == np.float64
    assert p.positions.flags.c_contiguous and p.kind.dtype == np.uint8
    nodes = np.rint(p.positions / 0.0025).astype(np.int64)  # half-spacing grid: exact integers
    assert len(np.unique(nodes, axis=0)) == len(nodes)
    assert np.all(np.diff(p.kind.astype(int)) >= 0), "fluid, then wall, then dummy"


@pytest.mark.parametrize("closed", [True, False])
def test_every_particle_is_where_its_kind_says(write_case, closed):
    text = CASE_3D.replace("[tank]\n", f"[tank]\nclosed = {str(closed).lower()}\n")
    case = load_case(write_case(text))
    p = build_tank(case)
    x, y, z = p.positions.T
    L, B, H = case.tank.size
    eps = 1e-9
    inside = (np.abs(x) < L / 2 - eps) & (np.abs(y) < B / 2 - eps) & (z > eps) & (z < H - eps)
    in_box = (np.abs(x) <= L / 2 + eps) & (np.abs(y) <= B / 2 + eps) & (z >= -eps) & (z <= H + eps)
    on_plane = (
        (np.abs(np.abs(x) - L / 2) < eps)
        | (np.abs(np.abs(y) - B / 2) < eps)
        | (np.abs(z) < eps)
        | ((np.abs(z - H) < eps) if closed else False)
    )
    fluid, wall, dummy = (p.kind == k for k in (FLUID, WALL, DUMMY))
    assert np.all(inside[fluid]) and np.all(z[fluid] < case.fluid.depth)
    assert np.all(on_plane[wall] & in_box[wall]), "every wall particle on a boundary plane"
    assert not np.any(in_box[dummy]), "every dummy particle outside the tank"
    assert np.all((p.positions >= p.domain_min) & (p.positions <= p.domain_max))
    n_fluid = (case.tank.size[0] / 0.01 - 1) * (case.tank.size[1] / 0.01 - 1) * 4
    assert fluid.sum() == round(n_fluid)


def test_open_tank_has_no_roof(write_case):
    case = load_case(write_case(CASE_3D))  # closed by default
    open_case = load_case(write_case(CASE_3D.replace("[tank]\n", "[tank]\nclosed = false\n")))
    H = case.tank.size[-1]
    closed_p, open_p = build_tank(case), build_tank(open_case)
    assert closed_p.positions[:, 2].max() == pytest.approx(H + 2 * 0.01)
    assert open_p.positions[:, 2].max() == pytest.approx(H)
    top = np.abs(open_p.positions[:, 2] - H) < 1e-9
    x, y = open_p.positions[top, 0], open_p.positions[top, 1]
    L, B = case.tank.size[:2]
    inner = (np.abs(x) < L / 2 - 1e-9) & (np.abs(y) < B / 2 - 1e-9)
    assert not inner.any(), "no particle on the open top inside the side walls"
    assert open_p.domain_max[2] >= 2 * H, "room above an open tank for splashes"


@pytest.mark.parametrize("closed", [True, False])
def test_3d_counts_match_the_hand_formula(write_case, closed):
    text = CASE_3D.replace("[tank]\n", f"[tank]\nclosed = {str(closed).lower()}\n")
    counts = build_tank(load_case(write_case(text))).counts()
    assert (counts.fluid, counts.wall, counts.dummy) == box_counts((20, 10, 15), 2, closed, 4)


@pytest.mark.parametrize("closed", [True, False])
def test_2d_counts_match_the_hand_formula(write_case, closed):
    text = CASE_2D.replace("closed = true", f"closed = {str(closed).lower()}")
    case = load_case(write_case(text))
    p = build_tank(case)
    counts = p.counts()
    assert (counts.fluid, counts.wall, counts.dummy) == box_counts((40, 30), 2, closed, 9)
    nodes = np.rint(p.positions / 0.005).astype(np.int64)
    assert len(np.unique(nodes, axis=0)) == len(nodes)
    x, z = p.positions[p.kind == WALL].T
    assert np.all((np.abs(np.abs(x) - 0.2) < 1e-9) | (np.abs(z) < 1e-9) | (np.abs(z - 0.3) < 1e-9))


def test_hydrostatic_2d_counts():
    counts = build_tank(load_case(ROOT / "cases" / "hydrostatic_2d.toml")).counts()
    assert (counts.fluid, counts.wall, counts.dummy) == box_counts((40, 40), 2, False, 19)
    assert counts.fluid == 39 * 19


@pytest.mark.parametrize(("re", "layers"), [(2.1, 2), (2.0, 1), (3.0, 2), (3.1, 3), (1.5, 1)])
def test_dummy_layers_follow_the_number_density_radius(write_case, re, layers):
    assert dummy_layers_for(re) == layers
    case = load_case(write_case(CASE_2D + f"\n[solver]\nre_number_density = {re}\n"))
    p = build_tank(case)
    assert p.lattice.dummy_layers == layers
    assert p.positions[:, 0].min() == pytest.approx(-0.2 - layers * 0.01)
    assert p.positions[:, 1].min() == pytest.approx(-layers * 0.01)
    counts = p.counts()
    assert (counts.fluid, counts.wall, counts.dummy) == box_counts((40, 30), layers, True, 9)


def test_blocks_are_united_without_duplicates(write_case):
    blocks = (
        "blocks = [{ min = [-0.2, 0.0], max = [-0.05, 0.2] }, "
        "{ min = [-0.1, 0.0], max = [0.1, 0.1] }]"
    )
    case = load_case(write_case(CASE_2D.replace("depth = 0.1", blocks)))
    p = build_tank(case)
    fluid = np.rint(p.positions[p.kind == FLUID] / 0.01).astype(int)
    expected = {(i, k) for i in range(-19, -5) for k in range(1, 20)}
    expected |= {(i, k) for i in range(-9, 10) for k in range(1, 10)}
    assert {tuple(v) for v in fluid} == expected
    assert len(fluid) == len(expected)
    assert count_particles(case).fluid == len(expected)


def test_size_off_the_lattice_warns_and_is_rounded(write_case):
    case = load_case(write_case(CASE_2D.replace("size = [0.4, 0.3]", "size = [0.4, 0.304]")))
    with pytest.warns(UserWarning, match=r"tank\.size\[1\] = 0\.304.*0\.3 m"):
        p = build_tank(case)
    assert p.lattice.intervals == (40, 30)
    assert p.positions[p.kind == WALL, 1].max() == pytest.approx(0.3)


@pytest.mark.parametrize("path", CASES, ids=[case_id(p) for p in CASES])
def test_case_files_build_without_warnings_and_counts_agree(path):
    case = load_shipped(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = build_tank(case)
    assert p.counts() == count_particles(case)
    assert p.positions.shape == (len(p.kind), case.dimension)


def test_centred_lattice_with_odd_intervals(write_case):
    case = load_case(write_case(CASE_2D.replace("size = [0.4, 0.3]", "size = [0.41, 0.3]")))
    p = build_tank(case)
    x = p.positions[p.kind == WALL, 0]
    assert x.min() == pytest.approx(-0.205) and x.max() == pytest.approx(0.205)
    assert count_particles(case) == p.counts()


def box_shell(dims: tuple[int, ...]) -> tuple[int, int]:
    """(surface, interior) node counts of a box of `dims` nodes per axis."""
    total = math.prod(dims)
    interior = math.prod(max(0, k - 2) for k in dims)
    return total - interior, interior


def test_obstacle_on_the_floor_3d_counts_by_hand(write_case):
    # Tank 20 x 10 x 15 intervals (l0 = 0.01), fluid 4 layers. Box x 0.0..0.05 (6 nodes),
    # y -0.02..0.02 (5 nodes), z 0..0.06 (7 nodes), resting on the floor.
    box = "\n[[obstacles]]\nmin = [0.0, -0.02, 0.0]\nmax = [0.05, 0.02, 0.06]\n"
    base = build_tank(load_case(write_case(CASE_3D))).counts()
    case = load_case(write_case(CASE_3D + box))
    p = build_tank(case)
    counts = p.counts()
    surface, interior = box_shell((6, 5, 7))
    floor_layer = 6 * 5  # already floor wall particles
    fluid_inside = 6 * 5 * 4  # fluid layers z = 0.01..0.04 inside the box
    assert counts.fluid == base.fluid - fluid_inside
    assert counts.wall == base.wall + surface - floor_layer
    assert counts.dummy == base.dummy + interior
    assert count_particles(case) == counts
    x, y, z = p.positions.T
    in_box = (x > -1e-9) & (x < 0.05 + 1e-9) & (np.abs(y) < 0.02 + 1e-9) & (z < 0.06 + 1e-9)
    assert not np.any(in_box & (p.kind == FLUID))
    inner = (x > 0.005) & (x < 0.045) & (np.abs(y) < 0.015) & (z > 0.005) & (z < 0.055)
    assert np.all(p.kind[inner] == DUMMY) and inner.sum() == interior
    nodes = np.rint(p.positions / 0.005).astype(np.int64)
    assert len(np.unique(nodes, axis=0)) == len(nodes), "no duplicate particles"


def test_floating_obstacle_2d_counts_by_hand(write_case):
    # Tank 40 x 30 intervals, fluid 9 layers; box x -0.05..0.05 (11 nodes), z 0.03..0.06 (4 nodes).
    box = "\n[[obstacles]]\nmin = [-0.05, 0.03]\nmax = [0.05, 0.06]\n"
    case = load_case(write_case(CASE_2D + box))
    counts = build_tank(case).counts()
    fluid, wall, dummy = box_counts((40, 30), 2, True, 9)
    surface, interior = box_shell((11, 4))
    assert (counts.fluid, counts.wall, counts.dummy) == (
        fluid - 11 * 4,
        wall + surface,
        dummy + interior,
    )
    assert count_particles(case) == counts


def test_obstacle_faces_snap_to_the_nearest_node(write_case):
    box = "\n[[obstacles]]\nmin = [-0.0449, 0.0]\nmax = [0.0351, 0.0449]\n"
    case = load_case(write_case(CASE_2D + box))
    lat = build_tank(case).lattice
    lo, hi = lat.box_coords(*lat.snap_box(case.obstacles[0].min, case.obstacles[0].max))
    assert lo == pytest.approx((-0.04, 0.0)) and hi == pytest.approx((0.04, 0.04))


def test_overlapping_obstacles_are_united(write_case):
    boxes = (
        "\n[[obstacles]]\nmin = [-0.05, 0.0]\nmax = [0.0, 0.05]\n"
        "\n[[obstacles]]\nmin = [-0.02, 0.0]\nmax = [0.05, 0.03]\n"
    )
    case = load_case(write_case(CASE_2D + boxes))
    p = build_tank(case)
    assert count_particles(case) == p.counts()
    nodes = {tuple(v) for v in np.rint(p.positions[p.kind == DUMMY] / 0.01).astype(int)}
    # In units of l0: box A is x -5..0, z 0..5; box B is x -2..5, z 0..3. (0, 2) lies on A's
    # right face but inside B, so it is interior to the union: dummy, not wall.
    assert (0, 2) in nodes and (-1, 1) in nodes
    walls = {tuple(v) for v in np.rint(p.positions[p.kind == WALL] / 0.01).astype(int)}
    assert (0, 5) in walls and (5, 3) in walls and (1, 3) in walls
