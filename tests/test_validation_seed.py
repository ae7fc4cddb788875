"""The seed paper's cases at coarse spacing.

Mirror symmetry: cases 2 (surge phase 0 deg) and 4 (180 deg), and 3 (90 deg) and 5 (270 deg),
are mirror images in y, so the surge-wall pressures of one at y = +B/2 equal those of the other
at y = -B/2, within 5 % of the peak.

Measured at l0 = 0.02 m (cases 2 and 4): the histories agree to 1e-10 of the peak through the
first period and to 0.04-1.6 % through 1.5 periods (depending on the build: an impact between
1 and 1.5 periods amplifies its round-off sooner or later), then the first violent impacts
amplify round-off (which no floating-point solver keeps mirror-exact: neighbour sums run in a
different order on the two sides) to 5-38 % of the peak by 2 periods and 14-57 % by 3. The peak
pressure of each period stays mirrored much longer (within 1.3 % at B1 and B2 over 3 periods,
6.8 % at B3). The aggregation of the multigrid preconditioner is mirror-symmetric: with one that
is not, the difference starts at the PCG tolerance and the histories part after half a period.
The test compares the histories over 1.5 periods, which include the first surge-wall peaks, and
prints the peaks of the first period.

The seed's findings (rsmps.studies.seed): cases 1-5 over 6 periods at l0 = 10 mm.

Slow: the mirror test is four 3D runs of 1.5 periods at l0 = 0.02 m (about 8 minutes on two
cores); the findings five runs of 6 periods (hours at 10 mm).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import ROOT, save_plot
from rsmps.geometry import build_tank
from rsmps.run import create_simulation
from rsmps.studies.seed import HEIGHTS, PHASE_CASES, SWAY_CASE, count_peaks, seed_findings, smooth
from rsmps.study import study

pytestmark = pytest.mark.heavy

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
            extra.append(
                sim.add_pressure_probe(
                    [x, -y, z], [0.0, 1.0, 0.0], case.probes[k].radius, case.probes[k].diameter
                )
            )
    sim.advance_to(end)
    t, p, _ = sim.take_probe_samples()
    cols = extra if mirror else b
    return case, t, p[:, cols]


@pytest.mark.slow
@pytest.mark.parametrize(
    "plus, minus",
    [
        ("seed_case2_sway_surge_0.toml", "seed_case4_sway_surge_180.toml"),
        ("seed_case3_sway_surge_90.toml", "seed_case5_sway_surge_270.toml"),
    ],
)
def test_opposite_surge_phases_are_mirror_images(tmp_path: Path, plus: str, minus: str) -> None:
    spacing, end = 0.02, 1.5 * PERIOD
    case0, t0, p0 = run_with_mirror_probes(plus, spacing, end, True)
    _, t1, p1 = run_with_mirror_probes(minus, spacing, end, False)
    assert np.array_equal(t0, t1)
    peak = np.abs(p1).max(axis=0)
    diff = np.abs(p0 - p1).max(axis=0)
    names = [p.name for p in case0.probes if p.name.startswith("B") and p.kind == "pressure"]
    print(f"\n{plus} mirrored vs {minus}, l0 = {spacing} m, {end:.2f} s")
    for k, (n, d, pk) in enumerate(zip(names, diff, peak, strict=True)):
        first = [p0[t0 <= PERIOD, k].max(), p1[t1 <= PERIOD, k].max()]
        print(
            f"{n}: peak {pk:.0f} Pa, largest mirror difference {d:.2g} Pa ({d / pk:.2%});"
            f" first-period peaks {first[0]:.0f} / {first[1]:.0f} Pa"
        )

    def draw(ax):  # type: ignore[no-untyped-def]
        for k, n in enumerate(names):
            ax.plot(t1, p1[:, k], label=f"{minus}: {n} at y = +B/2")
            ax.plot(t0, p0[:, k], "--", label=f"{plus}: {n} mirrored to y = -B/2")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p [Pa]")
        ax.legend(fontsize=6)

    save_plot(tmp_path / "mirror.png", draw)
    assert np.all(peak > 100.0), "the surge wall must be loaded"
    assert np.all(diff <= 0.05 * peak), f"mirror differences {diff} against peaks {peak}"


def test_peak_counting_on_synthetic_histories() -> None:
    """The two-peak criterion of rsmps.studies.seed on histories whose answer is known."""
    t = np.arange(0.0, PERIOD, 5e-4)
    bump = lambda c, w, h: h * np.exp(-(((t - c) / w) ** 2))  # noqa: E731
    one = bump(0.3, 0.05, 2000.0)
    two = one + bump(0.7, 0.04, 900.0)
    shoulder = one + bump(0.36, 0.05, 900.0)  # merged into the first: no dip between them
    tiny = one + bump(0.7, 0.04, 150.0)  # rises less than a tenth of the maximum
    humps = bump(0.3, 0.08, 3000.0) + bump(0.55, 0.08, 2700.0)  # dip to about 80 %
    rng = np.random.default_rng(1)
    spiky = two + np.where(rng.random(len(t)) < 0.01, 800.0, 0.0)  # one-sample spikes
    assert count_peaks(smooth(t, one)) == 1
    assert count_peaks(smooth(t, two)) == 2
    assert count_peaks(smooth(t, shoulder)) == 1
    assert count_peaks(smooth(t, tiny)) == 1
    assert count_peaks(smooth(t, humps)) == 2
    assert count_peaks(smooth(t, spiky)) == 2


@pytest.mark.slow
def test_seed_findings(tmp_path: Path) -> None:
    """The seed's three findings on cases 1-5 over 6 periods (rsmps.studies.seed says how
    each is measured). The issue asks for l0 = 10 mm; RSMPS_SEED_SPACING sets another spacing,
    RSMPS_SEED_STUDY an output folder to keep. The time step keeps the paper's dt / l0 =
    5e-4 s / 5 mm (1e-3 s at 10 mm, about 15 min per case on two cores; RSMPS_SEED_STEP sets
    another): at l0 = 20 mm, dt = 1e-3 s moved the findings' mean peaks of case 1 by -0.5 to
    +2.6 % against dt = 5e-4 s (A3 double peaks in 3 of 5 periods with both).
    Measured at 10 mm (2,100-2,900 s per case on one thread): A3 two peaks in 4 of 5
    periods; A above B in every phase case at every height; spread across the phases 0.4/1.0/1.1 %
    at A1/A2/A3 against 1.3/2.0/5.3 % at B1/B2/B3."""
    spacing = float(os.environ.get("RSMPS_SEED_SPACING", "0.01"))
    step = float(os.environ.get("RSMPS_SEED_STEP", 0.1 * spacing))
    out = Path(os.environ.get("RSMPS_SEED_STUDY", tmp_path / "study"))
    stems = [SWAY_CASE, *PHASE_CASES]
    study(
        SEED, out, spacing=spacing, end=6 * PERIOD + 1e-3, only=stems, snapshot_interval=0.0,
        set={"time.step": step},
    )  # fmt: skip
    found = seed_findings(out)
    print("\n" + found.table())
    k, n = found.two_peaks()
    assert n == 5 and k >= 3, f"two peaks per period at A3 in {k} of {n} periods"
    for h in HEIGHTS:
        for s in PHASE_CASES:
            a, b = found.runs[s][f"A{h}"].mean_peak, found.runs[s][f"B{h}"].mean_peak
            assert a > b, f"{s}: A{h} {a:.0f} Pa not above B{h} {b:.0f} Pa"
        assert found.spread(f"B{h}") > found.spread(f"A{h}"), f"spread across phases at height {h}"
