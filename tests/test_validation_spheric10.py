"""SPHERIC Test 10, lateral water impact (low fill, water), 2D, driven by the measured roll
motion: times and pressures of the first four impact peaks at sensor 1 against the experiment,
errors printed; the first peak within the experimental spread, 37.1 +- 7.3 mbar over 100 runs
(Botia-Vera et al. 2010, as quoted in shared/data/spheric_test10_sloshing/README.md).

Slow: 8 s of simulated time at l0 = 4 mm, dt = 2e-4 s (about 6 minutes on two cores).

The first peak (experiment 3.68 kPa at 2.375 s), measured with the case's "difference" gradient
(the test's run, 8 s): 3.33 kPa at 2.403 s (+28 ms). The later impacts, raw peaks 22.7, 34.1,
23.1 kPa at 4.034, 5.631, 7.272 s against 3.89, 2.66, 7.15 kPa at 4.067, 5.672, 7.303 s, are
spikes of the chaotic flow, not figures to compare: the multigrid's f32 storage alone moves them
by 8-20 kPa. With the default "minimum" gradient the first peak is 1.9-2.4 kPa at 2.37-2.38 s
(2.29 kPa at 2.400 s at l0 = 3 mm), below the spread: the minimum model's numerical damping
weakens the wave (cases/spheric_test10_2d.toml).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import ROOT, data_dir, save_plot

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

# Peaks of the experimental file (its rows sorted by time), one per impact, +-0.3 s windows.
IMPACTS = [2.375, 4.067, 5.672, 7.303]
FIRST_PEAK_PA, SPREAD_PA = 3710.0, 732.0


@pytest.mark.slow
def test_spheric10_sensor1_impact_peaks(tmp_path: Path) -> None:
    data = data_dir("spheric_test10_sloshing")
    exp = np.loadtxt(data / "EXP_Pressure_SPHERIC_Benchmark#10.txt", skiprows=2)
    exp = exp[np.argsort(exp[:, 0])]
    case = rsmps.load_case(ROOT / "cases" / "spheric_test10_2d.toml")
    result = rsmps.run(case, tmp_path / "run", progress=False)
    t, p = result.probe("S1")
    rows = []
    for tp in IMPACTS:
        w = (t > tp - 0.3) & (t < tp + 0.3)
        we = (exp[:, 0] > tp - 0.3) & (exp[:, 0] < tp + 0.3)
        i, j = np.argmax(np.where(w, p, -np.inf)), np.argmax(np.where(we, exp[:, 1], -np.inf))
        rows.append((exp[j, 0], exp[j, 1], t[i], p[i]))
    print()
    for te, pe, ts, ps in rows:
        print(
            f"impact near {te:.3f} s: experiment {pe:.0f} Pa, rsmps {ps:.0f} Pa at {ts:.3f} s "
            f"(dt = {ts - te:+.3f} s, dp = {ps / pe - 1:+.0%})"
        )

    def draw(ax):  # type: ignore[no-untyped-def]
        ax.plot(exp[:, 0], exp[:, 1], lw=0.5, label="experiment (envelope)")
        ax.plot(t, p, lw=0.5, label="rsmps, sensor 1")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p [Pa]")
        ax.legend()

    save_plot(tmp_path / "spheric10_sensor1.png", draw)
    first = rows[0][3]
    assert abs(first - FIRST_PEAK_PA) <= SPREAD_PA, f"first peak {first:.0f} Pa"
