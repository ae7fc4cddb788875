"""The case-file schema: every section and key with its type, unit, default and range
(`SCHEMA`, `HARMONIC`), the constants the validation uses, and the formatting of values in
messages. docs/case-file.md is generated from it (rsmps.casedoc).
"""

from __future__ import annotations

import json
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
    """An interval a number must lie in; `None` is unbounded."""

    low: float | None = None
    low_inclusive: bool = False
    high: float | None = None
    high_inclusive: bool = True

    def contains(self, x: float) -> bool:
        if self.low is not None and (x < self.low or (x == self.low and not self.low_inclusive)):
            return False
        return not (
            self.high is not None
            and (x > self.high or (x == self.high and not self.high_inclusive))
        )

    def __str__(self) -> str:
        if self.high is None:
            return f"{'>=' if self.low_inclusive else '>'} {self.low:g}"
        if self.low is None:
            return f"{'<=' if self.high_inclusive else '<'} {self.high:g}"
        lo = "[" if self.low_inclusive else "("
        hi = "]" if self.high_inclusive else ")"
        return f"in {lo}{self.low:g}, {self.high:g}{hi}"


POSITIVE = Range(0.0)
NON_NEGATIVE = Range(0.0, low_inclusive=True)
UNIT_INTERVAL = Range(0.0, True, 1.0, True)
RE_RANGE = Range(1.0, False, 6.0, True)
"""Effective radii, l0: the core accepts (1, 6]."""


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
        "density": Key("float", "kg/m^3", 1000.0, "rho", POSITIVE),
        "viscosity": Key("float", "m^2/s", 1.01e-6, "kinematic viscosity nu", NON_NEGATIVE),
        "gravity": Key("float", "m/s^2", 9.81, "magnitude of gravity, along -z", NON_NEGATIVE),
    },
    "particles": {
        "spacing": Key("float", "m", REQUIRED, "particle spacing l0", POSITIVE),
    },
    "time": {
        "step": Key("float", "s", 5e-4, "time step dt", POSITIVE),
        "end": Key("float", "s", REQUIRED, "simulated time at which the run stops", POSITIVE),
    },
    "solver": {
        "re_number_density": Key(
            "float", "l0", 2.1, "radius for n, free surface, collision", RE_RANGE
        ),
        "re_gradient": Key(
            "float", "l0", 2.1, "radius for the pressure gradient and divergence", RE_RANGE
        ),
        "re_laplacian": Key(
            "float", "l0", 2.1, "radius for the Laplacian (viscosity, PPE)", RE_RANGE
        ),
        "gradient_model": Key(
            "str",
            "",
            "minimum",
            "pressure gradient: sum (p_j + p_i, seed eq. 3), difference (p_j - p_i), "
            "minimum (p_j - min p, Koshizuka & Oka 1996)",
            choices=("sum", "difference", "minimum"),
        ),
        "surface_n_low": Key(
            "float", "n0", 0.8, "n* <= this: surface particle", Range(0.0, False, 1.0)
        ),
        "surface_n_high": Key(
            "float", "n0", 0.97, "n* >= this: interior particle", Range(0.0, False, 1.0)
        ),
        "surface_alpha": Key(
            "float", "", 0.5, "in between: surface when |F| > alpha (seed eq. 6)", NON_NEGATIVE
        ),
        "source_gamma": Key("float", "", 0.01, "gamma of the mixed PPE source term", UNIT_INTERVAL),
        "collision_distance": Key(
            "float", "l0", 0.85, "pairs closer than this are pushed apart", Range(0.0, False, 1.0)
        ),
        "collision_coefficient": Key(
            "float", "", 0.2, "restitution of the collision model", UNIT_INTERVAL
        ),
        "wall_clearance": Key(
            "float",
            "l0",
            0.5,
            "fluid closer than this to the plane of its nearest wall particle is put back (0: off)",
            Range(0.0, True, 1.0, False),
        ),
        "clamp_negative_pressure": Key("bool", "", True, "p < 0 set to 0 after the solve"),
        "pcg_tolerance": Key(
            "float", "", 1e-8, "relative residual |r|/|b| of the PCG", Range(0.0, False, 1.0, False)
        ),
        "pcg_max_iterations": Key("int", "", 2000, "PCG iteration limit", Range(1.0, True)),
        "preconditioner": Key(
            "str", "", "multigrid", "PCG preconditioner", choices=("jacobi", "multigrid")
        ),
        "compressibility": Key(
            "float", "1/Pa", 4.5e-10, "added to enclosed fluid bodies only", NON_NEGATIVE
        ),
        "courant_max": Key("float", "", 1.0, "max |u| dt / l0 before the run stops", POSITIVE),
    },
    "motion": {
        "sway": Key("harmonic", "m", ABSENT, "translation along x (length): see motion.<dof>.*"),
        "surge": Key("harmonic", "m", ABSENT, "translation along y (width), 3D only"),
        "heave": Key("harmonic", "m", ABSENT, "translation along z (up)"),
        "roll": Key("harmonic", "deg", ABSENT, "rotation about x, right-handed, 3D only"),
        "pitch": Key(
            "harmonic",
            "deg",
            ABSENT,
            "rotation about y, right-handed: positive pitch lowers the +x end",
        ),
        "yaw": Key("harmonic", "deg", ABSENT, "rotation about z, right-handed, 3D only"),
        "table": Key(
            "str",
            "",
            ABSENT,
            "CSV file of the motion: a header row, then columns t (s), x, y, z (m), roll, pitch, "
            "yaw (deg), any of them but t; 2D reads t, x, z, pitch only. Path relative to the "
            "case file; a leading ${RSMPS_DATA} is the reference-data folder (environment "
            "variable RSMPS_DATA, default <repo>/../shared/data). Strictly increasing t covering "
            "[0, time.end]; interpolated by a natural cubic spline; added to the harmonics",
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
        "name": Key("str", "", REQUIRED, "unique name: letters, digits, '_', '-', '.'"),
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
            "pressure, elevation: sensing radius; default: 2.1 particles.spacing (pressure), "
            "1.2 particles.spacing (elevation)",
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

DOFS = ("sway", "surge", "heave", "roll", "pitch", "yaw")
"""sway = x, surge = y, heave = z (the seed's names); roll, pitch, yaw about x, y, z."""
DOFS_2D = ("sway", "heave", "pitch")
ROTATIONS = frozenset({"roll", "pitch", "yaw"})
TABLE_COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw")
"""Column names of a motion table: t (s), x, y, z (m), roll, pitch, yaw (deg)."""
TABLE_COLUMNS_2D = ("t", "x", "z", "pitch")
DATA_ENV = "RSMPS_DATA"
"""Environment variable of the reference-data folder, expanded in `motion.table` paths."""
DEFAULT_DATA_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data"
"""Where ${RSMPS_DATA} points when the variable is unset: <repo>/../shared/data."""
WALLS = {"x-": (0, -1), "x+": (0, 1), "y-": (1, -1), "y+": (1, 1), "z-": (2, -1), "z+": (2, 1)}
"""Force-probe wall name -> (3D axis, side)."""
PROBE_KEYS = {
    "pressure": ("name", "kind", "position", "normal", "radius"),
    "elevation": ("name", "kind", "position", "radius"),
    "force": ("name", "kind", "wall"),
}
PROBE_UNITS = {"pressure": "Pa", "elevation": "m"}
"""Unit of a probe's value by kind; force: N (3D), N/m (2D), see `probe_units`."""
ELEVATION_RADIUS = 1.2
"""Default sensing radius of a wave gauge, in particles.spacing."""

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


MAX_MEMORY_BYTES = _machine_memory()
"""A case needing more than this (particles x BYTES_PER_PARTICLE) is rejected before any array
is built: the machine's physical memory."""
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
