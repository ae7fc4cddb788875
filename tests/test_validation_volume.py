"""The fluid keeps its volume through violent sloshing: 20 periods of the seed tank swayed at its
first mode (2D section of `cases/seed/seed_resonance_sway.toml`: `cases/sway_2d.toml` with
omega = 5.389 rad/s, A = 20 mm, l0 = 10 mm, dt = 5e-4 s). An incompressible fluid's particles
keep their number density at n0; a scheme whose density drifts gains or loses water as it goes.

Measure (fixed before the first run, the same for every scheme): 20 samples per excitation
period of the mean number density of the interior fluid particles (fluid, not on the free
surface), over n0; the period means; the drift is the last period's mean less the first's.

Bound (issue 21's required figure, written before any run that could tune it): |drift| <= 0.5 %.
Slow: one run, under 15 minutes on two cores."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import ROOT
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

OMEGA, PERIODS, SAMPLES = 5.389, 20, 20


def period_means(tmp_path: Path) -> np.ndarray:
    """The mean interior number density over n0, per excitation period."""
    period = 2.0 * math.pi / OMEGA
    case = rsmps.load_case(
        ROOT / "cases" / "sway_2d.toml",
        set={"motion.sway.omega": OMEGA, "time.end": PERIODS * period},
    )
    sim = create_simulation(case, build_tank(case))
    samples = []
    for k in range(1, PERIODS * SAMPLES + 1):
        sim.advance_to(k * period / SAMPLES)
        interior = (sim.kind == 0) & ~sim.free_surface
        samples.append(float(np.mean(sim.number_density[interior])) / sim.n0)
    return np.array(samples).reshape(PERIODS, SAMPLES).mean(axis=1)


@pytest.mark.slow
def test_fluid_volume_over_20_resonant_periods(tmp_path: Path) -> None:
    means = period_means(tmp_path)
    drift = means[-1] - means[0]
    print()
    print("interior n / n0 per period:", " ".join(f"{m:.4f}" for m in means))
    print(f"drift from the first period to the last {drift:+.3%}")
    assert abs(drift) <= 0.005, f"drift {drift:+.3%}"
