"""rsmps: liquid sloshing in tanks by the Moving Particle Semi-implicit (MPS) method.

`load_case` reads a case file, `run` runs it; `Simulation` is the Rust core underneath
(docs/core-api.md). The names are loaded on first access: importing rsmps is quick (the
command line answers Ctrl-C from its first moment), and the pure-Python parts (case files,
geometry, output) work before the extension is built.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from rsmps.errors import CaseError, RsmpsError, SolverError

if TYPE_CHECKING:
    from rsmps._rsmps import Simulation
    from rsmps._version import __version__
    from rsmps.case import load_case
    from rsmps.case_model import Case
    from rsmps.run import Result, run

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

_LAZY = {
    "Case": "rsmps.case_model",
    "Result": "rsmps.run",
    "Simulation": "rsmps._rsmps",
    "__version__": "rsmps._version",
    "load_case": "rsmps.case",
    "run": "rsmps.run",
}
"""Public name -> the module that defines it."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rsmps' has no attribute {name!r}")


class _Package(types.ModuleType):
    """`rsmps.run` stays the function `run` when the submodule `rsmps.run` is imported (the
    import system sets the package's attribute to the submodule; that is ignored here)."""

    @property
    def run(self) -> Any:
        return __getattr__("run")

    @run.setter
    def run(self, value: Any) -> None:
        if not isinstance(value, types.ModuleType):
            raise AttributeError("rsmps.run is the function rsmps.run.run")


sys.modules[__name__].__class__ = _Package
