"""A tall water column at rest stays at rest: the dam break's column (0.146 x 0.292 m, 2D, l0 =
2.92 mm, 100 layers) in a closed tank, with nothing moving it. Water at rest has no velocity and
a wall pressure of exactly rho g d at every instant; what a particle scheme shows instead is its
own noise: spurious currents, and pressure that jitters from step to step.

Bounds (issue 21's required figures, written before any run that could tune them): after 1 s the
RMS fluid speed is at most 2 mm/s, and the raw samples (one per step) of a wall probe at half
the depth have a standard deviation of at most 1 % of rho g d over the last half second; both at
dt = 2e-4 s and at dt = 1e-4 s (the noise must not grow when the step halves). Slow: about a
minute per step size on two cores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

WIDTH, DEPTH, SPACING = 0.146, 0.292, 0.00292


def still_column(tmp_path: Path, step: float) -> tuple[float, float, float]:
    """(RMS fluid speed at 1 s, m/s; std of the half-depth wall probe's samples over 0.5-1 s,
    Pa; rho g d at the probe, Pa) of the column at rest with time step `step`."""
    text = f"""
[case]
name = "still column"
dimension = 2
[tank]
size = [{WIDTH}, {120 * SPACING:.5f}]
[fluid]
depth = {DEPTH}
[particles]
spacing = {SPACING}
[time]
step = {step}
end = 1.0
[[probes]]
name = "P"
kind = "pressure"
position = [{-WIDTH / 2}, {DEPTH / 2}]
"""
    path = tmp_path / "still.toml"
    path.write_text(text, encoding="utf-8")
    case = rsmps.load_case(path)
    parts = build_tank(case)
    sim = create_simulation(case, parts)
    sim.set_probe_interval(step)
    sim.advance_to(case.time.end)
    fluid = sim.kind == 0
    speed = float(np.sqrt(np.mean(np.sum(sim.velocities[fluid] ** 2, axis=1))))
    t, p, _ = sim.take_probe_samples()
    late = t >= 0.5
    return speed, float(p[late, 0].std()), case.fluid.density * case.fluid.gravity * DEPTH / 2


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True, reason="issue 21: spurious currents and wall-pressure noise of today's scheme"
)
def test_still_column_stays_still(tmp_path: Path) -> None:
    failures = []
    print()
    for step in (2e-4, 1e-4):
        speed, std, rho_g_d = still_column(tmp_path, step)
        print(
            f"dt = {step:g} s: RMS fluid speed {speed * 1e3:.2f} mm/s at 1 s; wall pressure "
            f"std {std:.1f} Pa = {std / rho_g_d:.2%} of rho g d = {rho_g_d:.0f} Pa"
        )
        if speed > 2e-3:
            failures.append(f"dt = {step:g}: RMS speed {speed * 1e3:.2f} mm/s > 2 mm/s")
        if std > 0.01 * rho_g_d:
            failures.append(f"dt = {step:g}: pressure std {std / rho_g_d:.2%} > 1 %")
    assert not failures, "; ".join(failures)
