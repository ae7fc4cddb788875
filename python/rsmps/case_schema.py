"""The case-file schema: every section and key with its type, unit, default and range
(`SCHEMA`, `HARMONIC`), the constants the validation uses, and the formatting of values in
messages. docs/case-file.md is generated from it (rsmps.casedoc).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class _Marker:
    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


REQUIRED = _Marker("required")
"""Default of a key that must be given."""
DERIVED = _Marker("derived")
"""Default of a key computed from other keys; `Key.doc` says how."""
ABSENT = _Marker("absent")
"""Default of an optional key whose absence means something (e.g. `fluid.depth` vs blocks)."""


@dataclass(frozen=True)
class Range:
    """An interval a number must lie in; `None` is unbounded. As in the core's parameter table,
    NaN is never in a range, and infinity only where the bound on its side is an inclusive
    infinity."""

    low: float | None = None
    low_inclusive: bool = False
    high: float | None = None
    high_inclusive: bool = True

    def contains(self, x: float) -> bool:
        low = -math.inf if self.low is None else self.low
        high = math.inf if self.high is None else self.high
        high_inclusive = self.high_inclusive and self.high is not None
        return (x > low or (self.low_inclusive and x == low)) and (
            x < high or (high_inclusive and x == high)
        )

    def __str__(self) -> str:
        if self.high is None and self.low is None:
            return "finite"
        if self.high is None:
            return f"{'>=' if self.low_inclusive else '>'} {self.low:g}"
        if self.low is None:
            return f"{'<=' if self.high_inclusive else '<'} {self.high:g}"
        lo = "[" if self.low_inclusive else "("
        hi = "]" if self.high_inclusive else ")"
        return f"in {lo}{self.low:g}, {self.high:g}{hi}"

    @classmethod
    def of_bounds(cls, low: float, low_inclusive: bool, high: float, high_inclusive: bool) -> Range:
        """The range of the core's bounds (infinite ends are unbounded)."""
        return cls(
            None if low == -math.inf and not low_inclusive else low,
            low_inclusive,
            None if high == math.inf and not high_inclusive else high,
            high_inclusive,
        )


POSITIVE = Range(0.0)
NON_NEGATIVE = Range(0.0, low_inclusive=True)


@dataclass(frozen=True)
class Key:
    """One case-file key: its type, unit, default, meaning and allowed values."""

    type: str
    """"float", "int", "bool", "str", "vector" (D floats), "blocks" (list of {min, max})."""
    unit: str
    default: Any
    doc: str
    range: Range | None = None
    choices: tuple[str, ...] | None = None


CORE_TABLES_FILE = Path(__file__).with_name("core_tables.json")
"""The core's parameter and degree-of-freedom tables and its limits (`rsmps._rsmps.PARAMS`,
`DOFS`, `LIMITS`), written by `make docs` (rsmps.casedoc) and checked against the extension by a
test."""
CORE_TABLES: dict[str, Any] = json.loads(CORE_TABLES_FILE.read_text(encoding="utf-8"))


def _core_key(p: dict[str, Any]) -> Key:
    numeric = p["type"] in ("float", "int")
    return Key(
        p["type"],
        p["unit"],
        p["default"],
        p["doc"],
        Range.of_bounds(p["low"], p["low_inclusive"], p["high"], p["high_inclusive"])
        if numeric
        else None,
        tuple(p["choices"]) or None,
    )


def _core_section(section: str) -> dict[str, Key]:
    """The keys of a case-file section that are the core's parameters, in the table's order."""
    return {p["key"]: _core_key(p) for p in CORE_TABLES["params"] if p["section"] == section}


AT_MOST: dict[str, str] = {
    p["key"]: p["at_most"] for p in CORE_TABLES["params"] if p["at_most"] is not None
}
"""Core parameters bounded by another one: `key` must not exceed `AT_MOST[key]` (same section)."""

DOFS = tuple(d["name"] for d in CORE_TABLES["dofs"])
"""sway = x, surge = y, heave = z (the seed's names); roll, pitch, yaw about x, y, z."""
DOFS_2D = tuple(d["name"] for d in CORE_TABLES["dofs"] if d["in_2d"])
ROTATIONS = frozenset(d["name"] for d in CORE_TABLES["dofs"] if d["rotation"])


SCHEMA: dict[str, dict[str, Key]] = {
    "case": {
        "name": Key("str", "", DERIVED, "title of the case; default: the file name's stem"),
        "dimension": Key("int", "", REQUIRED, "2 (x, z) or 3 (x, y, z)"),
        "description": Key("str", "", "", "free text"),
        "source": Key("str", "", "", "where the case comes from (paper, experiment)"),
    },
    "tank": {
        "size": Key("vector", "m", REQUIRED, "[L, B, H] in 3D, [L, H] in 2D", POSITIVE),
        "closed": Key(
            "bool",
            "",
            True,
            "a roof wall at z = H (open: fluid that splashes over the walls is spilled)",
        ),
    },
    "fluid": {
        "depth": Key("float", "m", ABSENT, "fill to this depth (exclusive with blocks)", POSITIVE),
        "blocks": Key(
            "blocks",
            "m",
            ABSENT,
            "list of boxes {min = [...], max = [...]} filled with fluid (exclusive with depth)",
        ),
        **_core_section("fluid"),
        "gravity": Key("float", "m/s^2", 9.81, "magnitude of gravity, along -z", NON_NEGATIVE),
    },
    "particles": {
        "spacing": Key("float", "m", REQUIRED, "particle spacing l0", POSITIVE),
    },
    "time": {
        "step": Key("float", "s", 5e-4, "time step dt", POSITIVE),
        "end": Key("float", "s", REQUIRED, "simulated time at which the run stops", POSITIVE),
    },
    "solver": _core_section("solver"),
    "motion": {
        **{
            d["name"]: Key("harmonic", "deg" if d["rotation"] else "m", ABSENT, d["doc"])
            for d in CORE_TABLES["dofs"]
        },
        "table": Key(
            "str",
            "",
            ABSENT,
            "CSV file of the motion: a header row, then columns t (s), x, y, z (m), roll, pitch, "
            "yaw (deg), any of them but t; 2D reads t, x, z, pitch only; a regular file of at most "
            "64 MiB. Path relative to the case file; a leading ${RSMPS_DATA} is the reference-data "
            "folder (environment variable RSMPS_DATA, default <repo>/../shared/data in a checkout; "
            "an installed wheel has no default). Strictly increasing t covering [0, time.end]; "
            "interpolated by a natural cubic spline; added to the harmonics",
        ),
        "table_columns": Key(
            "columns",
            "",
            DERIVED,
            'our column name -> the file\'s column, e.g. { t = "t_s", pitch = "roll_deg" }; '
            "default: the file's columns named t, x, y, z, roll, pitch, yaw",
        ),
        "table_scale": Key(
            "scales",
            "",
            DERIVED,
            "factor per column (our names) applied after reading, e.g. { pitch = -1.0 } to flip "
            "a sign convention; default 1",
        ),
        "pivot": Key(
            "vector",
            "m",
            DERIVED,
            "centre of the rotations, tank frame; default: the origin (centre of the tank bottom)",
        ),
    },
    "obstacles": {
        "min": Key("vector", "m", REQUIRED, "lower corner of a box obstacle, inside the tank"),
        "max": Key("vector", "m", REQUIRED, "upper corner; faces snap to the nearest lattice node"),
    },
    "probes": {
        "name": Key(
            "str",
            "",
            REQUIRED,
            "unique name: letters, digits, '_', '-', '.', beginning with a letter, a digit or '_'",
        ),
        "kind": Key(
            "str",
            "",
            REQUIRED,
            "pressure (wall sensor), elevation (wave gauge), force (pressure force on a wall)",
            choices=("pressure", "elevation", "force"),
        ),
        "position": Key(
            "vector",
            "m",
            REQUIRED,
            "pressure: a point on a tank wall or an obstacle face ([x, y, z], 2D [x, z]); "
            "elevation: the gauge's vertical line [x, y] (2D [x]) inside the tank; force: none",
        ),
        "normal": Key(
            "vector",
            "",
            DERIVED,
            "pressure only: into the fluid; default: the normal of the probe's wall",
        ),
        "radius": Key(
            "float",
            "m",
            DERIVED,
            "pressure, elevation: sensing radius; at most 10 particles.spacing (five kernel radii "
            "of 2.1 l0: the probe's set-up sums a lattice over its radius); default: 2.1 "
            "particles.spacing (pressure), 1.2 particles.spacing (elevation)",
            POSITIVE,
        ),
        "diameter": Key(
            "float",
            "m",
            0.005,
            "pressure only: diameter of the sensor's face (a disc on the wall, a segment in 2D), "
            "whose mean pressure is the sample; at most the tank's largest size; default: 5 mm, a "
            "model-scale transducer",
            POSITIVE,
        ),
        "wall": Key(
            "str",
            "",
            REQUIRED,
            "force only: the tank wall x-, x+, y-, y+, z- or z+ (2D: x-, x+, z-, z+)",
            choices=("x-", "x+", "y-", "y+", "z-", "z+"),
        ),
    },
    "output": {
        "probe_rate": Key(
            "float", "Hz", DERIVED, "probe sampling rate; default: 1 / time.step", POSITIVE
        ),
        "snapshot_interval": Key(
            "float",
            "s",
            0.0,
            "time between particle snapshots (particles.vtkhdf), 0 = none",
            NON_NEGATIVE,
        ),
        "checkpoint_interval": Key(
            "float",
            "s",
            0.5,
            "simulated time between checkpoints (checkpoint.h5, for `rsmps run --restart`); "
            "0 = only at the end and on Ctrl-C",
            NON_NEGATIVE,
        ),
    },
}
"""Every section and key of a case file. `[[probes]]` and `[[obstacles]]` are arrays of tables."""

ARRAY_SECTIONS = frozenset({"probes", "obstacles"})

HARMONIC: dict[str, Key] = {
    "amplitude": Key(
        "float", "m or deg", REQUIRED, "m for sway, surge, heave; deg for roll, pitch, yaw"
    ),
    "omega": Key(
        "float", "rad/s", ABSENT, "angular frequency; exactly one of omega, period", POSITIVE
    ),
    "period": Key("float", "s", ABSENT, "2 pi / omega; exactly one of omega, period", POSITIVE),
    "phase": Key("float", "deg", 0.0, "q(t) = amplitude r(t) sin(omega t + phase)"),
    "ramp": Key(
        "float",
        "s",
        0.0,
        "ramp-up time: r = 6s^5 - 15s^4 + 10s^3, s = t / ramp, for t < ramp; 0 = none",
        NON_NEGATIVE,
    ),
}
"""Keys of the inline table of one harmonic degree of freedom, `[motion] sway = { ... }`."""


TABLE_COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw")
"""Column names of a motion table: t (s), x, y, z (m), roll, pitch, yaw (deg)."""
TABLE_COLUMNS_2D = ("t", "x", "z", "pitch")
DATA_ENV = "RSMPS_DATA"
"""Environment variable of the reference-data folder, expanded in `motion.table` paths."""


def default_data_dir(package: Path | None = None) -> Path | None:
    """Where ${RSMPS_DATA} points when the variable is unset: ../shared/data beside the
    checkout whose python/rsmps is `package` (this package by default; an editable install), or
    None for a package installed from a wheel, which has no checkout around it."""
    package = package or Path(__file__).resolve().parent
    repo = package.parents[1]
    if package.parent.name == "python" and (repo / "pyproject.toml").is_file():
        return repo.parent / "shared" / "data"
    return None


WALLS = {"x-": (0, -1), "x+": (0, 1), "y-": (1, -1), "y+": (1, 1), "z-": (2, -1), "z+": (2, 1)}
"""Force-probe wall name -> (3D axis, side)."""
PROBE_KEYS = {
    "pressure": ("name", "kind", "position", "normal", "radius", "diameter"),
    "elevation": ("name", "kind", "position", "radius"),
    "force": ("name", "kind", "wall"),
}
PROBE_UNITS = {"pressure": "Pa", "elevation": "m"}
"""Unit of a probe's value by kind; force: N (3D), N/m (2D), see `probe_units`."""
ELEVATION_RADIUS = 1.2
"""Default sensing radius of a wave gauge, in particles.spacing."""
PROBE_RADIUS_MAX: float = CORE_TABLES["limits"]["probe_radius_max"]
"""The largest sensing radius of a probe, in particles.spacing: a few kernel radii (2.1 l0 by
default). A probe's set-up sums over a lattice of its radius, so its cost grows as its
(radius / spacing)^dimension. The core's bound (`Simulation.add_pressure_probe`,
`add_elevation_probe`), from `core_tables.json`."""

PROBE_WALL_TOLERANCE = 0.5
"""A probe must lie within this many particles.spacing of a wall plane (and of its extent)."""
MIN_FLUID_PARTICLES = 8
BYTES_PER_PARTICLE = 1024
"""Memory budget per particle used to reject spacings too fine for the machine."""


def _machine_memory() -> int:
    """Physical memory of this machine, bytes (20 GiB where the OS does not tell)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 20 * 1024**3


def _address_space_room() -> int | None:
    """Bytes this process may still map under its address-space limit (`ulimit -v`,
    RLIMIT_AS), None without one."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft == resource.RLIM_INFINITY:
            return None
        mapped = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (ImportError, OSError, ValueError, IndexError):
        return None
    return max(soft - mapped, 0)


def _cgroup_memory() -> int | None:
    """The memory limit of this process's cgroup, bytes (v2 memory.max, v1
    memory.limit_in_bytes; the cgroup /proc/self/cgroup names, else the mount's root), None
    without one."""
    root = Path("/sys/fs/cgroup")
    candidates = []
    try:
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            _, controllers, where = line.split(":", 2)
            if controllers == "":
                candidates.append(root / where.lstrip("/") / "memory.max")
            elif "memory" in controllers.split(","):
                candidates.append(root / "memory" / where.lstrip("/") / "memory.limit_in_bytes")
    except (OSError, ValueError):
        pass
    candidates += [root / "memory.max", root / "memory" / "memory.limit_in_bytes"]
    for path in candidates:
        try:
            text = path.read_text().strip()
        except OSError:
            continue
        # "max", or v1's "no limit" (a page-rounded 2^63 - 1)
        return int(text) if text.isdigit() and int(text) < 2**62 else None
    return None


def memory_limit(physical: int, address_space: int | None, cgroup: int | None) -> tuple[int, str]:
    """The memory a case may take, bytes, and what sets it: the least of the machine's physical
    memory, the room under the address-space limit and the cgroup's limit."""
    limits = [(physical, "this machine's memory")]
    if address_space is not None:
        limits.append((address_space, "the room under this process's ulimit -v"))
    if cgroup is not None:
        limits.append((cgroup, "the cgroup's memory limit"))
    return min(limits)


MAX_MEMORY_BYTES, MEMORY_LIMITED_BY = memory_limit(
    _machine_memory(), _address_space_room(), _cgroup_memory()
)
"""A case needing more than this (particles x BYTES_PER_PARTICLE) is rejected before any array
is built, naming what sets the limit (`memory_limit`)."""
MAX_STEPS = 10**9
"""More time steps than this (time.end / time.step) is an error, not a run."""


def schema_rows() -> list[tuple[str, str, str, str, str]]:
    """(dotted key, type, unit, default, meaning) for every key: the table the docs print."""
    rows = []
    for section, keys in SCHEMA.items():
        prefix = f"{section}[]" if section in ARRAY_SECTIONS else section
        for name, key in keys.items():
            meaning = key.doc
            if key.range is not None:
                meaning += f"; {key.range}"
            if key.choices is not None:
                meaning += "; one of " + ", ".join(key.choices)
            rows.append((f"{prefix}.{name}", key.type, key.unit, toml_value(key.default), meaning))
    for name, key in HARMONIC.items():
        meaning = key.doc + (f"; {key.range}" if key.range is not None else "")
        rows.append((f"motion.<dof>.{name}", key.type, key.unit, toml_value(key.default), meaning))
    return rows


def probe_units(kind: str, dimension: int) -> str:
    """Unit of a probe's value: Pa, m, or N (3D) / N/m (2D) for a force probe."""
    if kind == "force":
        return "N" if dimension == 3 else "N/m"
    return PROBE_UNITS[kind]


def box_text(lo: list[float] | tuple[float, ...], hi: list[float] | tuple[float, ...]) -> str:
    """A box [lo, hi] in metres, for messages: [-0.1, 0.1] x [0, 0.15] m."""
    return " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi, strict=True)) + " m"


def toml_value(value: Any) -> str:
    """A value as it is written in TOML, for messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{ "
            + ", ".join(f"{toml_key(str(k))} = {toml_value(v)}" for k, v in value.items())
            + " }"
        )
    if isinstance(value, float):
        return repr(value)
    return str(value)


def toml_key(name: str) -> str:
    """A key as it can be written in TOML: bare when it can be, else quoted (one line)."""
    return name if _BARE_KEY.fullmatch(name) else json.dumps(name)


_BARE_KEY = re.compile(r"[A-Za-z0-9_\-]+")


def short_value(value: Any, limit: int = 60) -> str:
    """`toml_value(value)`, cut to about `limit` characters for messages."""
    text = toml_value(value)
    return text if len(text) <= limit else text[: limit - 4] + " ..."
