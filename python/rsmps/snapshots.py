"""Particle snapshots: `particles.vtkhdf`, every `output.snapshot_interval` s, as temporal VTKHDF.

The file is VTKHDF 2.0 temporal PolyData (the VTK file-format documentation, "VTKHDF format
specification": PolyData and Temporal Data), written with h5py alone and read by VTK's
`vtkHDFReader` (VTK >= 9.3) and ParaView >= 5.12 (File > Open, then play the time steps).
Each step holds the fluid and wall particles (dummy particles, the padding behind the walls,
are left out), tank frame, SI units:

- `/VTKHDF`, attributes `Version` = (2, 0), `Type` = "PolyData".
- `NumberOfPoints` (one entry per step) and `Points` (sum of them, 3) float32, m. A 2D case
  (x, z) is written as points (x, z, 0): the tank lies in the x-y plane of the viewer, up is +y.
- `Vertices`: one vertex cell per particle (`NumberOfCells`, `NumberOfConnectivityIds`: one
  entry per step; `Offsets`: N + 1 entries per step, `Connectivity`: N per step, ids local to
  the step). `Lines`, `Polygons`, `Strips` exist with zero cells (one offset 0 per step): VTK's
  reader needs all four topology groups.
- `PointData/velocity` (N, 3) float32 m/s (2D: (u, w, 0)), `pressure` float32 Pa, `kind` uint8
  (0 fluid, 1 wall), `free_surface` uint8 (1 on the free surface).
- `Steps`, attribute `NSteps`; datasets `Values` (time, s), `PartOffsets`, `NumberOfParts`
  (one part per step), `PointOffsets`, `CellOffsets` and `ConnectivityIdOffsets` (NSteps, 4:
  Vertices, Lines, Polygons, Strips), `PointDataOffsets/<array>`.
- root attributes (outside /VTKHDF, ignored by VTK): `interval` (s), `after` (s, no snapshot
  before this time), `dimension`, `n_fluid`, `n_points`, `spacing` (m), `tank_size` (m).

The run loop advances the core in chunks (run.CHUNK_TIME); a snapshot falls due at t = k *
interval and is taken at the first chunk end at or after that time (its real time is recorded).
Once taken, the next due time is the first multiple of the interval after it, so an interval
shorter than a chunk gives one snapshot per chunk. Every dataset is resizable and appended; the
step is recorded in `Steps` last and the file flushed, so after a crash, Ctrl-C or `kill -9` it
holds every snapshot up to the last flush.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
from numpy.typing import ArrayLike, NDArray

from rsmps.errors import RsmpsError
from rsmps.geometry import FLUID, WALL
from rsmps.output import ABANDONED
from rsmps.run_dir import no_link

if TYPE_CHECKING:
    from rsmps.case_model import Case

FILE_NAME = "particles.vtkhdf"
VERSION = (2, 0)
TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")
"""The four PolyData cell groups, in the order of the (NSteps, 4) step offsets."""
POINT_ARRAYS = ("velocity", "pressure", "kind", "free_surface")
_EPS = 1e-9
"""s: tolerance on due times (chunk ends are sums of time steps)."""
_CHUNK_ROWS = 1 << 16


def _appendable(group: h5py.Group, name: str, dtype: Any, width: int = 0) -> h5py.Dataset:
    """An empty dataset growing along its first axis; `width` > 0 gives (n, width)."""
    shape = (0, width) if width else (0,)
    maxshape = (None, width) if width else (None,)
    chunks = (_CHUNK_ROWS, width) if width else (_CHUNK_ROWS,)
    return group.create_dataset(name, shape=shape, maxshape=maxshape, chunks=chunks, dtype=dtype)


def _append(dataset: h5py.Dataset, rows: ArrayLike) -> int:
    """Append `rows` along axis 0; returns the row count before."""
    data = np.asarray(rows, dtype=dataset.dtype)
    n = dataset.shape[0]
    dataset.resize(n + data.shape[0], axis=0)
    dataset[n:] = data
    return n


SNAPSHOTS_POSITION = ("count", "next_due")
"""The keys of `SnapshotWriter.position()`, which a checkpoint stores as the attributes of
`/snapshots`."""


class SnapshotWriter:
    """Appends particle snapshots to `out_dir/particles.vtkhdf`; a context manager.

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
        self._cells = dict.fromkeys(TOPOLOGIES, 0)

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
        """Create the file (there must be none); with interval 0, remove a stale one instead."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.enabled:
            self.path.unlink(missing_ok=True)
            return
        h5 = h5py.File(self.path, "x", locking=False)
        self._h5 = h5
        h5.attrs["interval"] = self.interval
        h5.attrs["after"] = self.after
        h5.attrs["dimension"] = self.case.dimension
        h5.attrs["spacing"] = self.case.spacing
        h5.attrs["tank_size"] = np.asarray(self.case.tank.size, dtype=np.float64)
        root = h5.create_group("VTKHDF")
        root.attrs["Version"] = np.asarray(VERSION, dtype=np.int64)
        root.attrs.create("Type", np.bytes_("PolyData"))  # fixed-length ASCII, as VTK writes it
        _appendable(root, "NumberOfPoints", np.int64)
        _appendable(root, "Points", np.float32, 3)
        for name in TOPOLOGIES:
            g = root.create_group(name)
            for dataset in ("NumberOfCells", "NumberOfConnectivityIds", "Offsets", "Connectivity"):
                _appendable(g, dataset, np.int64)
        data = root.create_group("PointData")
        _appendable(data, "velocity", np.float32, 3)
        _appendable(data, "pressure", np.float32)
        _appendable(data, "kind", np.uint8)
        _appendable(data, "free_surface", np.uint8)
        data["velocity"].attrs["units"] = "m/s"
        data["pressure"].attrs["units"] = "Pa"
        steps = root.create_group("Steps")
        steps.attrs["NSteps"] = 0
        for name in ("Values",):
            _appendable(steps, name, np.float64)
        for name in ("PartOffsets", "NumberOfParts", "PointOffsets"):
            _appendable(steps, name, np.int64)
        for name in ("CellOffsets", "ConnectivityIdOffsets"):
            _appendable(steps, name, np.int64, len(TOPOLOGIES))
        offsets = steps.create_group("PointDataOffsets")
        for name in POINT_ARRAYS:
            _appendable(offsets, name, np.int64)
        h5.flush()

    def position(self) -> dict[str, float]:
        """Where the writer stands, for a checkpoint: snapshots written and the next due time."""
        return dict(zip(SNAPSHOTS_POSITION, (self.count, self._next_due), strict=True))

    def resume(self, position: dict[str, float]) -> None:
        """Instead of `open()`: reopen the file of an earlier run at `position` (from
        `position()`), dropping the steps written after it."""
        if not self.enabled:
            self.open()
            return
        count = int(position["count"])
        no_link(self.path)
        if not self.path.is_file():
            raise RsmpsError(f"{self.path}: missing; the checkpoint recorded {count} snapshots")
        h5 = h5py.File(self.path, "r+", locking=False)
        have = _steps(h5)
        if have < count:
            h5.close()
            raise RsmpsError(f"{self.path}: {have} snapshots, the checkpoint recorded {count}")
        root = h5["VTKHDF"]
        steps = root["Steps"]
        # Rows of the first `count` steps in every appended dataset (one part per step).
        points = int(root["NumberOfPoints"][:count].sum())
        root["Points"].resize(points, axis=0)
        root["NumberOfPoints"].resize(count, axis=0)
        for name in TOPOLOGIES:
            g = root[name]
            cells = g["NumberOfCells"][:count]
            self._cells[name] = int(cells.sum())
            g["Connectivity"].resize(int(g["NumberOfConnectivityIds"][:count].sum()), axis=0)
            g["Offsets"].resize(int((cells + 1).sum()), axis=0)
            g["NumberOfCells"].resize(count, axis=0)
            g["NumberOfConnectivityIds"].resize(count, axis=0)
        for name in POINT_ARRAYS:
            root["PointData"][name].resize(points, axis=0)
            steps["PointDataOffsets"][name].resize(count, axis=0)
        for name in ("Values", "PartOffsets", "NumberOfParts", "PointOffsets"):
            steps[name].resize(count, axis=0)
        for name in ("CellOffsets", "ConnectivityIdOffsets"):
            steps[name].resize(count, axis=0)
        steps.attrs["NSteps"] = count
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
        """Append a step with the fluid and wall particles of `sim` at its current time."""
        assert self._h5 is not None, "SnapshotWriter is not open"
        t = float(sim.time)
        kind = np.asarray(sim.kind)
        keep = (kind == FLUID) | (kind == WALL)  # not the dummies, nor spilled particles
        n = int(keep.sum())
        dim = self.case.dimension
        points = np.zeros((n, 3), dtype=np.float32)
        points[:, :dim] = np.asarray(sim.positions)[keep]
        velocity = np.zeros((n, 3), dtype=np.float32)
        velocity[:, :dim] = np.asarray(sim.velocities)[keep]

        root = self._h5["VTKHDF"]
        steps = root["Steps"]
        # Step offsets: where this step's rows start in every appended dataset.
        point_offset = _append(root["Points"], points)
        _append(root["NumberOfPoints"], [n])
        cell_offsets, connectivity_offsets = [], []
        for name in TOPOLOGIES:
            g = root[name]
            cells = n if name == "Vertices" else 0
            cell_offsets.append(self._cells[name])  # cells of the earlier steps
            connectivity_offsets.append(_append(g["Connectivity"], np.arange(cells)))
            self._cells[name] += cells
            _append(g["Offsets"], np.arange(cells + 1))
            _append(g["NumberOfCells"], [cells])
            _append(g["NumberOfConnectivityIds"], [cells])
        data = root["PointData"]
        _append(data["velocity"], velocity)
        _append(data["pressure"], np.asarray(sim.pressures)[keep])
        _append(data["kind"], kind[keep])
        _append(data["free_surface"], np.asarray(sim.free_surface)[keep])
        # The step itself, last: a reader sees it only once its data are in place.
        part = _append(steps["PartOffsets"], [self.count])
        _append(steps["NumberOfParts"], [1])
        _append(steps["PointOffsets"], [point_offset])
        _append(steps["CellOffsets"], [cell_offsets])
        _append(steps["ConnectivityIdOffsets"], [connectivity_offsets])
        for name in POINT_ARRAYS:
            _append(steps["PointDataOffsets"][name], [point_offset])
        _append(steps["Values"], [t])
        assert part == self.count
        self.count += 1
        steps.attrs["NSteps"] = self.count
        self._h5.attrs["n_points"] = n
        self._h5.attrs["n_fluid"] = int((kind == FLUID).sum())
        self._h5.flush()
        self._next_due = (math.floor(t / self.interval + _EPS) + 1) * self.interval

    def abandon(self) -> None:
        """After a failed write: let go of the file without closing it (output.ABANDONED)."""
        if self._h5 is not None:
            ABANDONED.append(self._h5)
            self._h5 = None

    def close(self) -> None:
        h5, self._h5 = self._h5, None
        if h5 is not None:
            h5.close()


class Snapshot:
    """The fluid particles of one snapshot: time (s), positions (N, D) m, velocities (N, D) m/s,
    pressure (N,) Pa, free_surface (N,) bool."""

    def __init__(
        self,
        time: float,
        positions: NDArray[np.float64],
        pressure: NDArray[np.float64],
        free_surface: NDArray[np.bool_],
        velocities: NDArray[np.float64] | None = None,
    ) -> None:
        self.time = time
        self.positions = positions
        self.pressure = pressure
        self.free_surface = free_surface
        self.velocities = velocities if velocities is not None else np.zeros_like(positions)


def _steps(f: h5py.File) -> int:
    """Number of complete steps: NSteps, bounded by what every step dataset holds."""
    steps = f["VTKHDF/Steps"]
    n = int(steps.attrs["NSteps"])
    return min(n, len(steps["Values"]), len(steps["PointOffsets"]))


def snapshot_times(path: str | Path) -> NDArray[np.float64]:
    """The times (s) of the snapshots in `path` (particles.vtkhdf), in order."""
    with h5py.File(path, "r") as f:
        return np.asarray(f["VTKHDF/Steps/Values"][: _steps(f)], dtype=np.float64)


def read_snapshot(path: str | Path, index: int) -> Snapshot:
    """The fluid particles of snapshot number `index` of `path` (particles.vtkhdf)."""
    with h5py.File(path, "r") as f:
        n_steps = _steps(f)
        if not -n_steps <= index < n_steps:
            raise IndexError(f"{path}: snapshot {index} of {n_steps}")
        index %= n_steps
        root = f["VTKHDF"]
        steps = root["Steps"]
        dim = int(f.attrs["dimension"])
        start = int(steps["PointOffsets"][index])
        count = int(root["NumberOfPoints"][int(steps["PartOffsets"][index])])

        def rows(name: str) -> NDArray[Any]:
            first = int(steps["PointDataOffsets"][name][index])
            return np.asarray(root["PointData"][name][first : first + count])

        fluid = rows("kind") == FLUID
        points = np.asarray(root["Points"][start : start + count], dtype=np.float64)
        return Snapshot(
            float(steps["Values"][index]),
            points[fluid, :dim],
            rows("pressure")[fluid].astype(np.float64),
            rows("free_surface")[fluid].astype(bool),
            rows("velocity")[fluid, :dim].astype(np.float64),
        )


def nearest_snapshot(path: str | Path, t: float) -> Snapshot | None:
    """The snapshot of `path` nearest in time to `t`, or None when the file has none."""
    times = snapshot_times(path)
    if len(times) == 0:
        return None
    return read_snapshot(path, int(np.argmin(np.abs(times - t))))
