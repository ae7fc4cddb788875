"""The run loop: build the tank, drive the core in chunks, stream probes and statistics to disk.

Threads: the core parallelises with rayon, whose global pool reads the environment variable
`RAYON_NUM_THREADS` once, when the first parallel work starts. `run(..., threads=N)` therefore
sets that variable before the first `Simulation` of the process is created; a different `threads`
in a later call of the same process has no effect (a warning says so). Results do not depend on
the thread count (the core is deterministic).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time as _time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rsmps.case import Case, load_case
from rsmps.errors import CaseError, RsmpsError, SolverError
from rsmps.geometry import Particles, build_tank
from rsmps.output import ResultsWriter
from rsmps.progress import Progress
from rsmps.snapshots import SnapshotWriter

if TYPE_CHECKING:
    from rsmps._rsmps import Simulation

CHUNK_TIME = 0.01
"""s of simulated time between two drains of the probe buffer (and progress updates)."""

_threads_fixed: str | None = None
"""RAYON_NUM_THREADS when the first Simulation of this process was created."""


def _extension() -> Any:
    try:
        from rsmps import _rsmps
    except ImportError as e:
        raise RsmpsError(
            f"the Rust extension rsmps._rsmps is not built ({e}); run `make dev`"
        ) from e
    return _rsmps


def simulation_params(case: Case) -> dict[str, object]:
    """The `params` dict of `Simulation` (docs/core-api.md) for `case`, SI units."""
    gravity = [0.0] * (case.dimension - 1) + [-case.fluid.gravity]
    return {
        "spacing": case.spacing,
        "time_step": case.time.step,
        "density": case.fluid.density,
        "viscosity": case.fluid.viscosity,
        "gravity": gravity,
        **vars(case.solver),
    }


def effective_threads(threads: int | None = None) -> int:
    """The number of threads the core will use: `threads`, else RAYON_NUM_THREADS, else CPUs."""
    if threads is not None:
        return threads
    env = os.environ.get("RAYON_NUM_THREADS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _set_threads(threads: int | None) -> None:
    global _threads_fixed
    if threads is not None:
        if threads < 1:
            raise CaseError(f"threads = {threads}: must be >= 1")
        if _threads_fixed is not None and _threads_fixed != str(threads):
            warnings.warn(
                f"threads = {threads} ignored: the thread pool of this process was already started "
                f"with RAYON_NUM_THREADS = {_threads_fixed or 'unset'}",
                stacklevel=3,
            )
        os.environ["RAYON_NUM_THREADS"] = str(threads)
    if _threads_fixed is None:
        _threads_fixed = os.environ.get("RAYON_NUM_THREADS", "")


@contextlib.contextmanager
def _solver_errors() -> Iterator[None]:
    """Re-raise the extension's SolverError as `rsmps.SolverError` (the one translation point)."""
    ext = _extension()
    try:
        yield
    except ext.SolverError as e:
        raise SolverError(str(e)) from e


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold back Ctrl-C while a batch is written, so no dataset is left half-appended."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received and callable(previous):
        previous(signal.SIGINT, None)


def create_simulation(
    case: Case, particles: Particles, *, threads: int | None = None
) -> Simulation:
    """A core `Simulation` at t = 0 with the particles at rest, the case's probes added and its
    motion set."""
    ext = _extension()
    _set_threads(threads)
    with _solver_errors():
        try:
            sim: Simulation = ext.Simulation(
                particles.positions,
                np.zeros_like(particles.positions),
                particles.kind,
                simulation_params(case),
                particles.domain_min.tolist(),
                particles.domain_max.tolist(),
            )
        except ValueError as e:
            raise CaseError(f"{case.path}: rejected by the solver core: {e}") from e
        for p in case.probes:
            if p.kind == "pressure":
                assert p.radius is not None
                sim.add_pressure_probe(list(p.position), list(p.normal), p.radius)
            elif p.kind == "elevation":
                assert p.radius is not None
                sim.add_elevation_probe(list(p.position), p.radius)
            else:
                sim.add_force_probe(*p.axis_side(case.dimension))
        if case.motion is not None:
            try:
                sim.set_motion(*case.motion.core_arguments())
            except ValueError as e:
                raise CaseError(f"{case.path}: [motion] rejected by the solver core: {e}") from e
        every_step = case.output.probe_rate * case.time.step >= 1.0 - 1e-9
        sim.set_probe_interval(0.0 if every_step else 1.0 / case.output.probe_rate)
    return sim


@dataclass(frozen=True)
class Result:
    """What a finished run produced."""

    out_dir: Path
    results: Path
    """results.h5"""
    steps: int
    wall_time: float
    """s"""
    status: str

    def probe(self, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(time s, value) of probe `name`, read from results.h5 (value in the probe's units:
        Pa, m, N or N/m; see its `units` attribute)."""
        with h5py.File(self.results, "r") as f:
            probes = f["probes"]
            if name not in probes:
                raise KeyError(f"no probe {name!r}; probes: {', '.join(probes)}")
            return probes[name]["time"][()], probes[name]["value"][()]


def run(
    case: Case | str | Path,
    out_dir: str | Path,
    *,
    threads: int | None = None,
    progress: bool = True,
    snapshot_after: float = 0.0,
    verbose: bool = False,
) -> Result:
    """Run `case` to its end time, writing results.h5 and probes.csv into `out_dir`, and
    particles.vtkhdf when `output.snapshot_interval` > 0 (rsmps.snapshots).

    `threads`: rayon threads (see the module docstring). `progress`: a status line on stderr
    (rsmps.progress); `verbose`: a line per chunk and one per snapshot instead.
    `snapshot_after`: s, no particle snapshot before this time (the study keeps only the last
    period).
    Raises `CaseError`, `SolverError` (numerical trouble, with time, step, particle and value) or
    KeyboardInterrupt; the output written so far stays valid and records the status.
    """
    if not isinstance(case, Case):
        case = load_case(case)
    out_dir = Path(out_dir)
    end = case.time.end
    n_chunks = max(1, math.ceil(end / CHUNK_TIME - 1e-9))
    bar = Progress(end, sys.stderr, enabled=progress, verbose=verbose)
    start = _time.perf_counter()
    with (
        ResultsWriter(out_dir, case, threads=effective_threads(threads)) as writer,
        SnapshotWriter(out_dir, case, after=snapshot_after) as snapshots,
    ):
        sim = create_simulation(case, build_tank(case), threads=threads)
        snapshots.maybe_write(sim)
        initial = sim.stats()
        if "threads" in initial:  # the pool the core really uses
            writer.set_threads(int(initial["threads"]))
        pcg_total = int(initial["pcg_iterations"])
        steps_before = int(sim.step_count)

        def record() -> int:
            with _sigint_deferred():
                return _record()

        def _record() -> int:
            nonlocal pcg_total, steps_before
            t, value, validity = sim.take_probe_samples()
            writer.append_probes(t, value, validity)
            steps = int(sim.step_count)
            total = int(sim.stats()["pcg_iterations"])
            last = int(sim.last_step_stats()["pcg_iterations"]) if steps > 0 else 0
            mean = (total - pcg_total) / (steps - steps_before) if steps > steps_before else 0.0
            writer.append_run(steps, float(sim.time), last, mean)
            pcg_total, steps_before = total, steps
            writer.set_progress(steps, _time.perf_counter() - start)
            writer.flush()
            return last

        for i in range(1, n_chunks + 1):
            target = end if i == n_chunks else i * CHUNK_TIME
            try:
                with _solver_errors():
                    sim.advance_to(target)
            except BaseException:
                with contextlib.suppress(Exception):
                    record()
                raise
            record()
            with _sigint_deferred():
                if snapshots.maybe_write(sim):
                    bar.note(f"snapshot {snapshots.count} at t = {float(sim.time):.4g} s")
            bar.update(sim, writer.steps, writer.wall_time_s, final=i == n_chunks)
    return Result(
        out_dir=out_dir,
        results=writer.results_path,
        steps=writer.steps,
        wall_time=writer.wall_time_s,
        status="completed",
    )
