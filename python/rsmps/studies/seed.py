"""The seed paper's findings, measured on the runs of a study of its cases 1-5 (cases/seed).

The seed reports, for the tank shaken at 5.82 rad/s:

1. the sway-wall probe near the still-water line (A3) shows two pressure peaks per period (the
   wall impact, then the fall-back after the roof impact);
2. the sway-wall peaks exceed the surge-wall peaks (cases 2-5, probe by probe: A_k against B_k);
3. changing the surge phase changes the sway-wall pressure little and the surge-wall pressure a
   lot: the spread of the peaks across the phases 0, 90, 180, 270 deg is larger at B_k than at A_k.

How they are measured:

- Every probe history is first smoothed by a centred moving average over `SMOOTH` s (an
  explicit post-processing step; the raw samples in results.h5 are untouched): MPS pressures
  carry particle-scale spikes of a few milliseconds that are not impacts.
- Only the last `PERIODS` full excitation periods of a run count (the first periods build up).
- The peak of a probe in a period is the maximum of its smoothed history over that period; the
  peak of a run is the mean of those per-period peaks.
- Two peaks in a period: local maxima of the smoothed history with a topographic prominence
  (height above the higher of the lowest points between it and a higher maximum on either side)
  of at least `PROMINENCE` of the period's maximum. The finding holds when most of the counted
  periods show at least two. The prominence and the 20 ms window are chosen on the data of case
  1 at l0 = 20 mm: its double humps at A1-A3 in the late periods dip to about 80 % of the lower
  hump, which a dip below half the lower peak would miss, and its wet-dry noise at A3 outlasts
  a 5 ms window. The other rules are set independently of any run.
- Spread across phases: (max - min) / mean of the run peaks of the four phase cases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from numpy.typing import NDArray

SMOOTH = 0.02
"""s: moving-average window (1/54 of the seed's period)."""
PERIODS = 5
"""Full excitation periods counted, the last ones of the run."""
PROMINENCE = 0.1
"""A peak rises at least this fraction of the period's maximum above its surroundings."""
PHASE_CASES = (
    "seed_case2_sway_surge_0",
    "seed_case3_sway_surge_90",
    "seed_case4_sway_surge_180",
    "seed_case5_sway_surge_270",
)
SWAY_CASE = "seed_case1_sway"
HEIGHTS = ("1", "2", "3")
"""Probe suffixes: A1/B1 near the bottom, A2/B2 below and A3/B3 at the still-water line."""


def smooth(
    t: NDArray[np.float64], p: NDArray[np.float64], window: float | None = None
) -> NDArray[np.float64]:
    """Centred moving average of `p` (uniform samples at times `t`) over `window` s (default
    `SMOOTH`)."""
    window = SMOOTH if window is None else window
    if len(t) < 2:
        return p.copy()
    n = max(1, int(round(window / float(np.median(np.diff(t))))))
    if n % 2 == 0:
        n += 1
    kernel = np.ones(n) / n
    padded = np.pad(p, n // 2, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def period_windows(t: NDArray[np.float64], period: float, count: int = PERIODS) -> list[NDArray]:
    """Boolean masks of the last `count` full periods [k T, (k+1) T) within `t`."""
    full = int(math.floor((t[-1] + 1e-9) / period))
    first = max(0, full - count)
    return [(t >= k * period) & (t < (k + 1) * period) for k in range(first, full)]


def count_peaks(p: NDArray[np.float64]) -> int:
    """Distinct peaks of one period of a smoothed history (module docstring)."""
    if len(p) < 3:
        return 0
    top = float(p.max())
    if not top > 0.0:
        return 0
    inner = np.flatnonzero((p[1:-1] > p[:-2]) & (p[1:-1] >= p[2:])) + 1
    count = 0
    for i in inner:
        # Lowest point between i and the nearest higher sample on each side (or the end).
        left = np.flatnonzero(p[:i] > p[i])
        right = np.flatnonzero(p[i + 1 :] > p[i])
        lo_left = p[left[-1] if len(left) else 0 : i + 1].min()
        lo_right = p[i : i + 1 + (right[0] + 1 if len(right) else len(p))].min()
        if p[i] - max(lo_left, lo_right) >= PROMINENCE * top:
            count += 1
    return count


@dataclass
class ProbePeaks:
    """One probe of one run: per-period peaks (Pa) and peak counts over the counted periods."""

    peaks: list[float]
    counts: list[int]

    @property
    def mean_peak(self) -> float:
        return float(np.mean(self.peaks)) if self.peaks else math.nan


def probe_peaks(t: NDArray[np.float64], p: NDArray[np.float64], period: float) -> ProbePeaks:
    s = smooth(t, p)
    windows = period_windows(t, period)
    return ProbePeaks(
        peaks=[float(s[w].max()) for w in windows if w.any()],
        counts=[count_peaks(s[w]) for w in windows if w.any()],
    )


def read_run(run_dir: Path, period: float) -> dict[str, ProbePeaks]:
    """Peaks of every pressure probe of the run in `run_dir` (its results.h5)."""
    out: dict[str, ProbePeaks] = {}
    with h5py.File(run_dir / "results.h5", "r") as f:
        for name, g in f["probes"].items():
            if g.attrs.get("kind") == "pressure":
                out[name] = probe_peaks(g["time"][()], g["value"][()], period)
    return out


@dataclass
class Findings:
    period: float
    runs: dict[str, dict[str, ProbePeaks]]
    """stem -> probe -> peaks"""

    def two_peaks(self, stem: str = SWAY_CASE, probe: str = "A3") -> tuple[int, int]:
        """(periods with at least two peaks, periods counted) at `probe` of run `stem`."""
        counts = self.runs[stem][probe].counts
        return sum(c >= 2 for c in counts), len(counts)

    def spread(self, probe: str) -> float:
        """(max - min) / mean of the run peaks of `probe` across the phase cases."""
        peaks = np.array([self.runs[s][probe].mean_peak for s in PHASE_CASES])
        return float(np.ptp(peaks) / peaks.mean())

    def table(self) -> str:
        """The findings as text: run peaks per case and probe, then the three findings."""
        probes = [f"{w}{h}" for w in "AB" for h in HEIGHTS]
        lines = [f"seed findings: last {PERIODS} periods of T = {self.period:.4f} s, peaks in Pa"]
        lines.append(f"{'case':28s}" + "".join(f"{p:>8s}" for p in probes))
        for stem, peaks in self.runs.items():
            cells = "".join(
                f"{peaks[p].mean_peak:8.0f}" if p in peaks else f"{'-':>8s}" for p in probes
            )
            lines.append(f"{stem:28s}{cells}")
        if SWAY_CASE in self.runs:
            k, n = self.two_peaks()
            lines.append(f"1. two peaks per period at A3 ({SWAY_CASE}): {k} of {n} periods")
        if all(s in self.runs for s in PHASE_CASES):
            for h in HEIGHTS:
                above = sum(
                    self.runs[s][f"A{h}"].mean_peak > self.runs[s][f"B{h}"].mean_peak
                    for s in PHASE_CASES
                )
                lines.append(f"2. A{h} above B{h}: {above} of {len(PHASE_CASES)} phase cases")
            for h in HEIGHTS:
                lines.append(
                    f"3. spread across phases: A{h} {self.spread(f'A{h}'):.1%}, "
                    f"B{h} {self.spread(f'B{h}'):.1%}"
                )
        return "\n".join(lines)


def seed_findings(study_dir: str | Path, omega: float = 5.82) -> Findings:
    """The findings of the seed runs under `study_dir` (`<stem>/results.h5` for the stems of
    cases 1-5 that exist)."""
    study_dir = Path(study_dir)
    period = 2 * math.pi / omega
    runs = {
        stem: read_run(study_dir / stem, period)
        for stem in (SWAY_CASE, *PHASE_CASES)
        if (study_dir / stem / "results.h5").is_file()
    }
    return Findings(period=period, runs=runs)
