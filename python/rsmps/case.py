"""Case files: the TOML schema, its validation and the resolved, immutable `Case`.

A case file is TOML with the sections of `SCHEMA` (SPEC §6). Every key has a type, a unit, a
default and a range; an unknown key, a wrong type or a value out of range is a `CaseError`
naming the file, the dotted key and the value, raised before any heavy work. Coordinates are in
the tank frame: origin at the centre of the tank bottom, 3D (x, y, z) with z up, 2D (x, z).

`load_case(path, spacing=0.01, end=1.0)` overrides keys by their (unique) short name;
`load_case(path, set={"time.end": 1.0})` overrides by dotted name. Overrides are validated
exactly like the file.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rsmps import geometry
from rsmps.errors import CaseError

# --------------------------------------------------------------------------------------------
# The schema: one table for every key, so docs can be generated from it.
# --------------------------------------------------------------------------------------------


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
        "closed": Key("bool", "", True, "a roof wall at z = H"),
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
_NAME_RE = re.compile(r"[A-Za-z0-9_.\-]+")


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
            rows.append((f"{prefix}.{name}", key.type, key.unit, _fmt(key.default), meaning))
    for name, key in HARMONIC.items():
        meaning = key.doc + (f"; {key.range}" if key.range is not None else "")
        rows.append((f"motion.<dof>.{name}", key.type, key.unit, _fmt(key.default), meaning))
    return rows


def probe_units(kind: str, dimension: int) -> str:
    """Unit of a probe's value: Pa, m, or N (3D) / N/m (2D) for a force probe."""
    if kind == "force":
        return "N" if dimension == 3 else "N/m"
    return PROBE_UNITS[kind]


# --------------------------------------------------------------------------------------------
# The resolved case.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tank:
    size: tuple[float, ...]
    """Nominal inner size, m: (L, B, H) in 3D, (L, H) in 2D."""
    closed: bool


@dataclass(frozen=True)
class Block:
    """An axis-aligned box of fluid, m, tank frame."""

    min: tuple[float, ...]
    max: tuple[float, ...]


@dataclass(frozen=True)
class Fluid:
    depth: float | None
    """m, or None when `blocks` are given."""
    blocks: tuple[Block, ...] | None
    density: float
    """kg/m^3"""
    viscosity: float
    """m^2/s, kinematic"""
    gravity: float
    """m/s^2, magnitude, acting along -z"""


@dataclass(frozen=True)
class Time:
    step: float
    """s"""
    end: float
    """s"""

    @property
    def steps(self) -> int:
        """Number of time steps to reach `end` (the core stops at time >= end - step/2)."""
        return max(0, math.ceil(self.end / self.step - 0.5 - 1e-9))


@dataclass(frozen=True)
class Solver:
    """The [solver] keys, passed unchanged to the core (docs/core-api.md)."""

    re_number_density: float
    re_gradient: float
    re_laplacian: float
    gradient_model: str
    surface_n_low: float
    surface_n_high: float
    surface_alpha: float
    source_gamma: float
    collision_distance: float
    collision_coefficient: float
    clamp_negative_pressure: bool
    pcg_tolerance: float
    pcg_max_iterations: int
    preconditioner: str
    compressibility: float
    courant_max: float


@dataclass(frozen=True)
class Probe:
    name: str
    kind: str
    """pressure, elevation or force"""
    position: tuple[float, ...]
    """m, tank frame: pressure D floats on a wall; elevation D - 1 floats (x[, y]); force ()"""
    normal: tuple[float, ...]
    """pressure: unit vector into the fluid; other kinds ()"""
    radius: float | None
    """m; None for a force probe"""
    wall: str | None = None
    """force: "x-", "x+", "y-", "y+", "z-" or "z+"; other kinds None"""

    def axis_side(self, dimension: int) -> tuple[int, int]:
        """Force probe: (axis index in the D axes, side -1 or +1) of `wall`."""
        assert self.wall is not None, f"probe {self.name} is not a force probe"
        axis, side = WALLS[self.wall]
        return (1 if axis == 2 else axis) if dimension == 2 else axis, side

    def to_dict(self) -> dict[str, Any]:
        """The probe's keys as in the case file (only those of its kind)."""
        out: dict[str, Any] = {"name": self.name, "kind": self.kind}
        if self.kind == "force":
            out["wall"] = self.wall
            return out
        out["position"] = list(self.position)
        if self.kind == "pressure":
            out["normal"] = list(self.normal)
        out["radius"] = self.radius
        return out


@dataclass(frozen=True)
class Harmonic:
    """One harmonic degree of freedom, in the case file's units."""

    dof: str
    """sway, surge, heave, roll, pitch or yaw"""
    amplitude: float
    """m (sway, surge, heave) or deg (roll, pitch, yaw)"""
    omega: float
    """rad/s"""
    phase: float
    """deg"""
    ramp: float
    """s, 0 = none"""


@dataclass(frozen=True)
class MotionTable:
    """A tabulated motion read from a CSV file, in the file's units after `scale`."""

    file: str
    """`motion.table` as written in the case file"""
    path: Path
    """the file actually read"""
    columns: tuple[tuple[str, str], ...]
    """(our name, the file's column name) of every column used, t first"""
    scale: tuple[tuple[str, float], ...]
    """(our name, factor) given by motion.table_scale"""
    data: Mapping[str, NDArray[np.float64]] = field(compare=False, repr=False)
    """our name -> values: t (s), x, y, z (m), roll, pitch, yaw (deg), scaled"""


@dataclass(frozen=True)
class Motion:
    """The tank's motion: the sum of the harmonics and the table, rotations about `pivot`."""

    harmonics: tuple[Harmonic, ...]
    table: MotionTable | None
    pivot: tuple[float, ...]
    """m, tank frame"""

    def core_arguments(
        self,
    ) -> tuple[list[dict[str, object]], dict[str, object] | None, list[float]]:
        """(harmonics, table, pivot) for `Simulation.set_motion` (docs/core-api.md).

        The one place where the case file's units become the core's: deg -> rad for the
        rotation amplitudes, the phases and the rotation columns; the column t becomes "time".
        """
        harmonics: list[dict[str, object]] = [
            {
                "dof": h.dof,
                "amplitude": math.radians(h.amplitude) if h.dof in ROTATIONS else h.amplitude,
                "omega": h.omega,
                "phase": math.radians(h.phase),
                "ramp": h.ramp,
            }
            for h in self.harmonics
        ]
        table: dict[str, object] | None = None
        if self.table is not None:
            table = {}
            for name, values in self.table.data.items():
                key = "time" if name == "t" else name
                table[key] = np.radians(values) if name in ROTATIONS else values.copy()
        return harmonics, table, list(self.pivot)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            h.dof: {"amplitude": h.amplitude, "omega": h.omega, "phase": h.phase, "ramp": h.ramp}
            for h in self.harmonics
        }
        if self.table is not None:
            out["table"] = str(self.table.path)
            out["table_columns"] = dict(self.table.columns)
            if self.table.scale:
                out["table_scale"] = dict(self.table.scale)
        out["pivot"] = list(self.pivot)
        return out


@dataclass(frozen=True)
class Output:
    probe_rate: float
    """Hz"""
    snapshot_interval: float
    """s, 0 = none"""


@dataclass(frozen=True)
class Case:
    """A validated case with every default filled in. Build it with `load_case`."""

    path: Path
    name: str
    dimension: int
    description: str
    source: str
    tank: Tank
    fluid: Fluid
    spacing: float
    """m, l0"""
    time: Time
    solver: Solver
    probes: tuple[Probe, ...]
    output: Output
    motion: Motion | None = None
    """None: the tank is at rest"""
    obstacles: tuple[Block, ...] = ()
    """box obstacles, m, tank frame, as written (geometry snaps them to the lattice)"""

    def to_dict(self) -> dict[str, Any]:
        """The resolved case in the shape of the TOML file (loading it again gives this case)."""
        fluid: dict[str, Any] = {}
        if self.fluid.depth is not None:
            fluid["depth"] = self.fluid.depth
        if self.fluid.blocks is not None:
            fluid["blocks"] = [{"min": list(b.min), "max": list(b.max)} for b in self.fluid.blocks]
        fluid.update(
            density=self.fluid.density, viscosity=self.fluid.viscosity, gravity=self.fluid.gravity
        )
        out: dict[str, Any] = {
            "case": {
                "name": self.name,
                "dimension": self.dimension,
                "description": self.description,
                "source": self.source,
            },
            "tank": {"size": list(self.tank.size), "closed": self.tank.closed},
            "fluid": fluid,
            "particles": {"spacing": self.spacing},
            "time": {"step": self.time.step, "end": self.time.end},
            "solver": dict(vars(self.solver)),
            "probes": [p.to_dict() for p in self.probes],
            "output": {
                "probe_rate": self.output.probe_rate,
                "snapshot_interval": self.output.snapshot_interval,
            },
        }
        if self.motion is not None:
            out["motion"] = self.motion.to_dict()
        if self.obstacles:
            out["obstacles"] = [{"min": list(b.min), "max": list(b.max)} for b in self.obstacles]
        return out

    def to_json(self) -> str:
        """`to_dict()` as JSON text (stored as /case in results.h5)."""
        return json.dumps(self.to_dict(), indent=2)


# --------------------------------------------------------------------------------------------
# Loading and validation.
# --------------------------------------------------------------------------------------------


def _short_names() -> dict[str, str]:
    """Short override name -> dotted key, for the keys whose name is unique across sections."""
    seen: dict[str, list[str]] = {}
    for section, keys in SCHEMA.items():
        if section in ARRAY_SECTIONS:
            continue
        for name in keys:
            seen.setdefault(name, []).append(f"{section}.{name}")
    return {name: dotted[0] for name, dotted in seen.items() if len(dotted) == 1}


SHORT_NAMES: dict[str, str] = _short_names()


def load_case(path: str | Path, *, set: Mapping[str, Any] | None = None, **overrides: Any) -> Case:
    """Read, validate and resolve the case file at `path`.

    `overrides` replace keys by short name (`spacing=0.01`, `end=1.0`; see `SHORT_NAMES`),
    `set` by dotted name (`{"time.end": 1.0}`); a value of None leaves the key alone. Raises
    `CaseError` for any invalid content and `OSError` when the file cannot be read.
    """
    path_of_file = Path(path)
    label = str(path_of_file)
    try:
        text = path_of_file.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise CaseError(f"{label}: not a text file in UTF-8 (byte {e.start}): {e.reason}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{label}: invalid TOML: {e}") from None
    except RecursionError:
        raise CaseError(f"{label}: invalid TOML: arrays or tables nested too deeply") from None

    dotted: dict[str, Any] = {}
    for name, value in overrides.items():
        if name not in SHORT_NAMES:
            allowed = ", ".join(sorted(SHORT_NAMES))
            raise CaseError(f"{label}: unknown override {name!r}; allowed: {allowed}")
        if value is not None:
            dotted[SHORT_NAMES[name]] = value
    for key, value in (set or {}).items():
        if value is not None:
            dotted[key] = value
    raw = copy.deepcopy(raw)
    overridden = []
    for key, value in dotted.items():
        where = _override_path(label, key, value)
        _apply_override(label, raw, where, value)
        overridden.append(_dotted(where))
    return _Validator(label, path_of_file, frozenset(overridden)).case(raw)


_INDEXED = re.compile(r"([a-z_]+)\[(\d+)\]")
"""`probes[0]`: one table of an array section."""


def _dotted(path: list[str | int]) -> str:
    """The dotted name of an override path, as the validator names keys: probes[0].radius."""
    out = str(path[0])
    for part in path[1:]:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def _override_path(label: str, key: str, value: Any) -> list[str | int]:
    """The path into the raw TOML dict of the dotted `key`; CaseError naming it if unknown."""

    def unknown(problem: str) -> CaseError:
        return CaseError(f"{label}: cannot override {key!r} (= {_short(value)}): {problem}")

    head, *rest = key.split(".")
    m = _INDEXED.fullmatch(head)
    if m is not None and m.group(1) in ARRAY_SECTIONS:
        section, path = m.group(1), [m.group(1), int(m.group(2))]
    elif head in SCHEMA and head not in ARRAY_SECTIONS:
        section, path = head, [head]
    elif head in ARRAY_SECTIONS:
        raise unknown(f"name one table of the array, e.g. {head}[0].{next(iter(SCHEMA[head]))}")
    else:
        sections = ", ".join(s + ("[i]" if s in ARRAY_SECTIONS else "") for s in SCHEMA)
        raise unknown(f"no section {head!r}; sections: {sections}")
    keys = SCHEMA[section]
    if not rest or rest[0] not in keys:
        what = f"no key {rest[0]!r} in [{section}]" if rest else "name a key"
        raise unknown(f"{what}; its keys: " + ", ".join(keys))
    name, *sub = rest
    kind = keys[name].type
    if sub:
        allowed: tuple[str, ...] = ()
        if kind == "harmonic":
            allowed = tuple(HARMONIC)
        elif kind in ("columns", "scales"):
            allowed = TABLE_COLUMNS
        if not allowed:
            raise unknown(f"{section}.{name} is not a table")
        if len(sub) > 1 or sub[0] not in allowed:
            raise unknown(f"{section}.{name} has the keys " + ", ".join(allowed))
    return path + rest


def _apply_override(label: str, raw: dict[str, Any], path: list[str | int], value: Any) -> None:
    """Set `value` at `path` in the raw TOML dict, creating the tables on the way."""
    node: Any = raw
    for i, part in enumerate(path[:-1]):
        where = _dotted(path[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                count = len(node) if isinstance(node, list) else 0
                raise CaseError(
                    f"{label}: cannot override {_dotted(path)!r}: the case has {count} "
                    f"[[{path[0]}]] tables"
                )
            node = node[part]
        else:
            default: Any = [] if i == 0 and isinstance(path[1], int) else {}
            node = node.setdefault(part, default)
        if isinstance(path[i + 1], str) and not isinstance(node, dict):
            raise CaseError(f"{label}: {where} = {_short(node)}: expected a table to override in")
    node[path[-1]] = value


class _Validator:
    """Turns the raw TOML dict into a `Case`, raising a `CaseError` at the first problem."""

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
        return CaseError(f"{self.label}: {key} = {_fmt(value)}{origin}: {problem}")

    def check_keys(self, where: str, table: dict[str, Any], allowed: Mapping[str, Any]) -> None:
        for name, value in table.items():
            if name not in allowed:
                raise CaseError(
                    f"{self.label}: unknown key {where}.{_key(name)} = {_short(value)}; "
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
                raise self.fail(key, value, "expected one of " + ", ".join(map(_fmt, spec.choices)))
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
        return {k: self.value(f"{name}.{_key(k)}", SCHEMA[name][k], v) for k, v in table.items()}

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

    # -- the case ------------------------------------------------------------------------------

    def case(self, raw: dict[str, Any]) -> Case:
        for name, value in raw.items():
            if name not in SCHEMA:
                raise CaseError(
                    f"{self.label}: unknown section [{_key(name)}] = {_short(value)}; "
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

        tank = Tank(**self.filled("tank", "tank", self.section("tank", raw.get("tank", {}))))
        spacing = self.filled(
            "particles", "particles", self.section("particles", raw.get("particles", {}))
        )["spacing"]
        time = Time(**self.filled("time", "time", self.section("time", raw.get("time", {}))))
        if time.step > time.end:
            raise self.fail("time.step", time.step, f"must not exceed time.end = {_fmt(time.end)}")
        if time.end / time.step > MAX_STEPS:
            raise self.fail(
                "time.step",
                time.step,
                f"gives {time.end / time.step:.3g} steps to time.end = {_fmt(time.end)} s, "
                f"more than {MAX_STEPS:.0e}",
            )
        solver = Solver(
            **self.filled("solver", "solver", self.section("solver", raw.get("solver", {})))
        )
        if not solver.surface_n_low < solver.surface_n_high:
            raise self.fail(
                "solver.surface_n_low",
                solver.surface_n_low,
                f"must be below solver.surface_n_high = {_fmt(solver.surface_n_high)}",
            )
        fluid = self.fluid(raw.get("fluid", {}), tank)
        output = self.filled("output", "output", self.section("output", raw.get("output", {})))
        output.setdefault("probe_rate", 1.0 / time.step)
        if output["probe_rate"] * time.step > 1.0 + 1e-9:
            raise self.fail(
                "output.probe_rate",
                output["probe_rate"],
                f"exceeds one sample per step (1 / time.step = {1.0 / time.step:g} Hz)",
            )
        self.lattice_bound(tank, spacing, solver.re_number_density)
        lattice = geometry.Lattice.of(tank.size, tank.closed, spacing, solver.re_number_density)
        obstacles = self.obstacles(raw.get("obstacles", []), tank, lattice)
        motion = self.motion(raw["motion"], time) if "motion" in raw else None
        probes = self.probes(raw.get("probes", []), lattice, obstacles)
        case = Case(
            path=self.path,
            name=head["name"],
            dimension=self.dim,
            description=head["description"],
            source=head["source"],
            tank=tank,
            fluid=fluid,
            spacing=spacing,
            time=time,
            solver=solver,
            probes=probes,
            output=Output(**output),
            motion=motion,
            obstacles=obstacles,
        )
        self.particle_count(case)
        return case

    def fluid(self, table: Any, tank: Tank) -> Fluid:
        values = self.filled("fluid", "fluid", self.section("fluid", table))
        depth, blocks = values.get("depth"), values.get("blocks")
        if (depth is None) == (blocks is None):
            raise CaseError(
                f"{self.label}: [fluid] needs exactly one of fluid.depth (m) or fluid.blocks"
            )
        height = tank.size[-1]
        if depth is not None and depth > height + 1e-9:
            raise self.fail(
                "fluid.depth", depth, f"fluid outside the tank (height {_fmt(height)} m)"
            )
        lo = [-s / 2 for s in tank.size[:-1]] + [0.0]
        hi = [s / 2 for s in tank.size[:-1]] + [height]
        for i, block in enumerate(blocks or ()):
            for a in range(self.dim):
                if block.min[a] < lo[a] - 1e-9 or block.max[a] > hi[a] + 1e-9:
                    raise self.fail(
                        f"fluid.blocks[{i}]",
                        {"min": list(block.min), "max": list(block.max)},
                        f"fluid outside the tank {_box(lo, hi)}",
                    )
        return Fluid(
            depth=depth,
            blocks=blocks,
            **{k: values[k] for k in ("density", "viscosity", "gravity")},
        )

    def obstacles(self, value: Any, tank: Tank, lattice: geometry.Lattice) -> tuple[Block, ...]:
        if not isinstance(value, list):
            raise self.fail("obstacles", value, "expected an array of tables [[obstacles]]")
        lo = [-s / 2 for s in tank.size[:-1]] + [0.0]
        hi = [s / 2 for s in tank.size[:-1]] + [tank.size[-1]]
        out = []
        for i, table in enumerate(value):
            where = f"obstacles[{i}]"
            if not isinstance(table, dict):
                raise self.fail(where, table, "expected a table [[obstacles]]")
            self.check_keys(where, table, SCHEMA["obstacles"])
            values = {
                k: self.value(f"{where}.{_key(k)}", SCHEMA["obstacles"][k], v)
                for k, v in table.items()
            }
            values = self.filled(where, "obstacles", values)
            box = {"min": list(values["min"]), "max": list(values["max"])}
            if not all(a < b for a, b in zip(values["min"], values["max"], strict=True)):
                raise self.fail(where, box, "min must be below max on every axis")
            for a in range(self.dim):
                if values["min"][a] < lo[a] - 1e-9 or values["max"][a] > hi[a] + 1e-9:
                    raise self.fail(
                        where, box, f"the obstacle overlaps the tank walls {_box(lo, hi)}"
                    )
            node_lo, node_hi = lattice.snap_box(values["min"], values["max"])
            if any(b - a < 1 for a, b in zip(node_lo, node_hi, strict=True)):
                raise self.fail(
                    where,
                    box,
                    f"thinner than one particles.spacing = {_fmt(lattice.spacing)} m on an axis "
                    "(its faces snap to the nearest lattice nodes)",
                )
            out.append(Block(values["min"], values["max"]))
        return tuple(out)

    def motion(self, table: Any, time: Time) -> Motion | None:
        if not isinstance(table, dict):
            raise self.fail("motion", table, "expected a table [motion]")
        self.check_keys("motion", table, SCHEMA["motion"])
        dofs = DOFS if self.dim == 3 else DOFS_2D
        harmonics = []
        for dof in DOFS:
            if dof not in table:
                continue
            if dof not in dofs:
                raise self.fail(
                    f"motion.{dof}",
                    table[dof],
                    "not available in a 2D case (x, z): use " + ", ".join(dofs),
                )
            harmonics.append(self.harmonic(dof, table[dof]))
        pivot = (
            self.vector("motion.pivot", table["pivot"]) if "pivot" in table else (0.0,) * self.dim
        )
        motion_table = None
        if "table" in table:
            motion_table = self.motion_table(table, time)
        else:
            for key in ("table_columns", "table_scale"):
                if key in table:
                    raise self.fail(f"motion.{key}", table[key], "needs motion.table")
        if not harmonics and motion_table is None:
            return None
        return Motion(tuple(harmonics), motion_table, pivot)

    def harmonic(self, dof: str, value: Any) -> Harmonic:
        where = f"motion.{dof}"
        unit = "deg" if dof in ROTATIONS else "m"
        if not isinstance(value, dict):
            raise self.fail(
                where, value, f"expected an inline table {{ amplitude ({unit}), omega | period }}"
            )
        self.check_keys(where, value, HARMONIC)
        v = {k: self.number(f"{where}.{_key(k)}", x, HARMONIC[k].range) for k, x in value.items()}
        if "amplitude" not in v:
            raise CaseError(f"{self.label}: {where}.amplitude is required ({unit})")
        if ("omega" in v) == ("period" in v):
            raise self.fail(where, value, "give exactly one of omega (rad/s) and period (s)")
        omega = v["omega"] if "omega" in v else 2.0 * math.pi / v["period"]
        return Harmonic(dof, v["amplitude"], omega, v.get("phase", 0.0), v.get("ramp", 0.0))

    def table_path(self, value: str) -> Path:
        prefix = "${" + DATA_ENV + "}"
        if value.startswith(prefix):
            root = os.environ.get(DATA_ENV) or str(DEFAULT_DATA_DIR)
            value = root + value[len(prefix) :]
        elif "${" in value:
            raise self.fail(
                "motion.table", value, f"only a leading {prefix} is expanded in the path"
            )
        try:
            path = Path(value).expanduser()
        except RuntimeError as e:  # ~user with no such user
            raise self.fail("motion.table", value, str(e)) from None
        return path if path.is_absolute() else self.path.parent / path

    def motion_table(self, table: dict[str, Any], time: Time) -> MotionTable:
        file = table["table"]
        if not isinstance(file, str):
            raise self.fail("motion.table", file, "expected a string (a CSV file's path)")
        path = self.table_path(file)
        names = TABLE_COLUMNS if self.dim == 3 else TABLE_COLUMNS_2D
        mapping: dict[str, str] = {}
        for key in ("table_columns", "table_scale"):
            given = table.get(key, {})
            if not isinstance(given, dict):
                raise self.fail(f"motion.{key}", given, "expected an inline table { t = ..., ... }")
            for name in given:
                if name not in names:
                    raise CaseError(
                        f"{self.label}: unknown column motion.{key}.{_key(name)}; "
                        f"allowed in {self.dim}D: " + ", ".join(names)
                    )
        for name, column in table.get("table_columns", {}).items():
            if not isinstance(column, str):
                raise self.fail(f"motion.table_columns.{name}", column, "expected a string")
            mapping[name] = column
        scale = {
            name: self.number(f"motion.table_scale.{name}", x, None)
            for name, x in table.get("table_scale", {}).items()
        }
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                rows = [
                    (line, row)
                    for line, row in enumerate(csv.reader(fh), start=1)
                    if row and not row[0].lstrip().startswith("#")
                ]
        except OSError as e:
            raise self.fail("motion.table", file, f"cannot read {path}: {e.strerror}") from None
        except (ValueError, csv.Error) as e:  # not UTF-8, a NUL byte, an oversized field
            raise self.fail("motion.table", file, f"cannot read {path} as CSV: {e}") from None
        where = f"motion.table {path}"
        if not rows:
            raise CaseError(f"{self.label}: {where}: empty file (expected a header row)")
        header = [h.strip() for h in rows[0][1]]
        used = set(mapping.values())
        for name in names:
            if name not in mapping and name in header and name not in used:
                mapping[name] = name
        for name, column in mapping.items():
            if column not in header:
                raise self.fail(
                    f"motion.table_columns.{name}",
                    column,
                    f"no such column in {path}; its columns: " + ", ".join(map(_key, header)),
                )
        if "t" not in mapping:
            raise CaseError(
                f"{self.label}: {where}: no time column: name one t or map it with "
                f'motion.table_columns = {{ t = "..." }}; its columns: '
                + ", ".join(map(_key, header))
            )
        if len(mapping) < 2:
            raise CaseError(
                f"{self.label}: {where}: no motion column ({', '.join(names[1:])}) besides t; "
                "its columns: " + ", ".join(map(_key, header))
            )
        for name in scale:
            if name not in mapping:
                raise self.fail(
                    f"motion.table_scale.{name}", scale[name], f"the table has no column {name}"
                )
        order = [n for n in names if n in mapping]
        index = {n: header.index(mapping[n]) for n in order}
        values = np.empty((len(rows) - 1, len(order)))
        for r, (line, row) in enumerate(rows[1:]):
            for c, name in enumerate(order):
                cell = row[index[name]].strip() if index[name] < len(row) else ""
                try:
                    x = float(cell)
                except ValueError:
                    x = math.nan
                if not math.isfinite(x):
                    raise CaseError(
                        f"{self.label}: {where}: row {r + 1} (line {line}), column "
                        f"{mapping[name]!r} = {cell!r}: expected a finite number"
                    )
                values[r, c] = x
        if len(values) < 2:
            raise CaseError(f"{self.label}: {where}: {len(values)} rows, at least 2 are needed")
        data = {
            name: np.ascontiguousarray(values[:, c]) * scale.get(name, 1.0)
            for c, name in enumerate(order)
        }
        t = data["t"]
        bad = np.nonzero(np.diff(t) <= 0.0)[0]
        if len(bad):
            r = int(bad[0]) + 1
            raise CaseError(
                f"{self.label}: {where}: time not strictly increasing at row {r + 1} "
                f"(line {rows[r + 1][0]}): t = {float(t[r])!r} s after {float(t[r - 1])!r} s"
            )
        if t[0] > 0.0 or t[-1] < time.end:
            raise self.fail(
                "motion.table",
                file,
                f"the table covers t = {float(t[0])!r} to {float(t[-1])!r} s, the run needs [0, "
                f"time.end = {_fmt(time.end)}] s",
            )
        return MotionTable(
            file=file,
            path=path,
            columns=tuple((n, mapping[n]) for n in order),
            scale=tuple(scale.items()),
            data=data,
        )

    def probes(
        self, value: Any, lattice: geometry.Lattice, obstacles: tuple[Block, ...]
    ) -> tuple[Probe, ...]:
        if not isinstance(value, list):
            raise self.fail("probes", value, "expected an array of tables [[probes]]")
        out: list[Probe] = []
        boxes = [lattice.snap_box(b.min, b.max) for b in obstacles]
        for i, table in enumerate(value):
            where = f"probes[{i}]"
            if not isinstance(table, dict):
                raise self.fail(where, table, "expected a table [[probes]]")
            kinds = PROBE_KEYS
            if "kind" in table and (
                not isinstance(table["kind"], str) or table["kind"] not in kinds
            ):
                raise self.fail(
                    f"{where}.kind", table["kind"], "unknown probe kind; one of " + ", ".join(kinds)
                )
            self.check_keys(where, table, SCHEMA["probes"])
            if "kind" not in table:
                raise CaseError(
                    f"{self.label}: {where}.kind is required: one of " + ", ".join(kinds)
                )
            kind = table["kind"]
            allowed = PROBE_KEYS[kind]
            for k in table:
                if k not in allowed:
                    raise CaseError(
                        f"{self.label}: {where}.{_key(k)} is not a key of a {kind} probe; "
                        "its keys: " + ", ".join(allowed)
                    )
            spec = SCHEMA["probes"]
            for k in allowed:
                if k not in table and spec[k].default is REQUIRED:
                    raise CaseError(f"{self.label}: {where}.{k} is required: {spec[k].doc}")
            name = self.value(f"{where}.name", spec["name"], table["name"])
            if not _NAME_RE.fullmatch(name):
                raise self.fail(f"{where}.name", name, "use letters, digits, '_', '-' and '.' only")
            if any(p.name == name for p in out):
                raise self.fail(f"{where}.name", name, "duplicate probe name")
            radius = None
            if "radius" in allowed:
                default = ELEVATION_RADIUS if kind == "elevation" else 2.1
                radius = (
                    self.number(f"{where}.radius", table["radius"], spec["radius"].range)
                    if "radius" in table
                    else default * lattice.spacing
                )
            if kind == "pressure":
                position = self.vector(f"{where}.position", table["position"])
                normal = self.pressure_normal(where, name, table, position, lattice, boxes)
                out.append(Probe(name, kind, position, normal, radius))
            elif kind == "elevation":
                position = self.vector(f"{where}.position", table["position"], horizontal=True)
                self.check_gauge(where, name, position, lattice, boxes)
                out.append(Probe(name, kind, position, (), radius))
            else:
                wall = self.value(f"{where}.wall", spec["wall"], table["wall"])
                allowed_walls = [
                    w
                    for w, (axis, side) in WALLS.items()
                    if (self.dim == 3 or axis != 1) and (lattice.closed or w != "z+")
                ]
                if wall not in allowed_walls:
                    raise self.fail(
                        f"{where}.wall",
                        wall,
                        f"no such wall in this {self.dim}D "
                        f"{'closed' if lattice.closed else 'open'} tank; one of "
                        + ", ".join(allowed_walls),
                    )
                out.append(Probe(name, kind, (), (), None, wall))
        return tuple(out)

    def pressure_normal(
        self,
        where: str,
        name: str,
        table: dict[str, Any],
        position: tuple[float, ...],
        lattice: geometry.Lattice,
        boxes: list[tuple[tuple[int, ...], tuple[int, ...]]],
    ) -> tuple[float, ...]:
        """The unit normal into the fluid of a pressure probe on a tank wall or obstacle face."""
        tol = PROBE_WALL_TOLERANCE * lattice.spacing + 1e-9
        walls = sorted(
            lattice.walls_near(position, tol) + lattice.obstacle_faces_near(boxes, position, tol)
        )
        if not walls:
            on = " or an obstacle face" if boxes else ""
            raise self.fail(
                f"{where}.position",
                list(position),
                f"probe {name!r} is not on a tank wall{on} (within {tol:.3g} m = "
                f"{PROBE_WALL_TOLERANCE} particles.spacing of a wall inside "
                f"{_box(lattice.inner_min, lattice.inner_max)})",
            )
        for k, (node_lo, node_hi) in enumerate(boxes):
            # Inside the box by more than `tol`, or on a tank wall the box covers.
            lo, hi = lattice.box_coords(node_lo, node_hi)
            n = lattice.intervals
            if all(
                (lo[a] - tol if node_lo[a] == 0 else lo[a] + tol)
                < position[a]
                < (hi[a] + tol if node_hi[a] == n[a] else hi[a] - tol)
                for a in range(self.dim)
            ):
                raise self.fail(
                    f"{where}.position",
                    list(position),
                    f"probe {name!r} is inside obstacles[{k}] (snapped to {_box(lo, hi)})",
                )
        inward = walls[0][1]
        if "normal" in table:
            given = self.vector(f"{where}.normal", table["normal"])
            norm = math.sqrt(sum(c * c for c in given))
            if norm == 0.0:
                raise self.fail(f"{where}.normal", list(given), "must not be zero")
            normal = tuple(c / norm for c in given)
            if sum(a * b for a, b in zip(normal, inward, strict=True)) <= 0.0:
                raise self.fail(f"{where}.normal", list(given), "must point into the tank")
            return normal
        if len(walls) > 1 and abs(walls[0][0] - walls[1][0]) < 1e-12:
            raise self.fail(
                f"{where}.position",
                list(position),
                f"probe {name!r} is at an edge between walls: give {where}.normal",
            )
        return inward

    def check_gauge(
        self,
        where: str,
        name: str,
        position: tuple[float, ...],
        lattice: geometry.Lattice,
        boxes: list[tuple[tuple[int, ...], tuple[int, ...]]],
    ) -> None:
        """A wave gauge's line must be inside the tank and not over an obstacle."""
        lo, hi = lattice.inner_min[:-1], lattice.inner_max[:-1]
        if not all(a < x < b for a, x, b in zip(lo, position, hi, strict=True)):
            raise self.fail(
                f"{where}.position",
                list(position),
                f"wave gauge {name!r} is not inside the tank {_box(lo, hi)}",
            )
        for k, (node_lo, node_hi) in enumerate(boxes):
            a, b = lattice.box_coords(node_lo, node_hi)
            if all(a[j] <= position[j] <= b[j] for j in range(len(position))):
                raise self.fail(
                    f"{where}.position",
                    list(position),
                    f"wave gauge {name!r} stands over obstacles[{k}] (the gauge measures the "
                    "surface height from the tank bottom)",
                )

    def too_many(self, key: str, value: Any, count: float, what: str) -> CaseError:
        need = count * BYTES_PER_PARTICLE
        return self.fail(
            key,
            value,
            f"{what} {count:,.0f} particles, about {need / 1024**3:,.3g} GiB at "
            f"{BYTES_PER_PARTICLE} B each (limit {MAX_MEMORY_BYTES / 1024**3:.3g} GiB, this "
            "machine's memory): use a larger spacing",
        )

    def lattice_bound(self, tank: Tank, spacing: float, re: float) -> None:
        """Reject a lattice too large for memory before any array of it is built: every axis
        has a wall with `dummy_layers` layers behind it, at least (layers + 1) x the product of
        the other axes' node counts particles."""
        n = [s / spacing + 1.0 for s in tank.size]
        layers = geometry.dummy_layers_for(re) + 1.0
        bound = max(layers * math.prod(n[:a] + n[a + 1 :]) for a in range(len(n)))
        if not bound * BYTES_PER_PARTICLE <= MAX_MEMORY_BYTES:  # also catches inf and nan
            raise self.too_many("particles.spacing", spacing, bound, "gives the walls at least")

    def particle_count(self, case: Case) -> None:
        spacing = case.spacing
        key = "particles.spacing"
        lattice = geometry.lattice_of(case)
        for i, block in enumerate(case.obstacles):
            lo, hi = lattice.snap_box(block.min, block.max)
            nodes = math.prod(b - a + 1 for a, b in zip(lo, hi, strict=True))
            if nodes * BYTES_PER_PARTICLE > MAX_MEMORY_BYTES:
                raise self.too_many(f"obstacles[{i}]", block.min, nodes, "holds")
        counts = geometry.count_particles(case)
        if counts.fluid < MIN_FLUID_PARTICLES:
            raise self.fail(
                key,
                spacing,
                f"gives {counts.fluid} fluid particles, at least {MIN_FLUID_PARTICLES} are needed: "
                "use a smaller spacing",
            )
        if counts.total * BYTES_PER_PARTICLE > MAX_MEMORY_BYTES:
            raise self.too_many(key, spacing, counts.total, "gives")


def _box(lo: list[float] | tuple[float, ...], hi: list[float] | tuple[float, ...]) -> str:
    return " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi, strict=True)) + " m"


def _fmt(value: Any) -> str:
    """A value as it is written in TOML, for messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(str(k))} = {_fmt(v)}" for k, v in value.items()) + " }"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _key(name: str) -> str:
    """A key as it can be written in TOML: bare when it can be, else quoted (one line)."""
    return name if _BARE_KEY.fullmatch(name) else json.dumps(name)


_BARE_KEY = re.compile(r"[A-Za-z0-9_\-]+")


def _short(value: Any, limit: int = 60) -> str:
    """`_fmt(value)`, cut to about `limit` characters for messages."""
    text = _fmt(value)
    return text if len(text) <= limit else text[: limit - 4] + " ..."
