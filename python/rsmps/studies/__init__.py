"""Analyses of a study's runs, each for the cases it knows: `rsmps.study` runs the cases of a
folder, then every analysis of `ANALYSES` for which a run of one of its cases completed, and
writes its text to `OUT/<file>`.

- `seed`: the seed paper's three findings on cases 1-5 (`rsmps.studies.seed`), in findings.txt.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rsmps.studies import seed


@dataclass(frozen=True)
class Analysis:
    """One analysis of the runs of a study."""

    name: str
    """What it reports, as the study's message names it."""
    file: str
    """The file it writes in the study's output folder."""
    cases: tuple[str, ...]
    """Case file stems: it runs when a run of at least one of them completed."""
    report: Callable[[Path], str]
    """The study's output folder (one run directory per stem) -> the text to write."""


ANALYSES: tuple[Analysis, ...] = (
    Analysis(
        "findings",
        "findings.txt",
        (seed.SWAY_CASE, *seed.PHASE_CASES),
        lambda out: seed.seed_findings(out).table(),
    ),
)
"""The analyses a study runs unless it is given others."""
