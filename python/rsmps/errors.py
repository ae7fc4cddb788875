"""The exceptions rsmps raises on purpose.

``RsmpsError`` is the root: the CLI turns any of them into one line on stderr and exit code 2.
Messages are one line naming the file, the dotted key (``fluid.depth``) and the value.
"""

from __future__ import annotations

from pathlib import Path


class RsmpsError(Exception):
    """Base class of every error rsmps raises for a reason the user can act on."""


class CaseError(RsmpsError, ValueError):
    """The case (file, overrides, command-line options) is invalid; raised before heavy work."""


class SolverError(RsmpsError, RuntimeError):
    """The solver stopped on numerical trouble (NaN, particle escaping, PCG not converging).

    The Rust extension raises it (and `CaseError` for parameters, arrays and dicts it rejects)
    itself, from this module: there is no other class of either.
    """


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run at the end of a step, after its outputs were flushed and a
    checkpoint written: `time` (s), `step`, `checkpoint` (the file), `out_dir` (the run
    directory to pass to ``rsmps run CASE --restart``)."""

    def __init__(self, time: float, step: int, checkpoint: Path, out_dir: Path) -> None:
        super().__init__(f"interrupted at t = {time:.6g} s (step {step})")
        self.time = time
        self.step = step
        self.checkpoint = checkpoint
        self.out_dir = out_dir
