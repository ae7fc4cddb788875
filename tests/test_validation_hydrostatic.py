"""Hydrostatics, 2D and 3D: after settling, the wall probes read rho g d (+ rho g l0/2, since a
particle free surface is defined only to half a spacing), the vertical pressure gradient is rho g,
no particle leaves the tank and the free surface keeps its height.

d is the depth below the free surface as it stands: the mean height of the free-surface particles
away from the walls, averaged over the same second half of the run as the probe pressures. How far
that surface moved from the initial top layer is asserted separately (within l0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rsmps
from conftest import ROOT, save_plot
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")


@pytest.mark.parametrize("name", ["hydrostatic_2d", "hydrostatic_3d"])
def test_hydrostatic_tank(name: str, tmp_path: Path) -> None:
    case = rsmps.load_case(ROOT / "cases" / f"{name}.toml")
    parts = build_tank(case)
    sim = create_simulation(case, parts)
    rho, g, l0 = case.fluid.density, case.fluid.gravity, case.spacing
    fluid = parts.kind == 0
    z_top0 = parts.positions[fluid, -1].max()
    size = np.array(case.tank.size)
    away = np.all(np.abs(parts.positions[:, :-1]) < size[:-1] / 2 - 3 * l0, axis=1)

    def surface_height() -> float:
        x = sim.positions
        top = fluid & sim.free_surface & away & (x[:, -1] > z_top0 - 3 * l0)
        return float(x[top, -1].mean())

    sim.advance_to(case.time.end / 2)
    heights = []
    for t_next in np.linspace(case.time.end / 2, case.time.end, 21)[1:]:
        sim.advance_to(t_next)
        heights.append(surface_height())
    z_surface = float(np.mean(heights))

    t, p, _ = sim.take_probe_samples()
    late = t >= case.time.end / 2
    z = np.array([pr.position[-1] for pr in case.probes])
    measured = p[late].mean(axis=0)
    expected = rho * g * (z_surface - z) + rho * g * l0 / 2
    rel_initial = (measured - (rho * g * (z_top0 - z) + rho * g * l0 / 2)) / measured
    rel = (measured - expected) / expected
    slope = -np.polyfit(z, measured, 1)[0]
    slope_err = (slope - rho * g) / (rho * g)
    print(f"\n{name}: probes at z = {z} m")
    print(f"  measured {np.round(measured, 1)} Pa, expected {np.round(expected, 1)} Pa")
    print(
        f"  relative errors {np.round(rel * 100, 2)} %; dp/dz = {slope:.1f} Pa/m ({slope_err:+.2%})"
    )
    print(f"  (against the initial top layer instead: {np.round(rel_initial * 100, 2)} %)")

    x = sim.positions
    lo = np.r_[-size[:-1] / 2, 0.0]
    hi = np.r_[size[:-1] / 2, size[-1]]
    inside = np.all((x[fluid] > lo) & (x[fluid] < hi), axis=1)
    print(f"  free surface {z_surface:.4f} m (initial top layer {z_top0:.4f} m)")

    def draw(ax):  # type: ignore[no-untyped-def]
        for k, pr in enumerate(case.probes):
            ax.plot(t, p[:, k], label=f"{pr.name} (z = {pr.position[-1]} m)")
            ax.axhline(expected[k], color="k", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p [Pa]")
        ax.legend()

    save_plot(tmp_path / f"{name}.png", draw)

    assert np.all(np.abs(rel) <= 0.05), f"wall pressure off by {rel}"
    assert abs(slope_err) <= 0.02, f"pressure gradient off by {slope_err:.2%}"
    assert inside.all(), f"{(~inside).sum()} fluid particles left the tank"
    assert abs(z_surface - z_top0) <= l0, f"free surface moved to {z_surface}"
