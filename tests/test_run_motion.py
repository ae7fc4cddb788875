"""A short run with motion, wave gauges and wall-force probes through `rsmps.run`."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import rsmps
from conftest import CASE_2D

pytest.importorskip("rsmps._rsmps")

PROBES = """
[[probes]]
name = "Wm"
kind = "elevation"
position = [-0.18]

[[probes]]
name = "Wp"
kind = "elevation"
position = [0.18]

[[probes]]
name = "Fm"
kind = "force"
wall = "x-"

[[probes]]
name = "Fp"
kind = "force"
wall = "x+"
"""


def motion_case(phase: float) -> str:
    # Sway x = A sin(omega t): the tank accelerates towards -x during the first half period, so
    # the liquid is pushed against the wall x = +L/2 (phase 0) or x = -L/2 (phase 180). The zero
    # table checks that a table reaches the core alongside the harmonic.
    return (
        CASE_2D.replace("end = 0.5", "end = 0.3")
        + PROBES
        + "\n[motion]\n"
        + f"sway = {{ amplitude = 0.01, period = 0.8, phase = {phase} }}\n"
        + 'table = "zero.csv"\n'
    )


@pytest.mark.heavy
@pytest.mark.parametrize(("phase", "sign"), [(0.0, 1.0), (180.0, -1.0)])
def test_sway_pushes_the_liquid_against_the_trailing_wall(write_case, tmp_path, phase, sign):
    write_case("t,x\n0.0,0.0\n1.0,0.0\n", name="zero.csv")
    case = rsmps.load_case(write_case(motion_case(phase)))
    result = rsmps.run(case, tmp_path / "out", threads=1, progress=False)
    assert result.status == "completed"
    with h5py.File(result.results, "r") as f:
        assert f["probes/Fp"].attrs["units"] == "N/m" and f["probes/Wp"].attrs["units"] == "m"
        t = f["probes/Fp/time"][()]
        late = t > 0.15
        force = {n: f[f"probes/{n}/value"][()] for n in ("Fm", "Fp", "Wm", "Wp")}
        assert np.all(f["probes/Fp/validity"][()] == 1.0)
    # Hydrostatic force per width on a 0.1 m column: rho g h^2 / 2 = 49 N/m; the frame
    # acceleration A omega^2 sin(omega t) (0.44-0.62 m/s^2 here) tilts the surface by ~3-4 deg.
    dF = sign * (force["Fp"][late] - force["Fm"][late])
    dW = sign * (force["Wp"][late] - force["Wm"][late])
    print(f"phase {phase}: mean force difference {dF.mean():.2f} N/m, elevation {dW.mean():.4f} m")
    assert np.all(force["Fp"] > 20.0) and np.all(force["Fp"] < 100.0)
    assert dF.mean() > 3.0
    assert dW.mean() > 0.005
    assert np.all(np.abs(force["Wp"] - 0.1) < 0.05)


def test_motion_state_follows_the_harmonic(write_case):
    write_case("t,x\n0.0,0.0\n1.0,0.0\n", name="zero.csv")
    case = rsmps.load_case(write_case(motion_case(90.0)))
    from rsmps.geometry import build_tank
    from rsmps.run import create_simulation

    sim = create_simulation(case, build_tank(case), threads=1)
    omega = 2 * np.pi / 0.8
    state = sim.motion_state(0.1)
    assert state["position"][0] == pytest.approx(0.01 * np.sin(omega * 0.1 + np.pi / 2))
    assert state["acceleration"][0] == pytest.approx(
        -0.01 * omega**2 * np.sin(omega * 0.1 + np.pi / 2), rel=1e-6
    )


def test_each_simulation_runs_on_its_own_threads(write_case):
    """Two simulations of one process on one and two threads (a process-wide pool would give
    both the first one's count), and a third switched between the two every step: bitwise the
    same states."""
    write_case("t,x\n0.0,0.0\n1.0,0.0\n", name="zero.csv")
    case = rsmps.load_case(write_case(motion_case(0.0)))
    from rsmps.geometry import build_tank
    from rsmps.run import create_simulation

    particles = build_tank(case)
    one = create_simulation(case, particles, threads=1)
    two = create_simulation(case, particles, threads=2)
    switched = create_simulation(case, particles, threads=1)
    assert (one.threads, two.threads, switched.threads) == (1, 2, 1)
    assert two.stats()["threads"] == 2
    for k in range(20):
        one.step()
        two.step()
        switched.set_threads(1 + k % 2)
        switched.step()
    assert switched.threads == 2
    for other in (two, switched):
        assert np.array_equal(one.positions, other.positions)
        assert np.array_equal(one.pressures, other.pressures)
    with pytest.raises(ValueError, match="threads = 0"):
        switched.set_threads(0)
    with pytest.raises(rsmps.CaseError, match="threads = 0"):
        create_simulation(case, particles, threads=0)
