"""The extension raises the exception classes of `rsmps.errors` itself: no class of its own, no
translation by the Python layer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import CASE_2D
from rsmps.errors import CaseError, SolverError
from rsmps.geometry import build_tank
from rsmps.run import create_simulation, simulation_params

_rsmps = pytest.importorskip("rsmps._rsmps")


@pytest.fixture(scope="module")
def case_2d(tmp_path_factory):
    path = tmp_path_factory.mktemp("errors") / "case.toml"
    path.write_text(CASE_2D, encoding="utf-8")
    return rsmps.load_case(path)


def raised(f, *args, **kwargs) -> BaseException:
    with pytest.raises(Exception) as e:
        f(*args, **kwargs)
    return e.value


def test_the_extension_has_no_exception_class_of_its_own():
    assert not hasattr(_rsmps, "SolverError")
    assert not any(
        isinstance(v, type) and issubclass(v, BaseException) for v in vars(_rsmps).values()
    )


def test_bad_parameters_arrays_and_dicts_are_case_errors(case_2d):
    p = build_tank(case_2d)
    zeros = np.zeros_like(p.positions)
    lo, hi = p.domain_min.tolist(), p.domain_max.tolist()
    params = simulation_params(case_2d)
    e = raised(_rsmps.Simulation, p.positions, zeros, p.kind, {**params, "bogus": 1}, lo, hi)
    assert type(e) is CaseError and 'unknown parameter "bogus"' in str(e)
    e = raised(_rsmps.Simulation, p.positions, zeros, p.kind, {**params, "spacing": -1.0}, lo, hi)
    assert type(e) is CaseError and "spacing" in str(e)
    e = raised(_rsmps.Simulation, p.positions, zeros[:, :1], p.kind, params, lo, hi)
    assert type(e) is CaseError and "velocities must have shape (N, 2)" in str(e)
    e = raised(create_simulation, case_2d, p, threads=0)
    assert type(e) is CaseError and "threads = 0" in str(e)

    sim = create_simulation(case_2d, p, threads=1)
    e = raised(sim.set_motion, [{"dof": "roll", "amplitude": 0.1, "omega": 1.0}], None, [0.0, 0.0])
    assert type(e) is CaseError
    e = raised(sim.set_motion, [], {"time": [0.0, 1.0], "x": "ab"}, [0.0, 0.0])
    assert type(e) is CaseError and "column x: must be a sequence of numbers" in str(e)
    state = sim.checkpoint()
    e = raised(sim.restore, {**state, "bogus": 1})
    assert type(e) is CaseError and str(e) == 'checkpoint: unknown key "bogus"'
    e = raised(sim.restore, {**state, "dimension": 3})
    assert type(e) is CaseError and "3D state" in str(e)


def test_numerical_trouble_is_a_solver_error(case_2d):
    # A motion table that ends at 5 ms: the step after it cannot find the tank's position.
    sim = create_simulation(case_2d, build_tank(case_2d), threads=1)
    sim.set_motion([], {"time": [0.0, 0.005], "x": [0.0, 0.0]}, [0.0, 0.0])
    e = raised(sim.motion_state, 0.01)
    assert type(e) is SolverError
    e = raised(sim.advance_to, 0.01)
    assert type(e) is SolverError and e.args[0].startswith("at t = ")
    assert sim.time < 0.01


def test_non_finite_or_impossible_api_input_is_a_case_error(case_2d):
    """Refused up front, naming the value: an end time that is not finite (it stepped forever),
    a force probe's side other than +-1, a pressure probe at a non-finite position (it read
    0 Pa)."""
    sim = create_simulation(case_2d, build_tank(case_2d), threads=1)
    for t, shown in ((float("nan"), "NaN"), (float("inf"), "inf")):
        e = raised(sim.advance_to, t)
        assert type(e) is CaseError and shown in str(e), e
    e = raised(sim.add_force_probe, 0, 5)
    assert type(e) is CaseError and "side" in str(e), e
    e = raised(sim.add_pressure_probe, [float("nan"), 0.05], [1.0, 0.0], 0.021, 0.005)
    assert type(e) is CaseError and "NaN" in str(e), e
    assert sim.time == 0.0


def test_a_probe_radius_past_the_cores_bound_is_a_case_error(case_2d):
    """The API bounds a probe's radius as the case file does, by the one constant of the core
    (`LIMITS`, which core_tables.json holds): 10 spacings is taken, a little more, NaN, inf,
    0 and a NaN or infinite position are refused up front (radius 1e4 m took tens of minutes
    to set up)."""
    from rsmps.case_schema import PROBE_RADIUS_MAX

    assert _rsmps.LIMITS["probe_radius_max"] == PROBE_RADIUS_MAX
    largest = PROBE_RADIUS_MAX * case_2d.spacing
    sim = create_simulation(case_2d, build_tank(case_2d), threads=1)
    at, normal = [-0.2, 0.05], [1.0, 0.0]
    first = sim.add_pressure_probe(at, normal, largest, 0.005)
    assert sim.add_elevation_probe([0.1], largest) == first + 1
    e = raised(sim.add_pressure_probe, at, normal, largest * (1 + 1e-12), 0.005)
    assert type(e) is CaseError and f"at most {PROBE_RADIUS_MAX:g} spacings" in str(e), e
    nan, inf = float("nan"), float("inf")
    for radius in (largest * (1 + 1e-12), 1e4, nan, inf, 0.0, -1.0):
        e = raised(sim.add_pressure_probe, at, normal, radius, 0.005)
        assert type(e) is CaseError and "probe radius" in str(e), e
        e = raised(sim.add_elevation_probe, [0.1], radius)
        assert type(e) is CaseError and "wave gauge radius" in str(e), e
    for x in (nan, inf, -inf):
        e = raised(sim.add_pressure_probe, [x, 0.05], normal, 0.021, 0.005)
        assert type(e) is CaseError and "position" in str(e), e
        e = raised(sim.add_pressure_probe, at, [x, 0.0], 0.021, 0.005)
        assert type(e) is CaseError and "normal" in str(e), e
        e = raised(sim.add_elevation_probe, [x], 0.012)
        assert type(e) is CaseError and "wave gauge" in str(e), e
    assert sim.take_probe_samples()[1].shape == (0, first + 2)


def test_impossible_sizes_are_case_errors_before_allocating(case_2d):
    """A spacing of 1e-9 m aborted the interpreter on an impossible allocation, a domain of
    +-1e12 m raised a PanicException (not an Exception), stream_triad(10**12) aborted: each is
    a CaseError naming what is too large, raised before the arrays are allocated."""
    p = build_tank(case_2d)
    zeros = np.zeros_like(p.positions)
    lo, hi = p.domain_min.tolist(), p.domain_max.tolist()
    params = simulation_params(case_2d)
    fine = {**params, "spacing": 1e-9}
    e = raised(_rsmps.Simulation, p.positions, zeros, p.kind, fine, lo, hi)
    assert type(e) is CaseError and "cells, more than 64 per particle" in str(e), e
    e = raised(_rsmps.Simulation, p.positions, zeros, p.kind, params, [-1e12] * 2, [1e12] * 2)
    assert type(e) is CaseError and "the domain is far larger" in str(e), e
    # 24 TB: past what the kernel grants unless it overcommits without a check (mode 1)
    overcommit = Path("/proc/sys/vm/overcommit_memory")
    if not overcommit.is_file() or overcommit.read_text().strip() != "1":
        e = raised(_rsmps.stream_triad, 10**12, 1, 1)
        assert type(e) is CaseError and "cannot be allocated" in str(e), e


def test_a_wave_gauge_half_way_between_two_columns_has_a_floor(tmp_path):
    """A gauge line half-way between two lattice columns is within half a spacing of both:
    x = 0.294 m in a 0.6 m tank at l0 = 4 mm lies 0.0020000000000000018 m from the wall
    particles at 0.292 and 0.296 m, and rounding must not make it neither's."""
    text = CASE_2D.replace("size = [0.4, 0.3]", "size = [0.6, 0.3]")
    text = text.replace("spacing = 0.01", "spacing = 0.004").replace("[-0.2, 0.05]", "[-0.3, 0.05]")
    path = tmp_path / "gauge.toml"
    path.write_text(text, encoding="utf-8")
    case = rsmps.load_case(path)
    sim = create_simulation(case, build_tank(case), threads=1)
    sim.add_elevation_probe([0.294], 0.0048)
