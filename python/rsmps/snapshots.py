"""Particle snapshots: `particles.h5`, the fluid particles every `output.snapshot_interval` s.

Layout (tank frame, SI units):

- `/snapshots/<k>` (k = 0, 1, ... in time order), one group per snapshot, attribute `time` (s,
  the simulated time the snapshot was really taken at) and datasets `positions` (N_fluid, D) m,
  `pressure` (N_fluid,) Pa, `free_surface` (N_fluid,) bool. Positions and pressures are stored
  as float32 (enough for pictures, half the size; at the seed's l0 = 5 mm a snapshot is ~9 MB).
- root attributes: `interval` (s), `after` (s, no snapshot before this time), `dimension`,
  `n_fluid`, `spacing` (m), `tank_size` (m).

The run loop advances the core in chunks (run.CHUNK_TIME); a snapshot falls due at t = k *
interval and is taken at the first chunk end at or after that time (its real time is recorded).
Once taken, the next due time is the first multiple of the interval after it, so an interval
shorter than a chunk gives one snapshot per chunk. The file is flushed after every snapshot, so
it stays readable after a crash, Ctrl-C or `kill`.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rsmps.errors import RsmpsError

if TYPE_CHECKING:
    from rsmps.case import Case

FILE_NAME = "particles.h5"
_EPS = 1e-9
"""s: tolerance on due times (chunk ends are sums of time steps)."""


class SnapshotWriter:
    """Appends fluid-particle snapshots to `out_dir/particles.h5`; a context manager.

    `interval` 0 writes nothing (and creates no file). `after`: no snapshot before this time.
    """

    def __init__(
        self, out_dir: str | Path, case: Case, *, interval: float | None = None, after: float = 0.0
    ) -> None:
        self.path = Path(out_dir) / FILE_NAME
        self.case = case
        self.interval = case.output.snapshot_interval if interval is None else interval
        self.after = after
        self.count = 0
        self._next_due = self._due_at_or_after(after)
        self._h5: h5py.File | None = None

    @property
    def enabled(self) -> bool:
        return self.interval > 0.0

    def _due_at_or_after(self, t: float) -> float:
        if not self.enabled:
            return math.inf
        return math.ceil(t / self.interval - _EPS) * self.interval

    def __enter__(self) -> SnapshotWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def open(self) -> None:
        """Create the file (replacing an old one); with interval 0, remove a stale one instead."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.enabled:
            self.path.unlink(missing_ok=True)
            return
        h5 = h5py.File(self.path, "w")
        self._h5 = h5
        h5.attrs["interval"] = self.interval
        h5.attrs["after"] = self.after
        h5.attrs["dimension"] = self.case.dimension
        h5.attrs["spacing"] = self.case.spacing
        h5.attrs["tank_size"] = np.asarray(self.case.tank.size, dtype=np.float64)
        h5.create_group("snapshots")
        h5.flush()

    def position(self) -> dict[str, float]:
        """Where the writer stands, for a checkpoint: snapshots written and the next due time."""
        return {"count": self.count, "next_due": self._next_due}

    def resume(self, position: dict[str, float]) -> None:
        """Instead of `open()`: reopen the file of an earlier run at `position` (from
        `position()`), dropping the snapshots written after it."""
        if not self.enabled:
            self.open()
            return
        count = int(position["count"])
        if not self.path.is_file():
            raise RsmpsError(f"{self.path}: missing; the checkpoint recorded {count} snapshots")
        h5 = h5py.File(self.path, "a")
        snaps = h5["snapshots"]
        if len(snaps) < count:
            h5.close()
            raise RsmpsError(
                f"{self.path}: {len(snaps)} snapshots, the checkpoint recorded {count}"
            )
        for name in [k for k in snaps if int(k) >= count]:
            del snaps[name]
        h5.flush()
        self._h5 = h5
        self.count = count
        self._next_due = float(position["next_due"])

    def due(self, t: float) -> bool:
        """Whether a snapshot is due at simulated time `t` (a chunk end)."""
        return t >= self._next_due - _EPS

    def maybe_write(self, sim: Any) -> bool:
        """Write a snapshot of `sim` if one is due at `sim.time`; returns whether it wrote."""
        t = float(sim.time)
        if self._h5 is None or not self.due(t):
            return False
        self.write(sim)
        return True

    def write(self, sim: Any) -> None:
        """Append a snapshot of the fluid particles of `sim` at its current time."""
        assert self._h5 is not None, "SnapshotWriter is not open"
        t = float(sim.time)
        fluid = np.asarray(sim.kind) == 0
        g = self._h5["snapshots"].create_group(str(self.count))
        g.attrs["time"] = t
        positions = np.asarray(sim.positions)[fluid]
        g.create_dataset("positions", data=positions.astype(np.float32))
        g.create_dataset("pressure", data=np.asarray(sim.pressures)[fluid].astype(np.float32))
        g.create_dataset("free_surface", data=np.asarray(sim.free_surface)[fluid].astype(bool))
        g["positions"].attrs["units"] = "m"
        g["pressure"].attrs["units"] = "Pa"
        self._h5.attrs["n_fluid"] = int(fluid.sum())
        self._h5.flush()
        self.count += 1
        self._next_due = (math.floor(t / self.interval + _EPS) + 1) * self.interval

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None


class Snapshot:
    """One snapshot read back: time (s), positions (N, D) m, pressure (N,) Pa, free_surface."""

    def __init__(
        self,
        time: float,
        positions: NDArray[np.float64],
        pressure: NDArray[np.float64],
        free_surface: NDArray[np.bool_],
    ) -> None:
        self.time = time
        self.positions = positions
        self.pressure = pressure
        self.free_surface = free_surface


def snapshot_times(path: str | Path) -> NDArray[np.float64]:
    """The times (s) of the snapshots in `path` (particles.h5), in order."""
    with h5py.File(path, "r") as f:
        snaps = f["snapshots"]
        return np.array([snaps[str(k)].attrs["time"] for k in range(len(snaps))], dtype=float)


def read_snapshot(path: str | Path, index: int) -> Snapshot:
    """Snapshot number `index` of `path` (particles.h5)."""
    with h5py.File(path, "r") as f:
        g = f["snapshots"][str(index)]
        return Snapshot(
            float(g.attrs["time"]),
            g["positions"][()].astype(np.float64),
            g["pressure"][()].astype(np.float64),
            g["free_surface"][()].astype(bool),
        )


def nearest_snapshot(path: str | Path, t: float) -> Snapshot | None:
    """The snapshot of `path` nearest in time to `t`, or None when the file has none."""
    times = snapshot_times(path)
    if len(times) == 0:
        return None
    return read_snapshot(path, int(np.argmin(np.abs(times - t))))
