"""Validation by the schema: the raw TOML dict of a case file is checked key by key against
`rsmps.case_schema` (unknown sections and keys, types, ranges, choices, required keys, the
relations between keys of one section), and a `CaseError` names the file, the dotted key and
the value at the first problem, before any heavy work. Where things are in the tank (fluid,
obstacles, probes) is checked by `rsmps.case_placement`, the motion table by
`rsmps.motion_table`; `rsmps.case.load_case` runs them in order.
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rsmps.case_model import Block, Harmonic, Output, Probe, Solver, Tank, Time
from rsmps.case_schema import (
    ABSENT,
    AT_MOST,
    DERIVED,
    HARMONIC,
    MAX_STEPS,
    PROBE_KEYS,
    REQUIRED,
    ROTATIONS,
    SCHEMA,
    Key,
    Range,
    short_value,
    toml_key,
    toml_value,
)
from rsmps.errors import CaseError

_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")
"""A probe's name: letters, digits, '_', '-' and '.', starting with a letter, a digit or '_' (an
HDF5 group name: "." and ".." are not)."""


CASE_FILE_MAX_BYTES = 16 * 2**20
"""The largest case file read: 16 MiB (a case file is a few kB of TOML)."""
MOTION_TABLE_MAX_BYTES = 64 * 2**20
"""The largest motion table read: 64 MiB (about 600,000 rows of seven columns)."""


def read_input_file(path: Path, limit: int) -> bytes:
    """The bytes of the regular file at `path`, at most `limit` of them; a device, a FIFO, a
    directory or a larger file is refused with a `CaseError` naming `path` and the limit
    (before anything is read: a FIFO is opened without waiting for a writer)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as fh:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = (
                "a directory"
                if stat.S_ISDIR(mode)
                else "a FIFO"
                if stat.S_ISFIFO(mode)
                else "a socket"
                if stat.S_ISSOCK(mode)
                else "a device"
            )
            raise CaseError(f"{path}: {kind}, not a regular file")
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise CaseError(f"{path}: larger than {limit // 2**20} MiB, the most rsmps reads here")
    return data


class Validator:
    """The schema's checks of one case file's raw TOML, raising a `CaseError` at the first
    problem; `dim` is the case's dimension once `head` has read it."""

    def __init__(self, label: str, path: Path, overridden: frozenset[str]) -> None:
        self.label = label
        self.path = path
        self.overridden = overridden
        self.dim = 0

    # -- messages ------------------------------------------------------------------------------

    def fail(self, key: str, value: Any, problem: str) -> CaseError:
        related = (
            k == key or k.startswith((key + ".", key + "[")) or key.startswith((k + ".", k + "["))
            for k in self.overridden
        )
        origin = " (from override)" if any(related) else ""
        return CaseError(f"{self.label}: {key} = {toml_value(value)}{origin}: {problem}")

    def check_keys(self, where: str, table: dict[str, Any], allowed: Mapping[str, Any]) -> None:
        for name, value in table.items():
            if name not in allowed:
                raise CaseError(
                    f"{self.label}: unknown key {where}.{toml_key(name)} = {short_value(value)}; "
                    f"allowed keys in {where}: " + ", ".join(allowed)
                )

    # -- typed values --------------------------------------------------------------------------

    def number(self, key: str, value: Any, rng: Range | None) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, value, "expected a number")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(key, value, "expected a finite number")
        if rng is not None and not rng.contains(x):
            raise self.fail(key, value, f"must be {rng}")
        return x

    def vector(
        self, key: str, value: Any, rng: Range | None = None, horizontal: bool = False
    ) -> tuple[float, ...]:
        """D numbers, or D - 1 (the horizontal axes) when `horizontal`."""
        n = self.dim - 1 if horizontal else self.dim
        if not isinstance(value, list) or len(value) != n:
            axes = {3: "[x, y, z]", 2: "[x, z]"}[self.dim]
            if horizontal:
                axes = "[x, y]" if self.dim == 3 else "[x]"
            raise self.fail(key, value, f"expected a list of {n} numbers {axes}")
        return tuple(self.number(f"{key}[{i}]", v, rng) for i, v in enumerate(value))

    def value(self, key: str, spec: Key, value: Any) -> Any:
        if spec.type == "float":
            return self.number(key, value, spec.range)
        if spec.type == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(key, value, "expected an integer")
            if spec.range is not None and not spec.range.contains(value):
                raise self.fail(key, value, f"must be {spec.range}")
            return value
        if spec.type == "bool":
            if not isinstance(value, bool):
                raise self.fail(key, value, "expected true or false")
            return value
        if spec.type == "str":
            if not isinstance(value, str):
                raise self.fail(key, value, "expected a string")
            if spec.choices is not None and value not in spec.choices:
                raise self.fail(
                    key, value, "expected one of " + ", ".join(map(toml_value, spec.choices))
                )
            return value
        if spec.type == "vector":
            return self.vector(key, value, spec.range)
        if spec.type == "blocks":
            return self.blocks(key, value)
        raise AssertionError(spec.type)

    def blocks(self, key: str, value: Any) -> tuple[Block, ...]:
        if not isinstance(value, list) or not value:
            raise self.fail(key, value, "expected a non-empty list of {min = [...], max = [...]}")
        out = []
        for i, item in enumerate(value):
            where = f"{key}[{i}]"
            if not isinstance(item, dict):
                raise self.fail(where, item, "expected a table {min = [...], max = [...]}")
            self.check_keys(where, item, {"min": None, "max": None})
            for corner in ("min", "max"):
                if corner not in item:
                    raise CaseError(f"{self.label}: {where}.{corner} is required (m, tank frame)")
            lo, hi = (
                self.vector(f"{where}.min", item["min"]),
                self.vector(f"{where}.max", item["max"]),
            )
            if not all(a < b for a, b in zip(lo, hi, strict=True)):
                raise self.fail(where, item, "min must be below max on every axis")
            out.append(Block(lo, hi))
        return tuple(out)

    def section(self, name: str, table: Any) -> dict[str, Any]:
        """Typed values of the keys present in `table`; missing keys stay missing."""
        if not isinstance(table, dict):
            raise self.fail(name, table, f"expected a table [{name}]")
        self.check_keys(name, table, SCHEMA[name])
        return {
            k: self.value(f"{name}.{toml_key(k)}", SCHEMA[name][k], v) for k, v in table.items()
        }

    def filled(self, where: str, section: str, values: dict[str, Any]) -> dict[str, Any]:
        """`values` with the plain defaults added; REQUIRED keys must be present."""
        out = dict(values)
        for name, spec in SCHEMA[section].items():
            if name in out:
                continue
            if spec.default is REQUIRED:
                unit = f" ({spec.unit})" if spec.unit else ""
                raise CaseError(f"{self.label}: {where}.{name} is required: {spec.doc}{unit}")
            if spec.default not in (DERIVED, ABSENT):
                out[name] = spec.default
        return out

    # -- the sections --------------------------------------------------------------------------

    def head(self, raw: dict[str, Any]) -> dict[str, Any]:
        """Every section name known, `dim` from case.dimension, the [case] keys with defaults."""
        for name, value in raw.items():
            if name not in SCHEMA:
                raise CaseError(
                    f"{self.label}: unknown section [{toml_key(name)}] = {short_value(value)}; "
                    "allowed sections: " + ", ".join(SCHEMA)
                )
        head_raw = raw.get("case", {})
        if isinstance(head_raw, dict) and "dimension" in head_raw:
            dim = head_raw["dimension"]
            if type(dim) is not int or dim not in (2, 3):
                raise self.fail("case.dimension", dim, "expected 2 or 3")
            self.dim = dim
        head = self.filled("case", "case", self.section("case", head_raw))
        head.setdefault("name", self.path.stem)
        return head

    def tank(self, table: Any) -> Tank:
        return Tank(**self.filled("tank", "tank", self.section("tank", table)))

    def spacing(self, table: Any) -> float:
        """particles.spacing, m."""
        values = self.filled("particles", "particles", self.section("particles", table))
        spacing: float = values["spacing"]
        return spacing

    def time(self, table: Any) -> Time:
        time = Time(**self.filled("time", "time", self.section("time", table)))
        if time.step > time.end:
            raise self.fail(
                "time.step", time.step, f"must not exceed time.end = {toml_value(time.end)}"
            )
        if time.end / time.step > MAX_STEPS:
            raise self.fail(
                "time.step",
                time.step,
                f"gives {time.end / time.step:.3g} steps to time.end = {toml_value(time.end)} s, "
                f"more than {MAX_STEPS:.0e}",
            )
        return time

    def solver(self, table: Any) -> Solver:
        solver = Solver(**self.filled("solver", "solver", self.section("solver", table)))
        for key, limit in AT_MOST.items():
            value, bound = getattr(solver, key), getattr(solver, limit)
            if value > bound:
                raise self.fail(
                    f"solver.{key}", value, f"must be <= solver.{limit} = {toml_value(bound)}"
                )
        return solver

    def output(self, table: Any, time: Time) -> Output:
        """[output]; the probe rate defaults to one sample per step and may not exceed it."""
        output = self.filled("output", "output", self.section("output", table))
        output.setdefault("probe_rate", 1.0 / time.step)
        if output["probe_rate"] * time.step > 1.0 + 1e-9:
            raise self.fail(
                "output.probe_rate",
                output["probe_rate"],
                f"exceeds one sample per step (1 / time.step = {1.0 / time.step:g} Hz)",
            )
        return Output(**output)

    def harmonic(self, dof: str, value: Any) -> Harmonic:
        """`[motion] <dof> = { amplitude, omega | period, phase, ramp }`."""
        where = f"motion.{dof}"
        unit = "deg" if dof in ROTATIONS else "m"
        if not isinstance(value, dict):
            raise self.fail(
                where, value, f"expected an inline table {{ amplitude ({unit}), omega | period }}"
            )
        self.check_keys(where, value, HARMONIC)
        v = {
            k: self.number(f"{where}.{toml_key(k)}", x, HARMONIC[k].range) for k, x in value.items()
        }
        if "amplitude" not in v:
            raise CaseError(f"{self.label}: {where}.amplitude is required ({unit})")
        if ("omega" in v) == ("period" in v):
            raise self.fail(where, value, "give exactly one of omega (rad/s) and period (s)")
        omega = v["omega"] if "omega" in v else 2.0 * math.pi / v["period"]
        return Harmonic(dof, v["amplitude"], omega, v.get("phase", 0.0), v.get("ramp", 0.0))

    def probe_keys(self, where: str, table: Any, taken: Sequence[Probe]) -> tuple[str, str]:
        """(kind, name) of one `[[probes]]` table whose keys are those of its kind, every
        required one present, and whose name is well formed and not among `taken`."""
        if not isinstance(table, dict):
            raise self.fail(where, table, "expected a table [[probes]]")
        kinds = PROBE_KEYS
        if "kind" in table and (not isinstance(table["kind"], str) or table["kind"] not in kinds):
            raise self.fail(
                f"{where}.kind", table["kind"], "unknown probe kind; one of " + ", ".join(kinds)
            )
        self.check_keys(where, table, SCHEMA["probes"])
        if "kind" not in table:
            raise CaseError(f"{self.label}: {where}.kind is required: one of " + ", ".join(kinds))
        kind: str = table["kind"]
        allowed = PROBE_KEYS[kind]
        for k in table:
            if k not in allowed:
                raise CaseError(
                    f"{self.label}: {where}.{toml_key(k)} is not a key of a {kind} probe; "
                    "its keys: " + ", ".join(allowed)
                )
        spec = SCHEMA["probes"]
        for k in allowed:
            if k not in table and spec[k].default is REQUIRED:
                raise CaseError(f"{self.label}: {where}.{k} is required: {spec[k].doc}")
        name: str = self.value(f"{where}.name", spec["name"], table["name"])
        if not _NAME_RE.fullmatch(name):
            raise self.fail(
                f"{where}.name",
                name,
                "use letters, digits, '_', '-' and '.' only, and begin with a letter, a digit or "
                "'_'",
            )
        if any(p.name == name for p in taken):
            raise self.fail(f"{where}.name", name, "duplicate probe name")
        return kind, name
