"""The seed paper's cases (SPEC §4) at coarse spacing.

Mirror symmetry: cases 2 (surge phase 0 deg) and 4 (180 deg) are mirror images in y, so the
surge-wall pressures of case 4 at y = +B/2 equal those of case 2 at y = -B/2, within 5 % of the
peak.

Slow: two 3D runs of three periods at l0 = 0.02 m (a few minutes on two cores).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import ROOT, save_plot
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytest.importorskip("rsmps._rsmps")

SEED = ROOT / "cases" / "seed"
PERIOD = 2 * np.pi / 5.82


def run_with_mirror_probes(name: str, spacing: float, end: float, mirror: bool):  # type: ignore[no-untyped-def]
    """Runs a seed case; with `mirror`, its B probes are moved to y = -B/2. Returns the case,
    sample times and the B-probe pressures."""
    case = rsmps.load_case(SEED / name, spacing=spacing, end=end)
    sim = create_simulation(case, build_tank(case))
    b = [k for k, p in enumerate(case.probes) if p.name.startswith("B") and p.kind == "pressure"]
    extra = []
    if mirror:
        for k in b:
            x, y, z = case.probes[k].position
            extra.append(sim.add_pressure_probe([x, -y, z], [0.0, 1.0, 0.0], case.probes[k].radius))
    sim.advance_to(end)
    t, p, _ = sim.take_probe_samples()
    cols = extra if mirror else b
    return case, t, p[:, cols]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured at l0 = 0.02 m over 3 periods: largest mirror differences 12, 58 and 68 % "
    "of the peak at B1, B2, B3 (suspects: the multigrid aggregation is not mirror-symmetric, and "
    "discrete surface/collision decisions amplify round-off; see the issue note)",
)
def test_phase_0_and_180_are_mirror_images(tmp_path: Path) -> None:
    spacing, end = 0.02, 3 * PERIOD
    case0, t0, p0 = run_with_mirror_probes("seed_case2_sway_surge_0.toml", spacing, end, True)
    _, t1, p1 = run_with_mirror_probes("seed_case4_sway_surge_180.toml", spacing, end, False)
    assert np.array_equal(t0, t1)
    peak = np.abs(p1).max(axis=0)
    diff = np.abs(p0 - p1).max(axis=0)
    names = [p.name for p in case0.probes if p.name.startswith("B") and p.kind == "pressure"]
    for n, d, pk in zip(names, diff, peak, strict=True):
        print(f"\n{n}: peak {pk:.0f} Pa, largest mirror difference {d:.1f} Pa ({d / pk:.2%})")

    def draw(ax):  # type: ignore[no-untyped-def]
        for k, n in enumerate(names):
            ax.plot(t1, p1[:, k], label=f"case 4 (180 deg), {n} at y = +B/2")
            ax.plot(t0, p0[:, k], "--", label=f"case 2 (0 deg), {n} mirrored to y = -B/2")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p [Pa]")
        ax.legend(fontsize=6)

    save_plot(tmp_path / "mirror.png", draw)
    assert np.all(peak > 100.0), "the surge wall must be loaded"
    assert np.all(diff <= 0.05 * peak), f"mirror differences {diff} against peaks {peak}"
