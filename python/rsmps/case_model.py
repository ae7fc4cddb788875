"""The resolved, immutable case: `Case` and its parts, every default filled in, SI units (but
the case file's degrees for angles). Built by `rsmps.load_case`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, make_dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rsmps.case_schema import CORE_TABLES, ROTATIONS, WALLS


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


_PYTHON_TYPES = {"float": float, "int": int, "bool": bool, "str": str}

_SOLVER_ROWS = [p for p in CORE_TABLES["params"] if p["section"] == "solver"]
Solver = make_dataclass(
    "Solver",
    [(p["key"], _PYTHON_TYPES[p["type"]]) for p in _SOLVER_ROWS],
    frozen=True,
)
Solver.__doc__ = """The [solver] keys, passed unchanged to the core: one field per row of the core's
parameter table in the solver section (docs/core-api.md)."""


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
    diameter: float | None = None
    """pressure: m, the face's diameter; other kinds None"""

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
            out["diameter"] = self.diameter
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
    checkpoint_interval: float = 0.5
    """s, 0 = only at the end and on Ctrl-C"""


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
    solver: Any
    """a Solver"""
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
                "checkpoint_interval": self.output.checkpoint_interval,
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
