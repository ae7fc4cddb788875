"""The exceptions rsmps raises on purpose.

``RsmpsError`` is the root: the CLI turns any of them into one line on stderr and exit code 2.
Messages are one line naming the file, the dotted key (``fluid.depth``) and the value.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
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


class OutputError(RsmpsError):
    """Writing the run's output failed (disk full, I/O error; `broken`) or would fail (too
    little room left on the disk or under the file-size limit): the run stopped."""

    def __init__(self, message: str, *, broken: bool = False) -> None:
        super().__init__(message)
        self.broken = broken


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP (`signum`) while rsmps runs: handled as Ctrl-C is."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Signals that stop a run at the end of a step (outputs flushed, checkpoint written)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise `Terminated` as Ctrl-C raises KeyboardInterrupt, so that a batch
    scheduler's stop ends a run as Ctrl-C does (in the main thread; elsewhere signals are left
    alone)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise_terminated) for s in STOP_SIGNALS[1:]}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def stop_status(e: BaseException) -> str:
    """The /run status of a run that `e` (a KeyboardInterrupt) stopped: "terminated" (SIGTERM,
    SIGHUP) or "interrupted" (Ctrl-C)."""
    return "interrupted" if getattr(e, "signum", signal.SIGINT) == signal.SIGINT else "terminated"


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, SIGHUP: `signum`) stopped a run at the end of a step, after its
    outputs were flushed and a checkpoint written: `time` (s), `step`, `checkpoint` (the file),
    `out_dir` (the run directory to pass to ``rsmps run CASE --restart``)."""

    def __init__(
        self, time: float, step: int, checkpoint: Path, out_dir: Path, signum: int = signal.SIGINT
    ) -> None:
        super().__init__(f"interrupted at t = {time:.6g} s (step {step})")
        self.time = time
        self.step = step
        self.checkpoint = checkpoint
        self.out_dir = out_dir
        self.signum = signum
