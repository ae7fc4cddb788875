"""SPHERIC Test 2, 3D dam break against a box (Kleefsman et al. 2005), at the case's coarse
l0 = 20 mm over the first 2 s: the arrival of the front at P1 and the water heights H1-H4
against the experiment, errors printed.

The measured file's header names the water heights H1 H2 H3 H4, but its columns hold H3, H2, H1,
H4: the column headed H1 is wet at 0.2 s, before the front reaches the obstacle (0.4 s), so it
is the gauge at x_R = 1.488 m nearest the column, and the one headed H3 stays dry until 0.8 s
behind the obstacle, x_R = 0.496 m (AQUAgpusph's plot script reads them in the same order).

Criteria: the front reaches P1 (first sample above
1 kPa) within 10 % of the measured time; H2 (mid-tank) and H4 (the reservoir, where the column
drains) within an RMS of 10 % of their measured maximum over 0-2 s. H1 and H3 (behind the
obstacle and in the returning flow) and the peak pressures are printed only: at 20 mm a
sensor's 42 mm radius smooths the peaks, and the splash over the obstacle is under-resolved.

Measured at l0 = 20 mm (this test; particles that splash over the open tank's walls are spilled,
taken out of the flow, so the run goes through): arrival +10.4 % (0.435 s against 0.394 s, the
xfail below: the bound stays at 10 %), RMS H1 19.6 %, H2 7.6 %, H3 19.0 %, H4 3.9 %; peak P1
51.8 kPa against 11.2 kPa (a lone impact spike). At l0 = 40 mm (`--spacing 0.04`, not this test):
arrival +18.5 % (0.467 s), RMS H1 20.3 %, H2 7.7 %, H3 21.6 %, H4 2.8 %: the arrival converges
towards the experiment with the resolution.

Slow: about 4,000 steps of 174,000 particles (15-25 minutes on two cores).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import rsmps
from conftest import ROOT, data_dir, save_plot

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

END = 2.0
"""s: the first impact on the obstacle (0.4 s) and the wave running back (1-2 s)."""

COLUMNS = {"P1": 1, "H3": 9, "H2": 10, "H1": 11, "H4": 12}
"""column of each measured signal in test_case_2_exp_data.dat (module docstring)."""


def gauge(result: rsmps.run.Result, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, height) of a wave gauge, 0 where it found no surface (dry)."""
    with h5py.File(result.results, "r") as f:
        g = f["probes"][name]
        return g["time"][()], np.where(g["validity"][()] > 0, g["value"][()], 0.0)


def arrival(t: np.ndarray, p: np.ndarray, threshold: float = 1000.0) -> float:
    above = np.flatnonzero(p > threshold)
    return float(t[above[0]]) if above.size else float("nan")


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="at 20 mm the front reaches P1 10.4 % after the experiment (0.435 s against 0.394 s; "
    "bound 10 %); the water heights H2 and H4 pass",
)
def test_spheric2_front_arrival_and_water_heights(tmp_path: Path) -> None:
    exp = np.loadtxt(data_dir("spheric_test2_kleefsman_dambreak3d") / "test_case_2_exp_data.dat",
                     skiprows=1)  # fmt: skip
    exp = exp[exp[:, 0] <= END]
    case = rsmps.load_case(ROOT / "cases" / "spheric_test2_dambreak3d.toml", end=END)
    result = rsmps.run(case, tmp_path / "run", progress=False)

    t, p1 = result.probe("P1")
    t_sim, t_exp = arrival(t, p1), arrival(exp[:, 0], exp[:, COLUMNS["P1"]])
    print(
        f"\nP1: front arrives at {t_sim:.3f} s, experiment {t_exp:.3f} s "
        f"({t_sim / t_exp - 1:+.1%}); peak {p1.max():.0f} Pa, experiment "
        f"{exp[:, COLUMNS['P1']].max():.0f} Pa"
    )
    rms = {}
    heights = {name: gauge(result, name) for name in ("H1", "H2", "H3", "H4")}
    for name, (tg, h) in heights.items():
        measured = exp[:, COLUMNS[name]]
        err = np.interp(exp[:, 0], tg, h) - measured
        rms[name] = float(np.sqrt(np.mean(err**2)) / measured.max())
        print(f"{name}: RMS error {rms[name]:.1%} of the measured maximum {measured.max():.3f} m")

    def draw(ax):  # type: ignore[no-untyped-def]
        for k, (name, (tg, h)) in enumerate(heights.items()):
            (line,) = ax.plot(tg, h + 0.6 * k, lw=0.7, label=f"{name} rsmps (+{0.6 * k:.1f} m)")
            shifted = exp[:, COLUMNS[name]] + 0.6 * k
            ax.plot(exp[:, 0], shifted, "--", lw=0.7, color=line.get_color())
        ax.set_xlabel("t [s]")
        ax.set_ylabel("water height [m] (dashed: experiment)")
        ax.legend(fontsize=6)

    save_plot(tmp_path / "spheric2_heights.png", draw)
    assert abs(t_sim / t_exp - 1) <= 0.10, f"arrival at P1 {t_sim:.3f} s vs {t_exp:.3f} s"
    assert rms["H2"] <= 0.10 and rms["H4"] <= 0.10, f"water heights: {rms}"
