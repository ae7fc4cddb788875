"""The initial particles of a tank: fluid, one wall layer, and dummy layers behind it.

Conventions (tank frame, SI): origin at the centre of the tank bottom; 3D x in [-L/2, L/2],
y in [-B/2, B/2], z in [0, H]; 2D (x, z). Every particle sits on one cubic lattice of spacing l0.
Each axis has n = round(size / l0) intervals (a size that is not a multiple of l0 is rounded,
with a warning), centred in x and y, with the bottom at z = 0.

- Wall (kind 1): the lattice nodes on the boundary planes x = +-L/2, y = +-B/2, z = 0 and, when
  the tank is closed, z = H, within the tank extent. They take part in the pressure equation.
- Dummy (kind 2): `dummy_layers = ceil(re_number_density) - 1` further layers outside the walls,
  edges and corners included (the full lattice box of the outer extent minus the tank box). They
  count towards the number density only. An open tank has no roof, and its side walls and
  dummies stop at z = H.
- Fluid (kind 0): nodes strictly inside the tank and strictly inside the fluid region
  (z < depth, or min < x < max of a block, with a tolerance of 1e-6 l0; blocks are united).

- Obstacles (`[[obstacles]]` boxes): each face snaps to the nearest lattice node (no warning; the
  snapped box is what `Lattice.snap_box` returns). The solid is the union of the snapped node
  boxes; its nodes with a lattice neighbour (any of the 3^D - 1) outside the solid are wall
  particles (kind 1), the others dummy particles (kind 2), and fluid nodes inside it are removed.
  A box resting on the floor shares its bottom layer with the floor's wall nodes.

Particles are ordered fluid, wall, dummy; within each kind in lattice order (z slowest, x fastest).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from rsmps.case_model import Case

FLUID, WALL, DUMMY = 0, 1, 2
"""Particle kinds, as the core expects them (docs/core-api.md)."""
SPILLED = 3
"""The core's kind of a fluid particle spilled over an open tank's walls (out of the flow)."""

LATTICE_TOLERANCE = 1e-6
"""Tolerance in l0 of the 'multiple of l0' check and of the strict fluid-region tests."""


def dummy_layers_for(re_number_density: float) -> int:
    """Dummy layers needed behind the wall to fill the number-density radius (in l0): 2.1 -> 2."""
    return math.ceil(re_number_density - 1e-9) - 1


@dataclass(frozen=True)
class Lattice:
    """The integer lattice of a tank: n intervals of `spacing` m per axis, last axis vertical."""

    spacing: float
    """m, l0"""
    intervals: tuple[int, ...]
    closed: bool
    dummy_layers: int

    @classmethod
    def of(
        cls, size: Sequence[float], closed: bool, spacing: float, re_number_density: float
    ) -> Lattice:
        """The lattice of a tank of nominal inner `size` (m), without warnings."""
        n = tuple(max(1, math.floor(s / spacing + 0.5)) for s in size)
        return cls(spacing, n, closed, dummy_layers_for(re_number_density))

    @property
    def dimension(self) -> int:
        return len(self.intervals)

    @property
    def size(self) -> tuple[float, ...]:
        """The rounded inner size n l0, m: where the walls actually are."""
        return tuple(n * self.spacing for n in self.intervals)

    def off_lattice_axes(self, size: Sequence[float]) -> list[int]:
        """Axes whose nominal size is not a multiple of l0 within `LATTICE_TOLERANCE` l0."""
        return [
            a
            for a, (s, n) in enumerate(zip(size, self.intervals, strict=True))
            if abs(s / self.spacing - n) > LATTICE_TOLERANCE
        ]

    @property
    def inner_min(self) -> tuple[float, ...]:
        """Lower wall planes, m: (-L/2, [-B/2,] 0)."""
        return tuple(self._coord(a, 0) for a in range(self.dimension))

    @property
    def inner_max(self) -> tuple[float, ...]:
        """Upper wall planes, m: (L/2, [B/2,] H) (the roof plane exists only if closed)."""
        return tuple(self._coord(a, n) for a, n in enumerate(self.intervals))

    def _vertical(self, axis: int) -> bool:
        return axis == self.dimension - 1

    def _coord(self, axis: int, index: int) -> float:
        """Coordinate of node `index` on `axis`, m."""
        return float(self._coords(axis, np.array([index]))[0])

    def _coords(self, axis: int, index: NDArray[np.int64]) -> NDArray[np.float64]:
        if self._vertical(axis):
            return (index * self.spacing).astype(np.float64)
        return ((2 * index - self.intervals[axis]) * (0.5 * self.spacing)).astype(np.float64)

    def node_index(self, axis: int, coord: float) -> int:
        """Index of the lattice node nearest to `coord` (m) on `axis`."""
        x = coord / self.spacing
        if not self._vertical(axis):
            x += 0.5 * self.intervals[axis]
        return math.floor(x + 0.5)

    def snap_box(
        self, lo: Sequence[float], hi: Sequence[float]
    ) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Node indices (inclusive) of the box [lo, hi] (m) with each face on the nearest node."""
        return (
            tuple(self.node_index(a, c) for a, c in enumerate(lo)),
            tuple(self.node_index(a, c) for a, c in enumerate(hi)),
        )

    def box_coords(
        self, node_lo: Sequence[int], node_hi: Sequence[int]
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Coordinates (m) of the corners of a node box."""
        return (
            tuple(self._coord(a, i) for a, i in enumerate(node_lo)),
            tuple(self._coord(a, i) for a, i in enumerate(node_hi)),
        )

    def obstacle_faces_near(
        self,
        boxes: Sequence[tuple[tuple[int, ...], tuple[int, ...]]],
        position: Sequence[float],
        tol: float,
    ) -> list[tuple[float, tuple[float, ...]]]:
        """(distance, outward unit normal) of the obstacle faces within `tol` m of `position`.

        `boxes` are snapped node boxes (`snap_box`). A face lying on a tank wall plane is not
        exposed and is skipped.
        """
        dim = self.dimension
        found = []
        for node_lo, node_hi in boxes:
            lo, hi = self.box_coords(node_lo, node_hi)
            if not all(lo[a] - tol <= position[a] <= hi[a] + tol for a in range(dim)):
                continue
            for a in range(dim):
                top = self.intervals[a]
                for plane, sign, index in ((lo[a], -1.0, node_lo[a]), (hi[a], 1.0, node_hi[a])):
                    on_wall = index == 0 or (
                        index == top and (self.closed or not self._vertical(a))
                    )
                    distance = abs(position[a] - plane)
                    if not on_wall and distance <= tol:
                        found.append((distance, tuple(sign if b == a else 0.0 for b in range(dim))))
        return sorted(found)

    def node_range(self, axis: int) -> tuple[int, int]:
        """First and last node index (inclusive) of the outer box on `axis`."""
        d, n = self.dummy_layers, self.intervals[axis]
        if self._vertical(axis) and not self.closed:
            return -d, n
        return -d, n + d

    def interior_range(self, axis: int) -> tuple[int, int]:
        """First and last node index (inclusive) strictly inside the walls on `axis`."""
        n = self.intervals[axis]
        if self._vertical(axis) and not self.closed:
            return 1, n
        return 1, n - 1

    def indices(self, axis: int) -> NDArray[np.int64]:
        lo, hi = self.node_range(axis)
        return np.arange(lo, hi + 1, dtype=np.int64)

    def coords(self, axis: int) -> NDArray[np.float64]:
        """Coordinates of the outer box's nodes on `axis`, m."""
        return self._coords(axis, self.indices(axis))

    def domain(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The box the particles must stay in, m: the outer extent plus half a spacing.

        An open tank's box reaches four times the tank height, so splashes above the side walls
        do not stop the run (the 2D dam break shoots a lone particle to 0.8 m, twice its tank's
        height, at t = 0.55 s; a particle that still leaves the box stops the run).
        """
        lo = np.array([self._coord(a, self.node_range(a)[0]) for a in range(self.dimension)])
        hi = np.array([self._coord(a, self.node_range(a)[1]) for a in range(self.dimension)])
        if not self.closed:
            hi[-1] = max(hi[-1], 4.0 * self.size[-1])
        return lo - 0.5 * self.spacing, hi + 0.5 * self.spacing

    def walls_near(
        self, position: Sequence[float], tol: float
    ) -> list[tuple[float, tuple[float, ...]]]:
        """(distance, inward unit normal) of the walls within `tol` m of `position`, nearest first.

        A point is near a wall when it is within `tol` of the wall plane and within `tol` of the
        wall's extent on the other axes.
        """
        lo, hi, dim = self.inner_min, self.inner_max, self.dimension
        inside = all(lo[a] - tol <= position[a] <= hi[a] + tol for a in range(dim))
        if not inside:
            return []
        found = []
        for a in range(dim):
            for plane, sign in ((lo[a], 1.0), (hi[a], -1.0)):
                if self._vertical(a) and sign < 0 and not self.closed:
                    continue
                distance = abs(position[a] - plane)
                if distance <= tol:
                    found.append((distance, tuple(sign if b == a else 0.0 for b in range(dim))))
        return sorted(found)


@dataclass(frozen=True)
class Counts:
    """Number of particles by kind."""

    fluid: int
    wall: int
    dummy: int

    @property
    def total(self) -> int:
        return self.fluid + self.wall + self.dummy


@dataclass(frozen=True)
class Particles:
    """The initial particle set of a case, in the order fluid, wall, dummy."""

    positions: NDArray[np.float64]
    """(N, D), m, tank frame"""
    kind: NDArray[np.uint8]
    """(N,), FLUID / WALL / DUMMY"""
    domain_min: NDArray[np.float64]
    """(D,), m"""
    domain_max: NDArray[np.float64]
    """(D,), m"""
    lattice: Lattice

    def counts(self) -> Counts:
        c = np.bincount(self.kind, minlength=3)
        return Counts(int(c[FLUID]), int(c[WALL]), int(c[DUMMY]))


def lattice_of(case: Case) -> Lattice:
    return Lattice.of(case.tank.size, case.tank.closed, case.spacing, case.solver.re_number_density)


def _fluid_axis_masks(case: Case, lat: Lattice) -> list[list[NDArray[np.bool_]]]:
    """For each fluid region, one boolean mask per axis over that axis's outer-box nodes.

    A node is fluid when, for some region, every axis mask is true at its index on that axis.
    """
    tol = LATTICE_TOLERANCE * lat.spacing
    interior = []
    for a in range(lat.dimension):
        lo, hi = lat.interior_range(a)
        idx = lat.indices(a)
        interior.append((idx >= lo) & (idx <= hi))
    if case.fluid.depth is not None:
        masks = list(interior)
        masks[-1] = masks[-1] & (lat.coords(lat.dimension - 1) < case.fluid.depth - tol)
        return [masks]
    regions = []
    for block in case.fluid.blocks or ():
        masks = []
        for a in range(lat.dimension):
            c = lat.coords(a)
            masks.append(interior[a] & (c > block.min[a] + tol) & (c < block.max[a] - tol))
        regions.append(masks)
    return regions


def _union_count(regions: list[list[NDArray[np.bool_]]]) -> int:
    """Number of nodes in the union of the regions' boxes, without building the lattice.

    Nodes are grouped per axis by which regions contain them; the union is then counted on the
    small grid of those groups.
    """
    if not regions:
        return 0
    dim = len(regions[0])
    covered: NDArray[np.bool_] | None = None
    weight: NDArray[np.int64] | None = None
    for a in range(dim):
        signature = np.stack([r[a] for r in regions], axis=1)  # (nodes, regions)
        groups, counts = np.unique(signature, axis=0, return_counts=True)
        shape = [1] * dim + [len(regions)]
        shape[a] = len(groups)
        g = groups.reshape(shape)
        covered = g if covered is None else covered & g
        w_shape = [1] * dim
        w_shape[a] = len(counts)
        w = counts.astype(np.int64).reshape(w_shape)
        weight = w if weight is None else weight * w
    assert covered is not None and weight is not None
    return int((covered.any(axis=-1) * weight).sum())


@dataclass(frozen=True)
class _Solid:
    """The obstacles on the sub-grid of their bounding box (array axes z slowest, x fastest)."""

    start: tuple[int, ...]
    """node index of the sub-grid's first node, per lattice axis"""
    solid: NDArray[np.bool_]
    surface: NDArray[np.bool_]
    """solid nodes with a neighbour outside the solid: wall particles"""

    def window(self, lat: Lattice, a: int) -> slice:
        """The sub-grid's nodes among `lat.indices(a)`."""
        first = self.start[a] - lat.node_range(a)[0]
        return slice(first, first + self.solid.shape[lat.dimension - 1 - a])


def _obstacles(case: Case, lat: Lattice) -> _Solid | None:
    boxes = [lat.snap_box(b.min, b.max) for b in case.obstacles]
    if not boxes:
        return None
    dim = lat.dimension
    start = tuple(min(lo[a] for lo, _ in boxes) for a in range(dim))
    stop = tuple(max(hi[a] for _, hi in boxes) for a in range(dim))
    shape = tuple(stop[a] - start[a] + 1 for a in reversed(range(dim)))
    solid = np.zeros(shape, dtype=bool)
    for lo, hi in boxes:
        solid[
            tuple(slice(lo[a] - start[a], hi[a] - start[a] + 1) for a in reversed(range(dim)))
        ] = True
    padded = np.pad(solid, 1, constant_values=False)
    inner = np.ones_like(solid)
    for shift in np.ndindex(*(3,) * dim):
        inner &= padded[tuple(slice(k, k + n) for k, n in zip(shift, shape, strict=True))]
    return _Solid(start, solid, solid & ~inner)


def _region(masks: Sequence[NDArray[np.bool_]], dim: int) -> NDArray[np.bool_]:
    """The grid (z slowest) of the product of per-axis masks."""
    out = np.ones([1] * dim, dtype=bool)
    for a, m in enumerate(masks):
        shape = [1] * dim
        shape[dim - 1 - a] = len(m)
        out = out & m.reshape(shape)
    return out


def count_particles(case: Case) -> Counts:
    """Particle counts by kind of `build_tank(case)`, computed without building the particles
    (obstacles: on the sub-grid of their bounding box only)."""
    lat = lattice_of(case)
    outer = tank_box = interior = 1
    for a in range(lat.dimension):
        lo, hi = lat.node_range(a)
        outer *= hi - lo + 1
        tank_box *= lat.intervals[a] + 1
        ilo, ihi = lat.interior_range(a)
        interior *= max(0, ihi - ilo + 1)
    regions = _fluid_axis_masks(case, lat)
    fluid = _union_count(regions)
    wall, dummy = tank_box - interior, outer - tank_box
    solid = _obstacles(case, lat)
    if solid is not None:
        dim = lat.dimension
        windows = [solid.window(lat, a) for a in range(dim)]
        in_fluid = np.zeros(solid.solid.shape, dtype=bool)
        for masks in regions:
            in_fluid |= _region([m[w] for m, w in zip(masks, windows, strict=True)], dim)
        tank_interior = []
        for a in range(dim):
            idx = lat.indices(a)[windows[a]]
            ilo, ihi = lat.interior_range(a)
            tank_interior.append((idx >= ilo) & (idx <= ihi))
        in_interior = _region(tank_interior, dim)
        fluid -= int((in_fluid & solid.solid).sum())
        wall += int((solid.surface & in_interior).sum())
        dummy += int((solid.solid & ~solid.surface).sum())
    return Counts(fluid=fluid, wall=wall, dummy=dummy)


def build_tank(case: Case) -> Particles:
    """Fluid, wall and dummy particles of `case` (see the module docstring for the rules).

    Warns (`UserWarning`) when a tank size is not a multiple of the spacing; the rounded size
    n l0 is used.
    """
    lat = lattice_of(case)
    axes = "xyz" if lat.dimension == 3 else "xz"
    for a in lat.off_lattice_axes(case.tank.size):
        warnings.warn(
            f"{case.path}: tank.size[{a}] = {case.tank.size[a]!r} m is not a multiple of "
            f"particles.spacing = {case.spacing!r} m; using {lat.size[a]:.9g} m "
            f"({lat.intervals[a]} intervals along {axes[a]})",
            stacklevel=2,
        )
    dim = lat.dimension

    def along(a: int, values: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """A per-axis array shaped to broadcast over the grid (z slowest, x fastest)."""
        shape = [1] * dim
        shape[dim - 1 - a] = len(values)
        return values.reshape(shape)

    in_tank = np.ones([1] * dim, dtype=bool)
    in_interior = np.ones([1] * dim, dtype=bool)
    for a in range(dim):
        idx = lat.indices(a)
        ilo, ihi = lat.interior_range(a)
        in_tank = in_tank & along(a, (idx >= 0) & (idx <= lat.intervals[a]))
        in_interior = in_interior & along(a, (idx >= ilo) & (idx <= ihi))
    shape = tuple(len(lat.indices(a)) for a in reversed(range(dim)))
    in_tank = np.broadcast_to(in_tank, shape)
    in_interior = np.broadcast_to(in_interior, shape)
    fluid = np.zeros(shape, dtype=bool)
    for masks in _fluid_axis_masks(case, lat):
        region = np.ones([1] * dim, dtype=bool)
        for a, m in enumerate(masks):
            region = region & along(a, m)
        fluid |= region
    wall = in_tank & ~in_interior
    dummy = ~in_tank
    solid = _obstacles(case, lat)
    if solid is not None:
        window = tuple(solid.window(lat, a) for a in reversed(range(dim)))
        fluid[window] &= ~solid.solid
        wall = wall.copy()
        wall[window] |= solid.surface
        dummy = dummy.copy()
        dummy[window] |= solid.solid & ~solid.surface
    selections = (fluid, wall, dummy)

    coords = [lat.coords(a) for a in range(dim)]
    parts, kinds = [], []
    for kind, mask in zip((FLUID, WALL, DUMMY), selections, strict=True):
        nodes = np.nonzero(mask)
        parts.append(np.stack([coords[a][nodes[dim - 1 - a]] for a in range(dim)], axis=1))
        kinds.append(np.full(len(nodes[0]), kind, dtype=np.uint8))
    domain_min, domain_max = lat.domain()
    return Particles(
        positions=np.ascontiguousarray(np.concatenate(parts), dtype=np.float64),
        kind=np.concatenate(kinds),
        domain_min=domain_min,
        domain_max=domain_max,
        lattice=lat,
    )
