"""Placement: where the fluid, the obstacles and the probes of a case are, checked against the
tank and its particle lattice (`rsmps.geometry`), and the particle counts the lattice gives:
fluid inside the tank, obstacles inside it and at least one spacing thick, pressure probes on a
tank wall or an obstacle face, wave gauges inside the tank and not over an obstacle, force
probes on a wall the tank has, at least `MIN_FLUID_PARTICLES` fluid particles and no more
particles than the machine's memory holds (the walls' bound checked from the numbers alone
before any lattice array is built). Each problem is a `CaseError` from the `Validator`.
"""

from __future__ import annotations

import math
from typing import Any

from rsmps import case_schema, geometry
from rsmps.case_model import Block, Case, Fluid, Probe, Tank
from rsmps.case_schema import (
    BYTES_PER_PARTICLE,
    ELEVATION_RADIUS,
    MIN_FLUID_PARTICLES,
    PROBE_KEYS,
    PROBE_RADIUS_MAX,
    PROBE_WALL_TOLERANCE,
    SCHEMA,
    WALLS,
    box_text,
    toml_key,
    toml_value,
)
from rsmps.case_validation import Validator
from rsmps.errors import CaseError

NodeBox = tuple[tuple[int, ...], tuple[int, ...]]
"""An obstacle snapped to the lattice: its first and last node index per axis (`snap_box`)."""


def place_fluid(v: Validator, table: Any, tank: Tank) -> Fluid:
    """[fluid]: exactly one of a depth and blocks, inside the tank."""
    values = v.filled("fluid", "fluid", v.section("fluid", table))
    depth, blocks = values.get("depth"), values.get("blocks")
    if (depth is None) == (blocks is None):
        raise CaseError(f"{v.label}: [fluid] needs exactly one of fluid.depth (m) or fluid.blocks")
    height = tank.size[-1]
    if depth is not None and depth > height + 1e-9:
        raise v.fail(
            "fluid.depth", depth, f"fluid outside the tank (height {toml_value(height)} m)"
        )
    lo = [-s / 2 for s in tank.size[:-1]] + [0.0]
    hi = [s / 2 for s in tank.size[:-1]] + [height]
    for i, block in enumerate(blocks or ()):
        for a in range(v.dim):
            if block.min[a] < lo[a] - 1e-9 or block.max[a] > hi[a] + 1e-9:
                raise v.fail(
                    f"fluid.blocks[{i}]",
                    {"min": list(block.min), "max": list(block.max)},
                    f"fluid outside the tank {box_text(lo, hi)}",
                )
    return Fluid(
        depth=depth,
        blocks=blocks,
        **{k: values[k] for k in ("density", "viscosity", "gravity")},
    )


def tank_lattice(v: Validator, tank: Tank, spacing: float, re: float) -> geometry.Lattice:
    """The tank's lattice, once the walls' particles are known to fit in memory."""
    _lattice_bound(v, tank, spacing, re)
    return geometry.Lattice.of(tank.size, tank.closed, spacing, re)


def place_obstacles(
    v: Validator, value: Any, tank: Tank, lattice: geometry.Lattice
) -> tuple[Block, ...]:
    """[[obstacles]]: boxes inside the tank, at least one spacing thick once snapped."""
    if not isinstance(value, list):
        raise v.fail("obstacles", value, "expected an array of tables [[obstacles]]")
    lo = [-s / 2 for s in tank.size[:-1]] + [0.0]
    hi = [s / 2 for s in tank.size[:-1]] + [tank.size[-1]]
    out = []
    for i, table in enumerate(value):
        where = f"obstacles[{i}]"
        if not isinstance(table, dict):
            raise v.fail(where, table, "expected a table [[obstacles]]")
        v.check_keys(where, table, SCHEMA["obstacles"])
        values = {
            k: v.value(f"{where}.{toml_key(k)}", SCHEMA["obstacles"][k], x)
            for k, x in table.items()
        }
        values = v.filled(where, "obstacles", values)
        box = {"min": list(values["min"]), "max": list(values["max"])}
        if not all(a < b for a, b in zip(values["min"], values["max"], strict=True)):
            raise v.fail(where, box, "min must be below max on every axis")
        for a in range(v.dim):
            if values["min"][a] < lo[a] - 1e-9 or values["max"][a] > hi[a] + 1e-9:
                raise v.fail(where, box, f"the obstacle overlaps the tank walls {box_text(lo, hi)}")
        node_lo, node_hi = lattice.snap_box(values["min"], values["max"])
        if any(b - a < 1 for a, b in zip(node_lo, node_hi, strict=True)):
            raise v.fail(
                where,
                box,
                f"thinner than one particles.spacing = {toml_value(lattice.spacing)} m on an "
                "axis (its faces snap to the nearest lattice nodes)",
            )
        out.append(Block(values["min"], values["max"]))
    return tuple(out)


def place_probes(
    v: Validator, value: Any, lattice: geometry.Lattice, obstacles: tuple[Block, ...]
) -> tuple[Probe, ...]:
    """[[probes]]: each one's keys (`Validator.probe_keys`), then where it is."""
    if not isinstance(value, list):
        raise v.fail("probes", value, "expected an array of tables [[probes]]")
    out: list[Probe] = []
    boxes = [lattice.snap_box(b.min, b.max) for b in obstacles]
    spec = SCHEMA["probes"]
    for i, table in enumerate(value):
        where = f"probes[{i}]"
        kind, name = v.probe_keys(where, table, out)
        radius = None
        if "radius" in PROBE_KEYS[kind]:
            default = ELEVATION_RADIUS if kind == "elevation" else 2.1
            radius = (
                v.number(f"{where}.radius", table["radius"], spec["radius"].range)
                if "radius" in table
                else default * lattice.spacing
            )
            largest_radius = PROBE_RADIUS_MAX * lattice.spacing
            if radius > largest_radius:
                raise v.fail(
                    f"{where}.radius",
                    radius,
                    f"must be at most {PROBE_RADIUS_MAX:g} particles.spacing = "
                    f"{largest_radius:g} m (a few kernel radii)",
                )
        if kind == "pressure":
            position = v.vector(f"{where}.position", table["position"])
            normal = _pressure_normal(v, where, name, table, position, lattice, boxes)
            diameter = v.value(
                f"{where}.diameter",
                spec["diameter"],
                table.get("diameter", spec["diameter"].default),
            )
            largest = max(lattice.size)
            if diameter > largest:
                raise v.fail(
                    f"{where}.diameter",
                    diameter,
                    f"must be at most the tank's largest size, {largest} m",
                )
            out.append(Probe(name, kind, position, normal, radius, diameter=diameter))
        elif kind == "elevation":
            position = v.vector(f"{where}.position", table["position"], horizontal=True)
            _check_gauge(v, where, name, position, lattice, boxes)
            out.append(Probe(name, kind, position, (), radius))
        else:
            wall = v.value(f"{where}.wall", spec["wall"], table["wall"])
            allowed_walls = [
                w
                for w, (axis, side) in WALLS.items()
                if (v.dim == 3 or axis != 1) and (lattice.closed or w != "z+")
            ]
            if wall not in allowed_walls:
                raise v.fail(
                    f"{where}.wall",
                    wall,
                    f"no such wall in this {v.dim}D "
                    f"{'closed' if lattice.closed else 'open'} tank; one of "
                    + ", ".join(allowed_walls),
                )
            out.append(Probe(name, kind, (), (), None, wall))
    return tuple(out)


def _pressure_normal(
    v: Validator,
    where: str,
    name: str,
    table: dict[str, Any],
    position: tuple[float, ...],
    lattice: geometry.Lattice,
    boxes: list[NodeBox],
) -> tuple[float, ...]:
    """The unit normal into the fluid of a pressure probe on a tank wall or obstacle face."""
    tol = PROBE_WALL_TOLERANCE * lattice.spacing + 1e-9
    walls = sorted(
        lattice.walls_near(position, tol) + lattice.obstacle_faces_near(boxes, position, tol)
    )
    if not walls:
        on = " or an obstacle face" if boxes else ""
        raise v.fail(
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
            for a in range(v.dim)
        ):
            raise v.fail(
                f"{where}.position",
                list(position),
                f"probe {name!r} is inside obstacles[{k}] (snapped to {box_text(lo, hi)})",
            )
    inward = walls[0][1]
    if "normal" in table:
        given = v.vector(f"{where}.normal", table["normal"])
        norm = math.sqrt(sum(c * c for c in given))
        if norm == 0.0:
            raise v.fail(f"{where}.normal", list(given), "must not be zero")
        normal = tuple(c / norm for c in given)
        if sum(a * b for a, b in zip(normal, inward, strict=True)) <= 0.0:
            raise v.fail(f"{where}.normal", list(given), "must point into the tank")
        return normal
    if len(walls) > 1 and abs(walls[0][0] - walls[1][0]) < 1e-12:
        raise v.fail(
            f"{where}.position",
            list(position),
            f"probe {name!r} is at an edge between walls: give {where}.normal",
        )
    return inward


def _check_gauge(
    v: Validator,
    where: str,
    name: str,
    position: tuple[float, ...],
    lattice: geometry.Lattice,
    boxes: list[NodeBox],
) -> None:
    """A wave gauge's line must be inside the tank and not over an obstacle."""
    lo, hi = lattice.inner_min[:-1], lattice.inner_max[:-1]
    if not all(a < x < b for a, x, b in zip(lo, position, hi, strict=True)):
        raise v.fail(
            f"{where}.position",
            list(position),
            f"wave gauge {name!r} is not inside the tank {box_text(lo, hi)}",
        )
    for k, (node_lo, node_hi) in enumerate(boxes):
        a, b = lattice.box_coords(node_lo, node_hi)
        if all(a[j] <= position[j] <= b[j] for j in range(len(position))):
            raise v.fail(
                f"{where}.position",
                list(position),
                f"wave gauge {name!r} stands over obstacles[{k}] (the gauge measures the "
                "surface height from the tank bottom)",
            )


def _too_many(v: Validator, key: str, value: Any, count: float, what: str) -> CaseError:
    need = count * BYTES_PER_PARTICLE
    return v.fail(
        key,
        value,
        f"{what} {count:,.0f} particles, about {need / 1024**3:,.3g} GiB at "
        f"{BYTES_PER_PARTICLE} B each (limit {case_schema.MAX_MEMORY_BYTES / 1024**3:.3g} "
        f"GiB, {case_schema.MEMORY_LIMITED_BY}): use a larger spacing",
    )


def _lattice_bound(v: Validator, tank: Tank, spacing: float, re: float) -> None:
    """Reject a lattice too large for memory before any array of it is built: every axis
    has a wall with `dummy_layers` layers behind it, at least (layers + 1) x the product of
    the other axes' node counts particles."""
    n = [s / spacing + 1.0 for s in tank.size]
    layers = geometry.dummy_layers_for(re) + 1.0
    bound = max(layers * math.prod(n[:a] + n[a + 1 :]) for a in range(len(n)))
    # `not <=` also catches inf and nan
    if not bound * BYTES_PER_PARTICLE <= case_schema.MAX_MEMORY_BYTES:
        raise _too_many(v, "particles.spacing", spacing, bound, "gives the walls at least")


def check_particle_count(v: Validator, case: Case) -> None:
    """At least `MIN_FLUID_PARTICLES` fluid particles, and every obstacle and the whole case
    within the machine's memory."""
    spacing = case.spacing
    key = "particles.spacing"
    lattice = geometry.lattice_of(case)
    for i, block in enumerate(case.obstacles):
        lo, hi = lattice.snap_box(block.min, block.max)
        nodes = math.prod(b - a + 1 for a, b in zip(lo, hi, strict=True))
        if nodes * BYTES_PER_PARTICLE > case_schema.MAX_MEMORY_BYTES:
            raise _too_many(v, f"obstacles[{i}]", block.min, nodes, "holds")
    counts = geometry.count_particles(case)
    if counts.fluid < MIN_FLUID_PARTICLES:
        raise v.fail(
            key,
            spacing,
            f"gives {counts.fluid} fluid particles, at least {MIN_FLUID_PARTICLES} are needed: "
            "use a smaller spacing",
        )
    if counts.total * BYTES_PER_PARTICLE > case_schema.MAX_MEMORY_BYTES:
        raise _too_many(v, key, spacing, counts.total, "gives")
