"""Checkpoints: `checkpoint.h5` in the run directory, read by `rsmps run CASE --restart RUN_DIR`.

Layout:

- root attributes: `format` (`rsmps._rsmps.CHECKPOINT_FORMAT`, the number `/core/format` holds
  too), `version`, `time` (s), `step`, `motion_digest` (SHA-256 of the motion handed to the
  core, so that a motion table whose file changed is noticed); dataset `case`: the resolved case
  as JSON text, as in results.h5.
- `/core/<key>`: `Simulation.checkpoint()` (docs/core-api.md), one dataset per key: positions,
  velocities, pressures, the last solution of the pressure equation (the warm start of the next
  solve), storage order, step counter, probe clock and pending samples, totals.
- `/results` attributes: `ResultsWriter.position()` (rows of the probe and /run datasets and the
  bytes of probes.csv written up to the checkpoint, steps, wall time); `/snapshots` attributes:
  `SnapshotWriter.position()` (snapshots written, next due time). The run loop drains the
  core's probe and step buffers into the files before it checkpoints, so nothing sits in a
  Python-side buffer.

A file of format 1 has this layout, and a `/core/format` of its own (1 or 2) that
`Simulation.restore` reads.

A checkpoint is written to `checkpoint.h5.tmp`, synced to disk and renamed over `checkpoint.h5`
(atomic on POSIX): a crash or `kill` leaves the previous checkpoint or the new one, never half of
one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np

from rsmps._version import __version__
from rsmps.errors import CaseError, RsmpsError
from rsmps.extension import extension
from rsmps.output import RESULTS_POSITION
from rsmps.snapshots import SNAPSHOTS_POSITION

if TYPE_CHECKING:
    from rsmps._rsmps import Simulation
    from rsmps.case_model import Case

FILE_NAME = "checkpoint.h5"
MAY_CHANGE = ("time.end", "output.checkpoint_interval")
"""Case keys a restart may change: neither affects the steps already taken."""


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read back from disk."""

    path: Path
    time: float
    """s"""
    step: int
    case: dict[str, Any]
    """the resolved case (`Case.to_dict()`) of the run that wrote it"""
    motion_digest: str
    core: dict[str, Any]
    """for `Simulation.restore`"""
    results: dict[str, float]
    """for `ResultsWriter(..., resume=)`"""
    snapshots: dict[str, float]
    """for `SnapshotWriter.resume`"""


def motion_digest(case: Case) -> str:
    """SHA-256 of the motion the core is given for `case` (table data included)."""
    if case.motion is None:
        return hashlib.sha256(b"null").hexdigest()

    def plain(v: Any) -> Any:
        return v.tolist() if isinstance(v, np.ndarray) else v

    harmonics, table, pivot = case.motion.core_arguments()
    text = json.dumps(
        [harmonics, {k: plain(v) for k, v in (table or {}).items()}, pivot], sort_keys=True
    )
    return hashlib.sha256(text.encode()).hexdigest()


def checkpoint_format() -> int:
    """The format this rsmps writes, `rsmps._rsmps.CHECKPOINT_FORMAT`; it reads 1 to this."""
    return int(extension().CHECKPOINT_FORMAT)


def write_checkpoint(
    out_dir: Path,
    sim: Simulation,
    case: Case,
    results: dict[str, float],
    snapshots: dict[str, float],
) -> Path:
    """Write the checkpoint of `sim` and the output positions atomically into `out_dir`;
    returns its path."""
    path = Path(out_dir) / FILE_NAME
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)  # a stale one (the run directory is locked)
    state = sim.checkpoint()
    try:
        with h5py.File(tmp, "x", locking=False) as f:
            f.attrs["format"] = checkpoint_format()
            f.attrs["version"] = __version__
            f.attrs["time"] = float(sim.time)
            f.attrs["step"] = int(sim.step_count)
            f.create_dataset("case", data=case.to_json(), dtype=h5py.string_dtype())
            f.attrs["motion_digest"] = motion_digest(case)
            core = f.create_group("core")
            for key, value in state.items():
                core.create_dataset(key, data=value)
            for name, attrs in (("results", results), ("snapshots", snapshots)):
                g = f.create_group(name)
                for key, value in attrs.items():
                    g.attrs[key] = value
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # the previous checkpoint stays
        raise
    _fsync(path.parent)
    return path


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


_COUNTS = {"step", "format", "probe_rows", "step_rows", "chunk_rows", "csv_bytes", "steps", "count"}
"""Attributes that hold a count (a non-negative integer); the others hold a time (s)."""


def _number(path: Path, attrs: h5py.AttributeManager, where: str, key: str) -> Any:
    """Attribute `key` of `where` (a count, an int, or a time, a float: see `_COUNTS`),
    checked: a real scalar, finite and >= 0 (a due time may be inf); `RsmpsError` otherwise."""
    if key not in attrs:
        raise RsmpsError(f"{path}: not a readable checkpoint: {where} has no attribute {key!r}")
    value = attrs[key]
    count = key in _COUNTS
    kinds: tuple[type, ...] = (np.integer,) if count else (np.integer, np.floating)
    x = (int(value) if count else float(value)) if isinstance(value, kinds) else math.nan
    if x >= 0 and (math.isfinite(x) or key == "next_due"):
        return x
    expected = "an integer >= 0" if count else "a number of seconds >= 0"
    shown = (
        f"an array of shape {np.shape(value)}"
        if np.ndim(value)
        else repr(value)
        if isinstance(value, str)
        else str(value)
    )
    raise RsmpsError(
        f"{path}: not a readable checkpoint: {where} attribute {key} = {shown}, expected {expected}"
    )


def read_checkpoint(out_dir: str | Path) -> Checkpoint:
    """The checkpoint in the run directory `out_dir`; `RsmpsError` when there is none or it is
    not one (a missing or hand-edited dataset or attribute, names it); the `/core` arrays are
    checked by `Simulation.restore`."""
    path = Path(out_dir) / FILE_NAME
    if not path.is_file():
        raise RsmpsError(f"{out_dir}: no {FILE_NAME} to restart from")
    newest = checkpoint_format()
    try:
        with h5py.File(path, "r") as f:
            fmt = _number(path, f.attrs, "/", "format")
            if not 1 <= fmt <= newest:
                raise RsmpsError(f"{path}: checkpoint format {fmt}, this rsmps reads 1 to {newest}")
            digest = f.attrs.get("motion_digest")
            if not isinstance(digest, str):
                raise RsmpsError(
                    f"{path}: not a readable checkpoint: / attribute motion_digest = "
                    f"{digest!r}, expected the SHA-256 text of the motion"
                )
            case = f.get("case")
            text = case[()] if isinstance(case, h5py.Dataset) and case.shape == () else None
            try:
                resolved = json.loads(text.decode() if isinstance(text, bytes) else str(text))
            except (ValueError, UnicodeDecodeError):
                resolved = None
            if text is None or not isinstance(resolved, dict):
                raise RsmpsError(
                    f"{path}: not a readable checkpoint: /case is not the case as JSON text"
                )
            groups = {}
            for name in ("core", "results", "snapshots"):
                if not isinstance(f.get(name), h5py.Group):
                    raise RsmpsError(f"{path}: not a readable checkpoint: no group /{name}")
                groups[name] = f[name]
            for key, item in groups["core"].items():
                if not isinstance(item, h5py.Dataset):
                    raise RsmpsError(f"{path}: not a readable checkpoint: /core/{key} is a group")
            return Checkpoint(
                path=path,
                time=_number(path, f.attrs, "/", "time"),
                step=_number(path, f.attrs, "/", "step"),
                case=resolved,
                motion_digest=digest,
                core={k: v[()] for k, v in groups["core"].items()},
                results={
                    k: _number(path, groups["results"].attrs, "/results", k)
                    for k in RESULTS_POSITION
                },
                snapshots={
                    k: _number(path, groups["snapshots"].attrs, "/snapshots", k)
                    for k in SNAPSHOTS_POSITION
                },
            )
    except OSError as e:
        raise RsmpsError(f"{path}: not a readable checkpoint ({e})") from e


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted keys -> leaf values (`probes[0].position`)."""
    out: dict[str, Any] = {}
    if isinstance(value, dict):
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
        for i, v in enumerate(value):
            out.update(_flat(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = value
    return out


def check_case(case: Case, ckpt: Checkpoint) -> None:
    """Raise `CaseError` unless `case` is the case `ckpt` was written for (up to `MAY_CHANGE`)
    and its end lies at or after the checkpoint."""
    here = _flat(json.loads(case.to_json()))
    there = _flat(ckpt.case)
    diffs = [
        f"{k} = {json.dumps(here.get(k))} (checkpoint: {json.dumps(there.get(k))})"
        for k in sorted(set(here) | set(there))
        if k not in MAY_CHANGE and here.get(k) != there.get(k)
    ]
    if motion_digest(case) != ckpt.motion_digest and not diffs:
        diffs.append("the motion (its table data) differs")
    if diffs:
        raise CaseError(
            f"{case.path}: not the case of the checkpoint {ckpt.path}: {'; '.join(diffs)}; "
            f"a restart may change only {' and '.join(MAY_CHANGE)}"
        )
    if case.time.end < ckpt.time - 0.5 * case.time.step:
        raise CaseError(
            f"{case.path}: time.end = {case.time.end:g} s lies before the checkpoint at "
            f"t = {ckpt.time:g} s"
        )
