"""The reference benchmarks: which case, at which spacing, for how many steps."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_BENCHMARKS = ("B1", "B2")
DEFAULT_WARMUP = 5


@dataclass(frozen=True)
class Benchmark:
    """One reference benchmark: a case file, its overrides and the steps measured."""

    name: str
    case_file: str
    """File name under the cases directory."""
    steps: int
    """Measured steps (after the warm-up)."""
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    """Short-name overrides passed to `load_case`."""
    scaling_steps: int = 0
    """Steps on each of one thread and the benchmark's threads, alternately (see
    `measure_scaling`); 0: not measured."""


BENCHMARKS: dict[str, Benchmark] = {
    b.name: b
    for b in (
        Benchmark(
            "B1",
            "dam_break_2d.toml",
            1000,
            "2D Koshizuka & Oka dam break, column 0.146 x 0.292 m, l0 = 0.146/50",
        ),
        Benchmark(
            "B2",
            "seed/seed_case1_sway.toml",
            200,
            "seed tank 800 x 350 x 500 mm, 50 % fill, closed, l0 = 10 mm",
            {"spacing": 0.01},
            scaling_steps=20,
        ),
        Benchmark(
            "B3",
            "seed/seed_case1_sway.toml",
            20,
            "seed tank 800 x 350 x 500 mm, 50 % fill, closed, l0 = 5 mm (the paper's)",
        ),
    )
}


def default_cases_dir() -> Path:
    """The repository's cases/ (next to python/), else ./cases."""
    repo = Path(__file__).resolve().parents[3] / "cases"
    return repo if repo.is_dir() else Path("cases")
