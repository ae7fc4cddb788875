"""Run output: `results.h5` (probe histories, the resolved case, run metadata) and `probes.csv`.

Layout of results.h5:

- `/case`: the resolved case as JSON text (attribute `file`: the case file's path).
- `/probes/<name>/time` (s), `/probes/<name>/value` (Pa for pressure, m for elevation, N for a
  3D force, N/m for a 2D force), `/probes/<name>/validity` (0..1): resizable float64 datasets,
  appended as samples arrive. Group attributes: kind, units, method, and by kind position,
  normal, radius (pressure), position, radius (elevation), wall (force).
- `/run`: attributes version, git_commit, threads, wall_time_s, steps, status ("running", then
  "completed", "interrupted" (Ctrl-C), "terminated" (SIGTERM, SIGHUP) or "failed: <message>"),
  restarts (the times, s, of the checkpoints the run was restarted from); datasets
  `pcg_iterations` and `pcg_residual` with one row per time step (row k: step k + 1), and
  `chunks/step`, `chunks/time` (s), `chunks/wall_time_s` with one row per chunk of the run loop.

Both files are flushed after every appended batch, so they stay readable after a crash, Ctrl-C or
`kill` up to the last batch. results.h5 is written without HDF5's file lock (the run directory's
lock, rsmps.run_dir, keeps other runs out), so another process may read it while the run writes
it; a read that meets a flush half-way fails, and the next one succeeds. A restart
(`ResultsWriter(..., resume=position)`) reopens them and cuts everything written after the
checkpoint's `position()`.
"""

from __future__ import annotations

import contextlib
import csv
import os
import subprocess
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING

import h5py
import numpy as np
from numpy.typing import ArrayLike

from rsmps._version import __version__
from rsmps.case_schema import probe_units
from rsmps.errors import RsmpsError, stop_status
from rsmps.run_dir import no_link

if TYPE_CHECKING:
    from rsmps.case_model import Case

PRESSURE_METHOD = (
    "p = the mean pressure over the sensor's face, a disc (2D: a segment) of `diameter` on the "
    "wall centred on the sensor point, each point of the face taking the pressure of its nearest "
    "wall particle in the wall plane; raw, unfiltered, one sample per step by default. "
    "validity = sum over the fluid particles within `radius` of W (the MPS kernel of seed eq. (2), "
    "re = radius) / the same sum over the lattice nodes at least one "
    "spacing inside the wall: about 1 when wetted (above 1 when compressed), 0 when dry."
)
"""Description of the pressure probe stored with each probe (the core computes the average)."""

ELEVATION_METHOD = (
    "wave gauge on the vertical line at `position` (tank frame): the value, m, is the first height "
    "above the bottom where the fluid fraction sum over fluid particles of W(r_j, radius) / n0 "
    "along the line drops below 1/2, W the MPS kernel of seed eq. (2) with re = radius; raw, "
    "unfiltered. validity = 1 when the gauge found the surface, 0 when it lost it."
)
FORCE_METHOD = (
    "pressure force on the tank wall `wall`: sum over its wall particles of p_w l0^(D-1), "
    "positive pushing outwards; N in 3D, N/m in 2D; raw, unfiltered. validity = 1."
)
METHODS = {"pressure": PRESSURE_METHOD, "elevation": ELEVATION_METHOD, "force": FORCE_METHOD}
"""The method text stored with each probe, by kind (definitions of docs/core-api.md)."""

_CHUNK_ROWS = 4096
ABANDONED: list[h5py.File] = []
"""HDF5 files a write failed in, held open until the process ends (`ResultsWriter.abandon`)."""


def git_commit(source: Path | None = None) -> str:
    """`git rev-parse HEAD` of the tree holding `source` (default: this package), or "unknown"."""
    where = source if source is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def _appendable(group: h5py.Group, name: str, dtype: type) -> h5py.Dataset:
    return group.create_dataset(
        name, shape=(0,), maxshape=(None,), chunks=(_CHUNK_ROWS,), dtype=dtype
    )


def _append(dataset: h5py.Dataset, values: np.ndarray) -> None:
    n = dataset.shape[0]
    dataset.resize((n + len(values),))
    dataset[n:] = values


def _open_csv(path: Path, flags: int) -> IO[str]:
    """`path` opened for writing text with `flags`, never through a symbolic link."""
    fd = os.open(path, os.O_WRONLY | os.O_NOFOLLOW | os.O_CLOEXEC | flags, 0o644)
    return open(fd, "w", newline="", encoding="utf-8")  # noqa: SIM115


_RUN_STEP = (("pcg_iterations", np.int64), ("pcg_residual", np.float64))
"""Per-step datasets of /run."""
_RUN_CHUNK = (("step", np.int64), ("time", np.float64), ("wall_time_s", np.float64))
"""Per-chunk datasets of /run/chunks."""


RESULTS_POSITION = (
    "time",
    "probe_rows",
    "step_rows",
    "chunk_rows",
    "csv_bytes",
    "steps",
    "wall_time_s",
)
"""The keys of `ResultsWriter.position()`, which a checkpoint stores as the attributes of
`/results`."""


class ResultsWriter:
    """Writes `results.h5` and `probes.csv` into `out_dir`; use it as a context manager.

    On leaving the `with` block the run status is written ("completed", "interrupted" or
    "terminated" on a KeyboardInterrupt (`rsmps.errors.stop_status`), "failed: <message>" on any
    other exception) and both files are closed.

    `resume`: a `position()` recorded with a checkpoint: `open()` then reopens the files of that
    run and cuts what was written after it, instead of creating them.
    """

    def __init__(
        self,
        out_dir: str | Path,
        case: Case,
        *,
        threads: int | None = None,
        resume: Mapping[str, float] | None = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.results_path = self.out_dir / "results.h5"
        self.csv_path = self.out_dir / "probes.csv"
        self.case = case
        self.threads = threads
        self.steps = 0
        self.wall_time_s = 0.0
        self._resume = dict(resume) if resume is not None else None
        self._probe_rows = 0
        self._step_rows = 0
        self._chunk_rows = 0
        self._h5: h5py.File | None = None
        self._csv_file: IO[str] | None = None

    def __enter__(self) -> ResultsWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            status = "completed"
        elif isinstance(exc, KeyboardInterrupt):
            status = stop_status(exc)
        else:
            status = f"failed: {exc}"
        if exc is None:
            self.close(status)
            return
        with contextlib.suppress(Exception):  # the run's own error is the one to report
            self.close(status)

    def open(self) -> None:
        """Create both files, write the case and the probe metadata, set status "running" (or
        reopen them, see `resume`)."""
        if self._resume is not None:
            self._reopen(self._resume)
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        h5 = h5py.File(self.results_path, "x", locking=False)
        self._h5 = h5
        case_ds = h5.create_dataset("case", data=self.case.to_json(), dtype=h5py.string_dtype())
        case_ds.attrs["file"] = str(self.case.path)
        probes = h5.create_group("probes")
        for p in self.case.probes:
            units = probe_units(p.kind, self.case.dimension)
            g = probes.create_group(p.name)
            g.attrs["kind"] = p.kind
            if p.kind == "force":
                g.attrs["wall"] = str(p.wall)
            else:
                g.attrs["position"] = np.asarray(p.position)
                g.attrs["radius"] = float(p.radius or 0.0)
            if p.kind == "pressure":
                g.attrs["normal"] = np.asarray(p.normal)
                g.attrs["diameter"] = float(p.diameter or 0.0)
            g.attrs["units"] = units
            g.attrs["method"] = METHODS[p.kind]
            for name in ("time", "value", "validity"):
                _appendable(g, name, np.float64)
            g["time"].attrs["units"] = "s"
            g["value"].attrs["units"] = units
            g["validity"].attrs["units"] = "1"
        run = h5.create_group("run")
        run.attrs["version"] = __version__
        run.attrs["git_commit"] = git_commit()
        run.attrs["threads"] = self.threads if self.threads is not None else 0
        run.attrs["wall_time_s"] = 0.0
        run.attrs["steps"] = 0
        run.attrs["status"] = "running"
        run.attrs["restarts"] = np.zeros(0)
        for name, dtype in _RUN_STEP:
            _appendable(run, name, dtype)
        run["pcg_residual"].attrs["units"] = "1"
        chunks = run.create_group("chunks")
        for name, dtype in _RUN_CHUNK:
            _appendable(chunks, name, dtype)
        chunks["time"].attrs["units"] = "s"
        chunks["wall_time_s"].attrs["units"] = "s"
        h5.flush()

        self._csv_file = _open_csv(self.csv_path, os.O_CREAT | os.O_EXCL)
        self._csv = csv.writer(self._csv_file)
        dim = self.case.dimension
        self._csv.writerow(
            ["time [s]", *(f"{p.name} [{probe_units(p.kind, dim)}]" for p in self.case.probes)]
        )
        self._csv_file.flush()

    def _reopen(self, pos: Mapping[str, float]) -> None:
        """Reopen both files of an earlier run and cut them back to `pos` (see `position`)."""
        rows = {k: int(pos[k]) for k in ("probe_rows", "step_rows", "chunk_rows", "csv_bytes")}
        where = f"{self.out_dir}: cannot restart"
        for path in (self.results_path, self.csv_path):
            no_link(path)
            if not path.is_file():
                raise RsmpsError(f"{where}: {path.name} is missing")
        csv_size = self.csv_path.stat().st_size
        if csv_size < rows["csv_bytes"]:
            raise RsmpsError(
                f"{where}: probes.csv has {csv_size} bytes, the checkpoint recorded "
                f"{rows['csv_bytes']}"
            )
        try:
            h5 = h5py.File(self.results_path, "r+", locking=False)
        except OSError as e:
            raise RsmpsError(f"{where}: results.h5 does not open ({e})") from e
        try:
            run = h5["run"]
            cut: list[tuple[h5py.Dataset, int]] = []
            for p in self.case.probes:
                for name in ("time", "value", "validity"):
                    cut.append((h5["probes"][p.name][name], rows["probe_rows"]))
            cut += [(run[name], rows["step_rows"]) for name, _ in _RUN_STEP]
            cut += [(run["chunks"][name], rows["chunk_rows"]) for name, _ in _RUN_CHUNK]
        except KeyError as e:
            h5.close()
            raise RsmpsError(f"{where}: results.h5 lacks {e}") from e
        short = [(ds.name, ds.shape[0], n) for ds, n in cut if ds.shape[0] < n]
        if short:
            h5.close()
            name, have, n = short[0]
            raise RsmpsError(
                f"{where}: {name} of results.h5 has {have} rows, the checkpoint recorded {n} "
                "(is results.h5 an older copy?)"
            )
        for ds, n in cut:
            ds.resize((n,))
        self._h5 = h5
        self._probe_rows, self._step_rows = rows["probe_rows"], rows["step_rows"]
        self._chunk_rows = rows["chunk_rows"]
        self.steps, self.wall_time_s = int(pos["steps"]), float(pos["wall_time_s"])
        run.attrs["status"] = "running"
        run.attrs["restarts"] = np.append(run.attrs.get("restarts", np.zeros(0)), pos["time"])
        self.set_progress(self.steps, self.wall_time_s)
        if self.threads is not None:
            run.attrs["threads"] = self.threads
        h5.flush()
        self._csv_file = _open_csv(self.csv_path, os.O_APPEND)
        self._csv_file.truncate(rows["csv_bytes"])
        self._csv = csv.writer(self._csv_file)

    def position(self, time: float) -> dict[str, float]:
        """Flush, and return how far both files are written at simulated `time` (s): what a
        checkpoint records so that `resume` can cut back to it."""
        self.flush()
        assert self._csv_file is not None, "ResultsWriter is not open"
        values = (
            time,
            self._probe_rows,
            self._step_rows,
            self._chunk_rows,
            os.fstat(self._csv_file.fileno()).st_size,
            self.steps,
            self.wall_time_s,
        )
        return dict(zip(RESULTS_POSITION, values, strict=True))

    def append_probes(self, time: ArrayLike, value: ArrayLike, validity: ArrayLike) -> None:
        """Append K samples: `time` (K,) s, `value` and `validity` (K, M), M = number of probes."""
        assert self._h5 is not None, "ResultsWriter is not open"
        t = np.asarray(time, dtype=np.float64).reshape(-1)
        n_probes = len(self.case.probes)
        v = np.asarray(value, dtype=np.float64).reshape(len(t), n_probes)
        q = np.asarray(validity, dtype=np.float64).reshape(len(t), n_probes)
        if len(t) == 0:
            return
        for m, p in enumerate(self.case.probes):
            g = self._h5["probes"][p.name]
            _append(g["time"], t)
            _append(g["value"], v[:, m])
            _append(g["validity"], q[:, m])
        assert self._csv_file is not None
        self._csv.writerows(
            [repr(float(ti)), *(f"{x:.9g}" for x in row)] for ti, row in zip(t, v, strict=True)
        )
        self._probe_rows += len(t)

    def append_steps(
        self, step: ArrayLike, pcg_iterations: ArrayLike, pcg_residual: ArrayLike
    ) -> None:
        """Append the PCG iterations and final relative residual of K consecutive steps; `step`
        (K,) are their numbers, which must continue the rows written so far."""
        assert self._h5 is not None, "ResultsWriter is not open"
        k = np.asarray(step, dtype=np.int64).reshape(-1)
        if len(k) == 0:
            return
        expected = np.arange(self._step_rows + 1, self._step_rows + 1 + len(k))
        if not np.array_equal(k, expected):
            raise ValueError(
                f"steps {k[0]}..{k[-1]} do not continue the {self._step_rows} rows of /run"
            )
        run = self._h5["run"]
        _append(run["pcg_iterations"], np.asarray(pcg_iterations, dtype=np.int64).reshape(-1))
        _append(run["pcg_residual"], np.asarray(pcg_residual, dtype=np.float64).reshape(-1))
        self._step_rows += len(k)

    def append_chunk(self, step: int, time: float, wall_time_s: float) -> None:
        """Append one row of progress (end of a chunk of the run loop): step, time (s), wall
        time (s, since the run first started)."""
        assert self._h5 is not None, "ResultsWriter is not open"
        chunks = self._h5["run"]["chunks"]
        for name, value, dtype in (
            ("step", step, np.int64),
            ("time", time, np.float64),
            ("wall_time_s", wall_time_s, np.float64),
        ):
            _append(chunks[name], np.array([value], dtype=dtype))
        self._chunk_rows += 1

    def set_progress(self, steps: int, wall_time_s: float, spilled: int = 0) -> None:
        """Record the steps done, the wall time so far (s) and the fluid particles spilled over
        an open tank's walls."""
        self.steps, self.wall_time_s = steps, wall_time_s
        if self._h5 is not None:
            self._h5["run"].attrs["steps"] = steps
            self._h5["run"].attrs["wall_time_s"] = wall_time_s
            self._h5["run"].attrs["spilled_particles"] = spilled

    def flush(self) -> None:
        """Push everything appended so far to disk (both files)."""
        if self._h5 is not None:
            self._h5.flush()
        if self._csv_file is not None:
            self._csv_file.flush()

    def abandon(self) -> None:
        """After a failed write: let go of results.h5 without closing it (closing would write
        to it again; `ABANDONED` keeps it from being collected) and close probes.csv."""
        if self._h5 is not None:
            ABANDONED.append(self._h5)
            self._h5 = None
        self.close("")

    def close(self, status: str) -> None:
        """Write the final `status` and close both files (safe to call twice)."""
        h5, self._h5 = self._h5, None
        csv_file, self._csv_file = self._csv_file, None
        try:
            if h5 is not None:
                run = h5["run"]
                run.attrs["status"] = status
                run.attrs["steps"] = self.steps
                run.attrs["wall_time_s"] = self.wall_time_s
        finally:
            try:
                if h5 is not None:
                    h5.close()
            finally:
                if csv_file is not None:
                    csv_file.close()
