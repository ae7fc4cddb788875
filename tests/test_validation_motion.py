"""Tank motion validations with analytic answers.

- Constant horizontal acceleration a: the free surface settles at the slope atan(a/g).
- A tank spinning about z at constant rate: paraboloid surface, rise Omega^2 R^2 / 2g within 10 %.
- Free decay of the first sway mode: period 2 pi / w1, w1^2 = g k tanh(k h), within 3 %; its
  damping ratio against water's (slow, and an expected failure of today's scheme).
- Forced small-amplitude sway off resonance: wall elevation within 15 % of linear theory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import save_plot
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

TANK_2D = """
[case]
name = "accelerated tank"
dimension = 2

[tank]
size = [0.4, 0.3]
closed = true

[fluid]
depth = 0.1

[particles]
spacing = 0.005

[time]
step = 1e-3
end = 4.0
"""


def test_constant_acceleration_tilts_the_surface(tmp_path: Path) -> None:
    path = tmp_path / "case.toml"
    path.write_text(TANK_2D, encoding="utf-8")
    case = rsmps.load_case(path)
    sim = create_simulation(case, build_tank(case))
    g, a0, ramp = case.fluid.gravity, 0.2 * case.fluid.gravity, 2.0
    # Acceleration ramped smoothly (C2) to a0 over `ramp` s, then held; x(t) by integration.
    t = np.arange(0.0, case.time.end + 0.5, 1e-3)
    s = np.clip(t / ramp, 0.0, 1.0)
    acc = a0 * s**3 * (10 - 15 * s + 6 * s**2)
    vel = np.concatenate([[0.0], np.cumsum(0.5 * (acc[1:] + acc[:-1]) * np.diff(t))])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t))])
    sim.set_motion([], {"time": t, "x": x}, [0.0, 0.0])
    state = sim.motion_state(3.0)
    assert abs(state["acceleration"][0] - a0) < 1e-3 * a0
    gauges = [-0.1, 0.1]
    for xg in gauges:
        sim.add_elevation_probe([xg], 1.2 * case.spacing)
    sim.set_probe_interval(0.01)
    sim.advance_to(case.time.end)
    ts, eta, ok = sim.take_probe_samples()
    late = ts >= case.time.end - 1.0
    assert ok[late].all(), "both gauges must see the surface"
    slope = (eta[late, 0] - eta[late, 1]).mean() / (gauges[1] - gauges[0])
    angle, want = np.degrees(np.arctan(slope)), np.degrees(np.arctan(a0 / g))
    print(f"\nsurface angle {angle:.2f} deg, atan(a/g) = {want:.2f} deg ({angle / want - 1:+.1%})")

    def draw(ax):  # type: ignore[no-untyped-def]
        ax.plot(ts, eta[:, 0], label=f"gauge x = {gauges[0]} m")
        ax.plot(ts, eta[:, 1], label=f"gauge x = {gauges[1]} m")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("elevation [m]")
        ax.legend()

    save_plot(tmp_path / "constant_acceleration.png", draw)
    assert abs(angle / want - 1) <= 0.05


SPINNING_TANK = """
[case]
name = "spinning tank"
dimension = 3

[tank]
size = [0.2, 0.2, 0.25]
closed = true

[fluid]
depth = 0.1

[particles]
spacing = 0.01

[time]
step = 1e-3
end = 4.0
"""


def test_spinning_tank_surface_is_a_paraboloid(tmp_path: Path) -> None:
    """Yaw at a constant 10 rad/s from t = 0, the water at rest in the tank (so already turning
    as a rigid body, which inviscid spin-up from rest would never reach): the flat surface
    adjusts to z = z0 + Omega^2 r^2 / 2g and oscillates about it. The time-averaged rise from the
    axis to r = R (gauges at the centre and at R on the four axes) against Omega^2 R^2 / 2g."""
    path = tmp_path / "spin.toml"
    path.write_text(SPINNING_TANK, encoding="utf-8")
    case = rsmps.load_case(path)
    sim = create_simulation(case, build_tank(case))
    g, omega, radius = case.fluid.gravity, 10.0, 0.08
    t = np.arange(0.0, case.time.end + 0.5, 1e-3)
    sim.set_motion([], {"time": t, "yaw": omega * t}, [0.0, 0.0, 0.0])
    state = sim.motion_state(1.0)
    assert np.allclose(state["omega"], [0.0, 0.0, omega]) and np.allclose(state["alpha"], 0.0)
    lines = [[0.0, 0.0], [radius, 0.0], [-radius, 0.0], [0.0, radius], [0.0, -radius]]
    for line in lines:
        sim.add_elevation_probe(line, 1.2 * case.spacing)
    sim.set_probe_interval(0.01)
    sim.advance_to(case.time.end)
    ts, eta, ok = sim.take_probe_samples()
    late = ts >= case.time.end - 1.5
    assert ok[late].all(), "every gauge must see the surface"
    rise = eta[late, 1:].mean() - eta[late, 0].mean()
    want = omega**2 * radius**2 / (2 * g)
    spread = np.ptp(eta[late, 1:].mean(axis=0))
    print(
        f"\nspinning tank: rise to r = {radius} m {rise * 1e3:.2f} mm, Omega^2 R^2 / 2g ="
        f" {want * 1e3:.2f} mm ({rise / want - 1:+.1%}); spread over the four gauges at R"
        f" {spread * 1e3:.2f} mm"
    )

    def draw(ax):  # type: ignore[no-untyped-def]
        ax.plot(ts, eta[:, 0], label="gauge on the axis")
        ax.plot(ts, eta[:, 1:].mean(axis=1), label=f"mean of the gauges at r = {radius} m")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("elevation [m]")
        ax.legend()

    save_plot(tmp_path / "spinning_tank.png", draw)
    assert abs(rise / want - 1) <= 0.10


def sloshing_tank(  # type: ignore[no-untyped-def]
    tmp_path: Path,
    dimension: int,
    spacing: float,
    step: float,
    end: float,
    breadth: float = 0.35,
    tolerance: float | None = None,
):
    """The seed's tank (L = 0.8 m, h = 0.25 m, closed; 3D breadth 0.35 m unless given), at rest;
    `tolerance`: the PCG's, if not the default."""
    size = "[0.8, 0.5]" if dimension == 2 else f"[0.8, {breadth}, 0.5]"
    text = f"""
[case]
name = "sloshing {dimension}d"
dimension = {dimension}
[tank]
size = {size}
[fluid]
depth = 0.25
[particles]
spacing = {spacing}
[time]
step = {step}
end = {end}
"""
    path = tmp_path / f"slosh{dimension}.toml"
    path.write_text(text, encoding="utf-8")
    case = rsmps.load_case(path, set={"solver.pcg_tolerance": tolerance})
    return case, create_simulation(case, build_tank(case))


def linear_omega(n: int, length: float, depth: float, g: float) -> float:
    """Natural frequency of the n-th sway mode, omega^2 = g k tanh(k h), k = n pi / L."""
    k = n * np.pi / length
    return float(np.sqrt(g * k * np.tanh(k * depth)))


def wall_gauge_history(sim, case, x_gauge: float, window: float):  # type: ignore[no-untyped-def]
    line = [x_gauge] if case.dimension == 2 else [x_gauge, 0.0]
    sim.add_elevation_probe(line, 1.2 * case.spacing)
    sim.set_probe_interval(0.005)
    sim.advance_to(case.time.end)
    t, eta, ok = sim.take_probe_samples()
    return t, eta[:, 0], ok[:, 0]


def free_decay_period(  # type: ignore[no-untyped-def]
    tmp_path: Path, dimension: int, spacing: float, breadth: float, tolerance: float | None
):
    """The period of the first sway mode's free decay in the seed's tank, and the history."""
    g, length, depth = 9.81, 0.8, 0.25
    w1 = linear_omega(1, length, depth, g)
    period = 2 * np.pi / w1
    settle, excite = 0.5, 2 * period
    end = settle + excite + 0.5 + 5 * period
    case, sim = sloshing_tank(tmp_path, dimension, spacing, 1e-3, end, breadth, tolerance)
    # After settling, two periods of resonant sway in a sin^2 window, then the tank stands still.
    t = np.arange(0.0, case.time.end + 0.5, 1e-3)
    s = np.clip((t - settle) / excite, 0.0, 1.0)
    x = 0.01 * np.sin(w1 * (t - settle)) * np.sin(np.pi * s) ** 2
    sim.set_motion([], {"time": t, "x": x}, [0.0] * dimension)
    excite += settle
    ts, eta, ok = wall_gauge_history(sim, case, length / 2 - 0.1, excite)
    free = ts >= excite + 0.5
    assert ok[free].all()
    # The first mode's frequency: the best least-squares sinusoid over 0.5-1.5 w1 (the next
    # antisymmetric mode, w3, lies at 2 w1 and above; particle noise spreads wide).
    tt, e = ts[free], eta[free] - eta[free].mean()
    trial = np.linspace(0.5 * w1, 1.5 * w1, 2001)
    misfit = []
    for w in trial:
        basis = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
        misfit.append(np.linalg.lstsq(basis, e, rcond=None)[1].sum())
    best = trial[int(np.argmin(misfit))]
    assert 0.5 * w1 < best < 1.5 * w1, "the best frequency must lie inside the search band"
    return float(2 * np.pi / best), period, ts, eta, excite


def damping_ratio(t: np.ndarray, eta: np.ndarray, omega: float) -> float:
    """The damping ratio of an oscillation decaying at angular frequency `omega` (rad/s): the
    amplitude of the best sinusoid `a sin(w t) + b cos(w t) + c` over each whole period of
    `eta(t)`, and the least-squares slope of its logarithm against the periods' mid-times, which
    is `-zeta omega` for `eta ~ exp(-zeta omega t)`. The method is fixed before any run it
    judges and is the same for every scheme."""
    period = 2 * np.pi / omega
    start, count = t[0], int((t[-1] - t[0]) // period)
    mids, amplitudes = [], []
    for k in range(count):
        inside = (t >= start + k * period) & (t < start + (k + 1) * period)
        tt = t[inside]
        basis = np.column_stack([np.sin(omega * tt), np.cos(omega * tt), np.ones_like(tt)])
        (a, b, _), *_ = np.linalg.lstsq(basis, eta[inside], rcond=None)
        mids.append(start + (k + 0.5) * period)
        amplitudes.append(np.hypot(a, b))
    assert count >= 3, f"{count} whole periods: too few for a damping ratio"
    slope = np.polyfit(mids, np.log(amplitudes), 1)[0]
    return float(-slope / omega)


@pytest.mark.parametrize("zeta", [0.002, 0.02, 0.05])
def test_damping_ratio_of_a_known_decay(zeta: float) -> None:
    """The measurement on its oracle: a damped sinusoid sampled as the wave gauge is (every
    5 ms, five periods of the first mode, an offset and 1 % noise) gives its damping ratio back
    within 5 % or 2e-4."""
    w = linear_omega(1, 0.8, 0.25, 9.81)
    t = np.arange(1.0, 1.0 + 5 * 2 * np.pi / w, 0.005)
    wd = w * np.sqrt(1 - zeta**2)
    eta = 0.01 * np.exp(-zeta * w * t) * np.sin(wd * t + 0.3) + 0.25
    eta += 1e-4 * np.random.default_rng(1).standard_normal(t.size)
    got = damping_ratio(t, eta, wd)
    assert abs(got - zeta) <= max(0.05 * zeta, 2e-4), got


@pytest.mark.parametrize(
    "dimension, spacing, breadth, tolerances",
    [
        # One run's period is a sample of the flow's chaos: in 2D, PCG tolerances of 0.98, 0.99,
        # 1, 1.01 and 1.02 x 1e-8 read -0.8 to -3.1 % (mean -2.0 %, 10 runs of two builds), so
        # the test takes the mean of three runs.
        (2, 0.01, 0.0, (0.98e-8, 1e-8, 1.02e-8)),
        # 3D at l0 = 0.02 (12 particles over the depth) damps the wave within 4 periods and
        # reads 4.5 % short; a narrow tank (the first sway mode does not vary across it) at
        # l0 = 0.01 resolves it, at a cost that puts it in the slow suite.
        pytest.param(3, 0.01, 0.1, (None,), marks=pytest.mark.slow),
    ],
)
def test_free_decay_period_of_the_first_sway_mode(
    tmp_path: Path, dimension: int, spacing: float, breadth: float, tolerances: tuple
) -> None:
    runs = [free_decay_period(tmp_path, dimension, spacing, breadth, tol) for tol in tolerances]
    period = runs[0][1]
    periods = np.array([r[0] for r in runs])
    measured = float(periods.mean())
    zetas = [free_decay_damping(r) for r in runs]
    print(
        f"\n{dimension}D l0 = {spacing}: free-decay period {measured:.4f} s (runs "
        + ", ".join(f"{p:.4f}" for p in periods)
        + f"), linear 2 pi/w1 = {period:.4f} s ({measured / period - 1:+.2%}); damping ratio "
        + ", ".join(f"{z:.4f}" for z in zetas)
    )

    def draw(ax):  # type: ignore[no-untyped-def]
        for _, _, ts, eta, _ in runs:
            ax.plot(ts, eta)
        ax.axvline(runs[0][4], color="k", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("elevation near x = +L/2 [m]")

    save_plot(tmp_path / f"free_decay_{dimension}d.png", draw)
    assert abs(measured / period - 1) <= 0.03


def free_decay_damping(run: tuple) -> float:
    """The damping ratio of a `free_decay_period` run, over its free decay at its own period."""
    measured, _, ts, eta, excite = run
    free = ts >= excite + 0.5
    return damping_ratio(ts[free], eta[free], 2 * np.pi / measured)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True, reason="issue 21: the default scheme damps the first sway mode at zeta ~ 0.05"
)
def test_free_decay_damping_of_the_first_sway_mode(tmp_path: Path) -> None:
    """2D free decay of the seed tank's first mode at l0 = 10 mm damps no faster than water's
    allows: zeta <= 0.005. The laminar boundary-layer estimate for this tank (Keulegan-type:
    the Stokes layers on the floor and walls) is about 5e-4 in 2D; the bound is issue 21's
    required figure, written before any run that could tune it, and the measurement
    (`damping_ratio`) is the same for every scheme. An expected failure until the scheme is
    fixed: strict, so that it fails once it passes and the mark must go."""
    zeta = free_decay_damping(free_decay_period(tmp_path, 2, 0.01, 0.0, None))
    print(f"\n2D l0 = 0.01: free-decay damping ratio {zeta:.4f} (bound 0.005)")
    assert zeta <= 0.005


@pytest.mark.parametrize(
    "dimension, breadth",
    [(2, 0.0), pytest.param(3, 0.1, marks=pytest.mark.slow)],  # 3D: the free decay's narrow tank
)
def test_forced_sway_response_off_resonance(tmp_path: Path, dimension: int, breadth: float) -> None:
    """Steady elevation near the wall under x = A sin(w t), w = 0.7 w1, against linear potential
    theory (Faltinsen & Timokha 2009, rectangular tank):
    eta(x) = (A w^2/g) [x + sum_odd c_n w^2/(wn^2 - w^2) cos(k_n (x + L/2))],
    c_n = -4L/(n^2 pi^2), so that at x = L/2 the bracket is L/2 + sum 4L/(n^2 pi^2) w^2/(...).
    The 3D case (slow) uses a 0.1 m wide tank at l0 = 0.01, where the sway mode does not vary
    across the width."""
    g, length, depth, amp = 9.81, 0.8, 0.25, 0.01
    w1 = linear_omega(1, length, depth, g)
    w = 0.7 * w1
    case, sim = sloshing_tank(tmp_path, dimension, 0.01, 1e-3, 12.0, breadth)
    ramp = 3 * 2 * np.pi / w
    sim.set_motion(
        [{"dof": "sway", "amplitude": amp, "omega": w, "phase": 0.0, "ramp": ramp}],
        None,
        [0.0] * dimension,
    )
    gauge = length / 2 - 2 * case.spacing
    ts, eta, ok = wall_gauge_history(sim, case, gauge, ramp)
    sel = ts >= ramp + 1.0
    assert ok[sel].all()
    # Least squares on the forced frequency and the free first mode (the transient left over).
    tt = ts[sel]
    basis = np.column_stack(
        [np.sin(w * tt), np.cos(w * tt), np.sin(w1 * tt), np.cos(w1 * tt), np.ones_like(tt)]
    )
    coef, *_ = np.linalg.lstsq(basis, eta[sel], rcond=None)
    measured = float(np.hypot(coef[0], coef[1]))
    odd = np.arange(1, 40, 2)
    wn = np.array([linear_omega(n, length, depth, g) for n in odd])
    x = gauge
    shape = np.cos(odd * np.pi * (x + length / 2) / length)  # -1 at x = L/2 for odd n
    series = np.sum(-4 * length / (odd**2 * np.pi**2) * w**2 / (wn**2 - w**2) * shape)
    theory = amp * w**2 / g * (x + series)
    print(
        f"\n{dimension}D forced sway at w = {w:.3f} rad/s (0.7 w1): wall amplitude"
        f" {measured * 1e3:.2f} mm, linear theory {theory * 1e3:.2f} mm"
        f" ({measured / theory - 1:+.1%})"
    )
    assert abs(measured / theory - 1) <= 0.15
