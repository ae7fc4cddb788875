"""2D dam break (Koshizuka & Oka 1996 set-up) against Martin & Moyce (1952), a = 2.25 in series.

Converged particle codes (two MPS codes and DualSPHysics at a/25, a/50, a/100) all run 13-16 %
ahead of this experiment, almost entirely as a constant delay dT = t sqrt(2g/a) of about 0.25-0.27,
because no code models the gate. So the front is compared after the best delay dT in [0, 0.4]
(RMS of the relative front error <= 3 %), and dT and the unshifted error are printed. No damping is
tuned to shrink the unshifted error. The Koshizuka & Oka (1996) MPS front is compared too.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import rsmps
from conftest import ROOT, data_dir, save_plot
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

T_MIN, T_MAX, DELAY_MAX = 0.5, 2.6, 0.4


def front_history(case: rsmps.Case) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, Z) of the surge front: T = t sqrt(2g/a), Z = distance from the back wall / a. The front
    is the foremost fluid particle plus half a spacing (the edge of the volume it stands for)."""
    parts = build_tank(case)
    sim = create_simulation(case, parts)
    block = case.fluid.blocks[0]
    a = block.max[0] - block.min[0]
    wall = -case.tank.size[0] / 2
    scale = np.sqrt(2 * case.fluid.gravity / a)
    fluid = parts.kind == 0
    t_end = (T_MAX + DELAY_MAX + 0.1) / scale
    ts, zs = [0.0], [(parts.positions[fluid, 0].max() + case.spacing / 2 - wall) / a]
    while sim.time < t_end:
        sim.advance_to(sim.time + 0.0025)
        ts.append(sim.time * scale)
        zs.append((sim.positions[fluid, 0].max() + case.spacing / 2 - wall) / a)
    return np.array(ts), np.array(zs), a


def test_dam_break_front_against_martin_moyce(tmp_path: Path) -> None:
    data = data_dir("martin_moyce_1952_dambreak")
    mm = np.loadtxt(data / "martin_moyce_n2_2_a2.25in.csv", delimiter=",", skiprows=1)
    ko = np.loadtxt(data / "koshizuka_oka_1996_front.csv", delimiter=",", skiprows=1)
    case = rsmps.load_case(ROOT / "cases" / "dam_break_2d.toml")
    T, Z, a = front_history(case)

    sel = (mm[:, 0] >= T_MIN) & (mm[:, 0] <= T_MAX)
    t_exp, z_exp = mm[sel, 0], mm[sel, 1]
    assert len(t_exp) >= 3

    def rms(delay: float) -> float:
        return float(np.sqrt(np.mean(((np.interp(t_exp - delay, T, Z) - z_exp) / z_exp) ** 2)))

    delays = np.linspace(0.0, DELAY_MAX, 401)
    errors = np.array([rms(d) for d in delays])
    best = int(np.argmin(errors))
    ahead = float(np.mean(np.interp(t_exp, T, Z) / z_exp - 1))
    ko_sel = ko[:, 0] <= T.max()
    ko_rms = float(
        np.sqrt(np.mean(((np.interp(ko[ko_sel, 0], T, Z) - ko[ko_sel, 1]) / ko[ko_sel, 1]) ** 2))
    )
    print(f"\ndam break, l0 = a/{a / case.spacing:.0f}, {len(t_exp)} Martin & Moyce points")
    print(f"  unshifted: RMS {rms(0.0):.2%}, front {ahead:+.1%} ahead of the experiment")
    print(f"  best delay dT = {delays[best]:.3f}: RMS {errors[best]:.2%}")
    print(f"  against the Koshizuka & Oka 1996 MPS front: RMS {ko_rms:.2%}")

    def draw(ax):  # type: ignore[no-untyped-def]
        ax.plot(T, Z, label="rsmps")
        ax.plot(T + delays[best], Z, "--", label=f"rsmps, delayed by {delays[best]:.3f}")
        ax.plot(mm[:, 0], mm[:, 1], "o", label="Martin & Moyce 1952, a = 2.25 in")
        ax.plot(ko[:, 0], ko[:, 1], "s", label="Koshizuka & Oka 1996 (MPS)")
        ax.set_xlim(0, T.max())
        ax.set_ylim(0.9, 4.2)
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z = z / a")
        ax.legend()

    save_plot(tmp_path / "dam_break_front.png", draw)

    assert errors[best] <= 0.03, f"front RMS error {errors[best]:.2%} after the best delay"
    assert 0.0 < delays[best] < DELAY_MAX, "the best delay must lie inside the search range"


def test_dam_break_demo_splash_does_not_leave_the_domain(tmp_path: Path) -> None:
    """The demo case runs to its end: at t = 0.554 s a lone particle splashes to 0.8 m (twice
    the tank's height H), inside the open tank's domain (4 H high), and at t = 0.599 s a drop
    that has splashed above the right wall drifts out over it and is spilled (taken out of the
    flow), a handful at most, recorded in results.h5."""
    case = rsmps.load_case(ROOT / "cases" / "dam_break_2d.toml")
    result = rsmps.run(case, tmp_path / "run", progress=False)
    t, p = result.probe("R1")
    assert result.status == "completed"
    assert 0 <= result.spilled <= 5, f"{result.spilled} particles spilled"
    with h5py.File(result.results, "r") as f:
        assert f["run"].attrs["spilled_particles"] == result.spilled
    assert t[-1] >= case.time.end - case.time.step
    assert np.isfinite(p).all() and p.max() > 0.0
