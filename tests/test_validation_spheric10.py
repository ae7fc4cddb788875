"""SPHERIC Test 10, lateral water impact (low fill, water), 2D, driven by the measured roll
motion: the first four impact peaks at sensor 1 against the experiment.

- The first peak lies within the experimental spread, 37.1 +- 7.3 mbar over 100 runs (Botia-Vera
  et al. 2010, as quoted in shared/data/spheric_test10_sloshing/README.md).
- All four peaks lie inside the 100 runs' mean +- 2 std and under their maximum, within 30 ms of
  the recorded trace (issue 21's bound; an expected failure of today's scheme).
- Each peak moves by less than 20 % when the time step halves (issue 21's bound; an expected
  failure of today's scheme).

Slow: one 8 s run at l0 = 4 mm, dt = 2e-4 s (about 6 minutes on two cores), shared by the
tests, and one at dt = 1e-4 s for the last (about twice as long).
The case's scheme and the figures it gives are in docs/validation.md.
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


def repeatability(data: Path) -> list[dict[str, float]]:
    """The first four peaks' statistics over 100 repeated experiments, Pa, read from the
    reference data's README (its table "Repeatability: the first four peaks over 100 runs"):
    per peak the time in the recorded trace, mean, std, median, min and max."""
    text = (data / "README.md").read_text(encoding="utf-8")
    section = text.split("## Repeatability", 1)[1].split("\n## ", 1)[0]
    names = ["time", "mean", "std", "median", "min", "max"]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0].isdigit():
            values = [float(c) for c in cells[1:7]]
            rows.append(
                {n: v if n == "time" else 100.0 * v for n, v in zip(names, values, strict=True)}
            )
    assert [r["time"] for r in rows] == IMPACTS, "the README's repeatability table"
    return rows


def windowed_peaks(t: np.ndarray, p: np.ndarray, mean_over: float) -> list[tuple[float, float]]:
    """(time, value) of the largest sample of `p(t)` within 0.3 s of each impact, after a
    running mean over `mean_over` seconds (0: the raw samples). The method is fixed before the
    runs it judges and is the same for every scheme."""
    if mean_over > 0:
        width = max(1, int(round(mean_over / float(np.median(np.diff(t))))))
        p = np.convolve(p, np.ones(width) / width, mode="same")
    out = []
    for tp in IMPACTS:
        w = (t > tp - 0.3) & (t < tp + 0.3)
        i = int(np.argmax(np.where(w, p, -np.inf)))
        out.append((float(t[i]), float(p[i])))
    return out


@pytest.fixture(scope="module")
def sensor1(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The 2D case's sensor-1 history, the experiment's trace and the 100-run statistics."""
    data = data_dir("spheric_test10_sloshing")
    exp = np.loadtxt(data / "EXP_Pressure_SPHERIC_Benchmark#10.txt", skiprows=2)
    exp = exp[np.argsort(exp[:, 0])]
    case = rsmps.load_case(ROOT / "cases" / "spheric_test10_2d.toml")
    out = tmp_path_factory.mktemp("spheric10")
    result = rsmps.run(case, out / "run", progress=False)
    t, p = result.probe("S1")
    stats = repeatability(data)

    def draw(ax):  # type: ignore[no-untyped-def]
        ax.plot(exp[:, 0], exp[:, 1], lw=0.5, label="experiment (recorded run)")
        ax.plot(t, p, lw=0.5, label="rsmps, sensor 1")
        for s in stats:
            ax.errorbar(s["time"], s["mean"], yerr=2 * s["std"], color="k", capsize=3)
            ax.plot(s["time"], s["max"], "kv")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p [Pa]")
        ax.legend()

    save_plot(out / "spheric10_sensor1.png", draw)
    return t, p, exp, stats


@pytest.fixture(scope="module")
def sensor1_half_step(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The 2D case's sensor-1 history at half the case's time step."""
    case = rsmps.load_case(ROOT / "cases" / "spheric_test10_2d.toml")
    case = rsmps.load_case(
        ROOT / "cases" / "spheric_test10_2d.toml", set={"time.step": case.time.step / 2}
    )
    result = rsmps.run(case, tmp_path_factory.mktemp("spheric10_half_step") / "run", progress=False)
    return result.probe("S1")


@pytest.mark.slow
def test_spheric10_sensor1_first_peak(sensor1) -> None:  # type: ignore[no-untyped-def]
    t, p, exp, _ = sensor1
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
    first = rows[0][3]
    assert abs(first - FIRST_PEAK_PA) <= SPREAD_PA, f"first peak {first:.0f} Pa"


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True, reason="issue 21: the later impacts' peaks exceed the 100-run maxima"
)
def test_spheric10_sensor1_four_peaks_against_100_experiments(sensor1) -> None:  # type: ignore[no-untyped-def]
    """Each of the first four impact peaks at sensor 1 lies inside the experiments' mean +- 2
    std and not above the largest of 100 repeated runs, within 30 ms of the recorded trace's
    peak: issue 21's required figures, written before any run that could tune them. Impact
    pressures are random in the experiment too, so the measure is the distribution of the
    repeated runs (the reference data's README), not the one recorded trace. The probe's raw
    samples (one per step) are judged; their 1 ms means are printed beside."""
    t, p, _, stats = sensor1
    raw, smooth = windowed_peaks(t, p, 0.0), windowed_peaks(t, p, 1e-3)
    failures = []
    print()
    for k, (s, (tr, pr), (_, pm)) in enumerate(zip(stats, raw, smooth, strict=True), start=1):
        lo, hi = s["mean"] - 2 * s["std"], min(s["mean"] + 2 * s["std"], s["max"])
        print(
            f"peak {k}: raw {pr:.0f} Pa at {tr:.3f} s ({tr - s['time']:+.3f} s), 1 ms mean "
            f"{pm:.0f} Pa; experiments {s['mean']:.0f} +- {s['std']:.0f} Pa, max {s['max']:.0f}"
        )
        if not lo <= pr <= hi:
            failures.append(f"peak {k} {pr:.0f} Pa outside [{lo:.0f}, {hi:.0f}]")
        if abs(tr - s["time"]) > 0.03:
            failures.append(f"peak {k} at {tr:.3f} s, {tr - s['time']:+.3f} s off")
    assert not failures, "; ".join(failures)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 21: the raw peaks grow as the step shrinks")
def test_spheric10_peaks_do_not_move_when_the_step_halves(sensor1, sensor1_half_step) -> None:  # type: ignore[no-untyped-def]
    """Each of the four impact peaks at sensor 1 moves by less than 20 % when the time step
    halves (2e-4 -> 1e-4 s): issue 21's required figure, its bound written in the issue before
    any run. The raw samples are judged, as in the four-peak test; the 1 ms means are printed
    beside. Slow: the run at half the step takes about twice the case's."""
    t, p, _, _ = sensor1
    th, ph = sensor1_half_step
    failures = []
    print()
    for k, ((_, a), (_, b), (_, am), (_, bm)) in enumerate(
        zip(
            windowed_peaks(t, p, 0.0),
            windowed_peaks(th, ph, 0.0),
            windowed_peaks(t, p, 1e-3),
            windowed_peaks(th, ph, 1e-3),
            strict=True,
        ),
        start=1,
    ):
        print(
            f"peak {k}: raw {a:.0f} -> {b:.0f} Pa ({b / a - 1:+.0%}); 1 ms mean {am:.0f} -> "
            f"{bm:.0f} Pa ({bm / am - 1:+.0%})"
        )
        if abs(b / a - 1) >= 0.2:
            failures.append(f"peak {k} moves {b / a - 1:+.0%}")
    assert not failures, "; ".join(failures)
