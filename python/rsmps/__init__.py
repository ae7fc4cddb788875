"""rsmps: liquid sloshing in tanks by the Moving Particle Semi-implicit (MPS) method.

`load_case` reads a case file, `run` runs it; `Simulation` is the Rust core underneath
(docs/core-api.md). `Simulation` is loaded on first access, so the pure-Python parts (case files,
geometry, output) work before the extension is built.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rsmps._version import __version__
from rsmps.case import load_case
from rsmps.case_model import Case
from rsmps.errors import CaseError, RsmpsError, SolverError
from rsmps.run import Result, run

if TYPE_CHECKING:
    from rsmps._rsmps import Simulation

__all__ = [
    "Case",
    "CaseError",
    "Result",
    "RsmpsError",
    "Simulation",
    "SolverError",
    "__version__",
    "load_case",
    "run",
]


def __getattr__(name: str) -> Any:
    if name == "Simulation":
        from rsmps._rsmps import Simulation

        return Simulation
    raise AttributeError(f"module 'rsmps' has no attribute {name!r}")
