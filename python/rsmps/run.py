"""The run loop: build the tank, drive the core in chunks, stream probes and statistics to disk.

Threads: every `Simulation` runs on its own pool of `threads` threads (default: the
environment variable `RAYON_NUM_THREADS`, else every CPU), so runs of one process may use
different counts. Results do not depend on the thread count (the core is deterministic).
"""

from __future__ import annotations

import contextlib
import io
import math
import signal
import sys
import threading
import time as _time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np
from numpy.typing import NDArray

from rsmps.case import load_case
from rsmps.case_model import Case
from rsmps.checkpoint import (
    Checkpoint,
    check_case,
    read_checkpoint,
    write_checkpoint,
)
from rsmps.errors import STOP_SIGNALS, OutputError, RsmpsError, RunInterrupted, stop_on_signals
from rsmps.extension import extension
from rsmps.geometry import Particles, build_tank
from rsmps.output import ResultsWriter
from rsmps.progress import Progress
from rsmps.run_dir import RunDir, room, write_failure
from rsmps.snapshots import SnapshotWriter

if TYPE_CHECKING:
    from rsmps._rsmps import Simulation

CHUNK_TIME = 0.01
"""s of simulated time between two drains of the probe buffer (and progress updates)."""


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


def spill_params(case: Case, particles: Particles) -> dict[str, object]:
    """An open tank's `spill_height`: the top of its walls, above which a fluid particle that
    leaves the domain has spilled over them (the core takes it out of the flow; any other exit
    stops the run)."""
    if case.tank.closed:
        return {}
    return {"spill_height": float(particles.lattice.inner_max[-1])}


@contextlib.contextmanager
def _signals_deferred(drop: bool = False) -> Iterator[None]:
    """Hold back the stop signals while a batch is written, so no dataset is left
    half-appended, and deliver the first afterwards; `drop`: ignore them instead (while the run
    is already stopping on one)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in STOP_SIGNALS
    }
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if received and not drop:
        handler = previous[received[0]]
        if callable(handler):
            handler(received[0], None)


def create_simulation(
    case: Case, particles: Particles, *, threads: int | None = None
) -> Simulation:
    """A core `Simulation` at t = 0 with the particles at rest, the case's probes added and its
    motion set; `CaseError` (from the core, naming the parameter or array) when the core rejects
    what the case gives it."""
    ext = extension()
    sim: Simulation = ext.Simulation(
        particles.positions,
        np.zeros_like(particles.positions),
        particles.kind,
        simulation_params(case) | spill_params(case, particles),
        particles.domain_min.tolist(),
        particles.domain_max.tolist(),
        threads=threads,
    )
    for p in case.probes:
        if p.kind == "pressure":
            assert p.radius is not None and p.diameter is not None
            sim.add_pressure_probe(list(p.position), list(p.normal), p.radius, p.diameter)
        elif p.kind == "elevation":
            assert p.radius is not None
            sim.add_elevation_probe(list(p.position), p.radius)
        else:
            sim.add_force_probe(*p.axis_side(case.dimension))
    if case.motion is not None:
        sim.set_motion(*case.motion.core_arguments())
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
    spilled: int = 0
    """fluid particles spilled over an open tank's walls (taken out of the flow)"""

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
    restart: bool = False,
    overwrite: bool = False,
    verbose: bool = False,
) -> Result:
    """Run `case` to its end time, writing results.h5 and probes.csv into `out_dir`, and
    particles.vtkhdf when `output.snapshot_interval` > 0 (rsmps.snapshots), and a checkpoint.h5
    every `output.checkpoint_interval` s of simulated time and at the end (rsmps.checkpoint).

    `threads`: rayon threads (see the module docstring). `progress`: a status line on stderr
    (rsmps.progress); `verbose`: a line per chunk and one per snapshot instead.
    `snapshot_after`: s, no particle snapshot before this time (the study keeps only the last
    period). `restart`: continue the run in `out_dir` from its checkpoint.h5; `case` must be the
    case it was written for (only `time.end` and `output.checkpoint_interval` may differ). The
    outputs are cut back to the checkpoint and appended to: the result is bitwise that of a
    straight run.

    The run locks `out_dir` for its lifetime and refuses one another run holds, and one holding
    an earlier run unless `restart` or `overwrite` (replace it, once this run's first chunk is
    written; rsmps.run_dir).

    Raises `CaseError`, `SolverError` (numerical trouble, with time, step, particle and value;
    the last checkpoint stays), `RunInterrupted` (Ctrl-C, SIGTERM or SIGHUP: the run stopped at
    the end of a step, outputs flushed, checkpoint written) or KeyboardInterrupt (before the
    first step; `rsmps.errors.Terminated` for SIGTERM and SIGHUP); the output written so far
    stays valid and records the status.
    """
    if not isinstance(case, Case):
        case = load_case(case)
    run_dir = RunDir(out_dir, restart=restart, overwrite=overwrite)
    with stop_on_signals(), run_dir:
        ckpt: Checkpoint | None = None
        if restart:
            ckpt = read_checkpoint(run_dir.path)
            check_case(case, ckpt)
        sim = create_simulation(case, build_tank(case), threads=threads)
        if ckpt is not None:
            sim.restore(ckpt.core)
        loop = _Loop(case, run_dir.path, sim, ckpt, progress, verbose, snapshot_after)
        run_dir.set_aside()
        try:
            return loop.run(run_dir.commit)
        except KeyboardInterrupt:
            run_dir.commit()  # the new run stopped with a checkpoint: it replaces the old
            raise
        except BaseException:
            run_dir.roll_back()
            raise


class _Loop:
    """The chunked run loop of `run`: advance, drain the core's buffers into the files,
    snapshots and checkpoints at chunk ends; on Ctrl-C a last drain and checkpoint."""

    def __init__(
        self,
        case: Case,
        out_dir: Path,
        sim: Simulation,
        ckpt: Checkpoint | None,
        progress: bool,
        verbose: bool,
        snapshot_after: float,
    ) -> None:
        self.case, self.out_dir, self.sim, self.ckpt = case, out_dir, sim, ckpt
        self.end = case.time.end
        interval = case.output.snapshot_interval
        self.chunk = min(CHUNK_TIME, interval) if interval > 0 else CHUNK_TIME
        """simulated time between two chunk ends, s: a snapshot interval shorter than CHUNK_TIME
        shortens it, so that every snapshot falls on a chunk end"""
        self.n_chunks = max(1, math.ceil(self.end / self.chunk - 1e-9))
        self.bar = Progress(
            self.end, sys.stderr, enabled=progress, verbose=verbose, t0=float(sim.time)
        )
        self.writer = ResultsWriter(
            out_dir,
            case,
            threads=int(sim.threads),
            resume=ckpt.results if ckpt is not None else None,
        )
        self.snapshots = SnapshotWriter(out_dir, case, after=snapshot_after)
        self.t0, self.step0 = float(sim.time), int(sim.step_count)
        self.wall0 = float(ckpt.results["wall_time_s"]) if ckpt is not None else 0.0
        self.start = _time.perf_counter()
        self.chunk_step = self.step0
        """step of the last row of /run/chunks"""
        self.spilled = int(sim.spilled)
        """fluid particles spilled over the walls so far (noted as the count grows)"""
        self.next_checkpoint = self._checkpoint_due_after(self.t0)
        self.flushed = self.t0
        """s: simulated time up to which the files are written and flushed"""
        self.checkpointed: float | None = self.t0 if ckpt is not None else None
        """s: time of the last checkpoint written, if any"""
        self.broken = False
        """whether a write failed (nothing more is written then)"""
        self.sizes = self._sizes()
        self.growth = 0
        """bytes: the most the output files grew in one chunk"""

    def target(self, i: int) -> float:
        """End time of chunk i = 1 .. n_chunks, s."""
        return self.end if i == self.n_chunks else i * self.chunk

    def _checkpoint_due_after(self, t: float) -> float:
        interval = self.case.output.checkpoint_interval
        if interval <= 0.0:
            return math.inf
        return (math.floor(t / interval + 1e-9) + 1) * interval

    def wall(self) -> float:
        """s of wall time since the run first started (restarts add up)."""
        return self.wall0 + _time.perf_counter() - self.start

    def _sizes(self) -> list[int]:
        paths = (self.writer.results_path, self.writer.csv_path, self.snapshots.path)
        return [p.stat().st_size if p.exists() else 0 for p in paths]

    def short_of_room(self) -> str | None:
        """Why the next chunk's writes and a checkpoint might not fit (twice the most the
        files grew in one chunk, twice the checkpoint's size, 64 KiB), or None when they fit."""
        sizes = self._sizes()
        self.growth = max(self.growth, sum(sizes) - sum(self.sizes))
        self.sizes = sizes
        ckpt = self.out_dir / "checkpoint.h5"
        ckpt_size = ckpt.stat().st_size if ckpt.exists() else 64 * len(self.sim.kind)
        need = 2 * self.growth + 2 * ckpt_size + 64 * 1024
        left = room(self.out_dir, max(sizes))
        if left >= need:
            return None
        return (
            f"{self.out_dir}: {max(left, 0) / 1024**2:.3g} MiB left for the output (free disk "
            f"space, ulimit -f), the run needs about {need / 1024**2:.3g} MiB more"
        )

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """A failed write (disk full, I/O error) as one `OutputError` naming what is kept; what
        h5py prints while its handles of the failed file fail to close is dropped."""
        stderr, sys.stderr = sys.stderr, io.StringIO()
        try:
            yield
        except RsmpsError:
            raise
        except (OSError, RuntimeError) as e:
            self.broken = True
            traceback.clear_frames(e.__traceback__)
            self.writer.abandon()
            self.snapshots.abandon()
            kept = f"probes.csv holds the run up to t = {self.flushed:.6g} s"
            if self.checkpointed is not None:
                kept += f", checkpoint.h5 its state at t = {self.checkpointed:.6g} s"
            kept += " (results.h5 may not open)"
            raise OutputError(
                f"{self.out_dir}: writing the output failed at t = {float(self.sim.time):.6g} s "
                f"({write_failure(e)}); {kept}",
                broken=True,
            ) from None
        else:
            stderr.write(sys.stderr.getvalue())
        finally:
            sys.stderr = stderr

    def record(self) -> int:
        """Drain probe samples and step records into the files, flush; returns the PCG
        iterations of the last step."""
        with self._writing():
            return self._record()

    def _record(self) -> int:
        sim, writer = self.sim, self.writer
        writer.append_probes(*sim.take_probe_samples())
        writer.append_steps(*sim.take_step_log())
        steps, wall = int(sim.step_count), self.wall()
        if steps > self.chunk_step:
            writer.append_chunk(steps, float(sim.time), wall)
            self.chunk_step = steps
        spilled = int(sim.spilled)
        if spilled > self.spilled:
            self.bar.note(
                f"{spilled} fluid particle(s) spilled over the tank's walls by t = "
                f"{float(sim.time):.4g} s (taken out of the flow)"
            )
            self.spilled = spilled
        writer.set_progress(steps, wall, spilled)
        writer.flush()
        self.flushed = float(sim.time)
        return int(sim.last_step_stats()["pcg_iterations"]) if steps > 0 else 0

    def checkpoint(self) -> Path:
        t = float(self.sim.time)
        with self._writing():
            path = write_checkpoint(
                self.out_dir,
                self.sim,
                self.case,
                self.writer.position(t),
                self.snapshots.position(),
            )
        self.checkpointed = t
        return path

    def finish_chunk(self, i: int) -> int:
        """The work at the end of chunk i (safe to repeat): drain, snapshot, checkpoint; when
        the disk is nearly full, a checkpoint and `OutputError` instead of the snapshot."""
        short = self.short_of_room()
        last = self.record()
        t = float(self.sim.time)
        if short is not None:
            self.checkpoint()
            raise OutputError(
                f"{short}; stopped at t = {t:.6g} s with a checkpoint: make room and continue "
                "with --restart"
            )
        with self._writing():
            wrote = self.snapshots.maybe_write(self.sim)
        if wrote:
            self.bar.note(f"snapshot {self.snapshots.count} at t = {t:.4g} s")
        if i < self.n_chunks and t >= self.next_checkpoint - 1e-9:
            self.checkpoint()
            self.next_checkpoint = self._checkpoint_due_after(t)
        return last

    def run(self, started: Callable[[], None]) -> Result:
        """The loop; `started()` is called once the first chunk is on disk."""
        sim, writer, snapshots = self.sim, self.writer, self.snapshots
        dt = self.case.time.step
        first = next(
            (i for i in range(1, self.n_chunks + 1) if self.target(i) > self.t0 + 0.5 * dt),
            self.n_chunks + 1,
        )
        with contextlib.ExitStack() as stack:
            stack.enter_context(writer)
            if self.ckpt is not None:
                snapshots.resume(self.ckpt.snapshots)
            else:
                snapshots.open()
            stack.callback(snapshots.close)
            if self.ckpt is None:
                with _signals_deferred():
                    snapshots.maybe_write(sim)
            i = first
            try:
                for i in range(first, self.n_chunks + 1):
                    sim.advance_to(self.target(i))
                    with _signals_deferred():
                        self.finish_chunk(i)
                    started()
                    self.bar.update(
                        sim,
                        int(sim.step_count) - self.step0,
                        _time.perf_counter() - self.start,
                        final=i == self.n_chunks,
                    )
                with _signals_deferred():
                    self.record()
                    self.checkpoint()
                started()
            except KeyboardInterrupt as e:
                with _signals_deferred(drop=True):
                    if i <= self.n_chunks and sim.time >= self.target(i) - 0.5 * dt:
                        self.finish_chunk(i)
                    else:
                        self.record()
                    path = self.checkpoint()
                raise RunInterrupted(
                    float(sim.time),
                    int(sim.step_count),
                    path,
                    self.out_dir,
                    getattr(e, "signum", signal.SIGINT),
                ) from None
            except BaseException:
                if not self.broken:
                    with contextlib.suppress(Exception):
                        self.record()
                raise
        return Result(
            out_dir=self.out_dir,
            results=writer.results_path,
            steps=writer.steps,
            wall_time=writer.wall_time_s,
            status="completed",
            spilled=self.spilled,
        )
