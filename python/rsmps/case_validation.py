"""Validation: the raw TOML dict of a case file becomes a `Case`, or a `CaseError` at the first
problem naming the file, the dotted key and the value (SPEC §8), before any heavy work: types,
ranges, probes on the walls and inside the tank, fluid inside the tank, and particle counts
against `MIN_FLUID_PARTICLES` and the machine's memory (checked from the numbers alone before
any lattice array is built).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rsmps import case_schema, geometry
from rsmps.case_model import (
    Block,
    Case,
    Fluid,
    Harmonic,
    Motion,
    Output,
    Probe,
    Solver,
    Tank,
    Time,
)
from rsmps.case_schema import (
    ABSENT,
    BYTES_PER_PARTICLE,
    DERIVED,
    DOFS,
    DOFS_2D,
    ELEVATION_RADIUS,
    HARMONIC,
    MAX_STEPS,
    MIN_FLUID_PARTICLES,
    PROBE_KEYS,
    PROBE_WALL_TOLERANCE,
    REQUIRED,
    ROTATIONS,
    SCHEMA,
    WALLS,
    Key,
    Range,
    box_text,
    short_value,
    toml_key,
    toml_value,
)
from rsmps.errors import CaseError
from rsmps.motion_table import read_motion_table

_NAME_RE = re.compile(r"[A-Za-z0-9_.\-]+")
"""A probe's name: letters, digits, '_', '-' and '.'."""


class Validator:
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

    # -- the case ------------------------------------------------------------------------------

    def case(self, raw: dict[str, Any]) -> Case:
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

        tank = Tank(**self.filled("tank", "tank", self.section("tank", raw.get("tank", {}))))
        spacing = self.filled(
            "particles", "particles", self.section("particles", raw.get("particles", {}))
        )["spacing"]
        time = Time(**self.filled("time", "time", self.section("time", raw.get("time", {}))))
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
        solver = Solver(
            **self.filled("solver", "solver", self.section("solver", raw.get("solver", {})))
        )
        if not solver.surface_n_low < solver.surface_n_high:
            raise self.fail(
                "solver.surface_n_low",
                solver.surface_n_low,
                f"must be below solver.surface_n_high = {toml_value(solver.surface_n_high)}",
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
                "fluid.depth", depth, f"fluid outside the tank (height {toml_value(height)} m)"
            )
        lo = [-s / 2 for s in tank.size[:-1]] + [0.0]
        hi = [s / 2 for s in tank.size[:-1]] + [height]
        for i, block in enumerate(blocks or ()):
            for a in range(self.dim):
                if block.min[a] < lo[a] - 1e-9 or block.max[a] > hi[a] + 1e-9:
                    raise self.fail(
                        f"fluid.blocks[{i}]",
                        {"min": list(block.min), "max": list(block.max)},
                        f"fluid outside the tank {box_text(lo, hi)}",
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
                k: self.value(f"{where}.{toml_key(k)}", SCHEMA["obstacles"][k], v)
                for k, v in table.items()
            }
            values = self.filled(where, "obstacles", values)
            box = {"min": list(values["min"]), "max": list(values["max"])}
            if not all(a < b for a, b in zip(values["min"], values["max"], strict=True)):
                raise self.fail(where, box, "min must be below max on every axis")
            for a in range(self.dim):
                if values["min"][a] < lo[a] - 1e-9 or values["max"][a] > hi[a] + 1e-9:
                    raise self.fail(
                        where, box, f"the obstacle overlaps the tank walls {box_text(lo, hi)}"
                    )
            node_lo, node_hi = lattice.snap_box(values["min"], values["max"])
            if any(b - a < 1 for a, b in zip(node_lo, node_hi, strict=True)):
                raise self.fail(
                    where,
                    box,
                    f"thinner than one particles.spacing = {toml_value(lattice.spacing)} m on an "
                    "axis (its faces snap to the nearest lattice nodes)",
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
            motion_table = read_motion_table(self, table, time)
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
        v = {
            k: self.number(f"{where}.{toml_key(k)}", x, HARMONIC[k].range) for k, x in value.items()
        }
        if "amplitude" not in v:
            raise CaseError(f"{self.label}: {where}.amplitude is required ({unit})")
        if ("omega" in v) == ("period" in v):
            raise self.fail(where, value, "give exactly one of omega (rad/s) and period (s)")
        omega = v["omega"] if "omega" in v else 2.0 * math.pi / v["period"]
        return Harmonic(dof, v["amplitude"], omega, v.get("phase", 0.0), v.get("ramp", 0.0))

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
                        f"{self.label}: {where}.{toml_key(k)} is not a key of a {kind} probe; "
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
                f"{box_text(lattice.inner_min, lattice.inner_max)})",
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
                    f"probe {name!r} is inside obstacles[{k}] (snapped to {box_text(lo, hi)})",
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
                f"wave gauge {name!r} is not inside the tank {box_text(lo, hi)}",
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
            f"{BYTES_PER_PARTICLE} B each (limit {case_schema.MAX_MEMORY_BYTES / 1024**3:.3g} "
            "GiB, this machine's memory): use a larger spacing",
        )

    def lattice_bound(self, tank: Tank, spacing: float, re: float) -> None:
        """Reject a lattice too large for memory before any array of it is built: every axis
        has a wall with `dummy_layers` layers behind it, at least (layers + 1) x the product of
        the other axes' node counts particles."""
        n = [s / spacing + 1.0 for s in tank.size]
        layers = geometry.dummy_layers_for(re) + 1.0
        bound = max(layers * math.prod(n[:a] + n[a + 1 :]) for a in range(len(n)))
        # `not <=` also catches inf and nan
        if not bound * BYTES_PER_PARTICLE <= case_schema.MAX_MEMORY_BYTES:
            raise self.too_many("particles.spacing", spacing, bound, "gives the walls at least")

    def particle_count(self, case: Case) -> None:
        spacing = case.spacing
        key = "particles.spacing"
        lattice = geometry.lattice_of(case)
        for i, block in enumerate(case.obstacles):
            lo, hi = lattice.snap_box(block.min, block.max)
            nodes = math.prod(b - a + 1 for a, b in zip(lo, hi, strict=True))
            if nodes * BYTES_PER_PARTICLE > case_schema.MAX_MEMORY_BYTES:
                raise self.too_many(f"obstacles[{i}]", block.min, nodes, "holds")
        counts = geometry.count_particles(case)
        if counts.fluid < MIN_FLUID_PARTICLES:
            raise self.fail(
                key,
                spacing,
                f"gives {counts.fluid} fluid particles, at least {MIN_FLUID_PARTICLES} are needed: "
                "use a smaller spacing",
            )
        if counts.total * BYTES_PER_PARTICLE > case_schema.MAX_MEMORY_BYTES:
            raise self.too_many(key, spacing, counts.total, "gives")
