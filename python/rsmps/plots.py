"""Figures of a run directory (results.h5, particles.vtkhdf) and of a study over several runs.

matplotlib is optional (`pip install matplotlib`, or the `plot` extra): it is imported on first
use with the Agg backend, and its absence is a `PlotError` with the install hint.

Per run (`plot_run`):
- `pressure.png`: the pressure probe histories, one panel per probe group (the letters of the
  probe name: A1, A2, A3 -> group A), each probe a line; `elevation.png` likewise for wave gauges.
- `snapshots.png` (when particles.vtkhdf exists): the fluid particles of the snapshots nearest
  the two largest peaks of the group-A-type probe (`peak_probe`) in the last excitation period
  (seed Figs. 3, 5, 6): 3D a side view (x-z, seen from -y, coloured by pressure) and a top view
  of the free surface (surface particles at (x, y), coloured by z); 2D the x-z plane coloured by
  pressure.

Per study (`plot_phase_overlays`): for the sway + surge cases (the seed's cases 2-5: harmonic
sway and surge only, told apart by the surge phase relative to sway in the resolved /case), one
figure per pressure probe with the phases overlaid, plus the sway-only case with the same sway
harmonic for reference (seed Figs. 4 and 7).
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rsmps.errors import RsmpsError
from rsmps.run_dir import replace_file
from rsmps.snapshots import FILE_NAME as PARTICLES_FILE
from rsmps.snapshots import Snapshot, nearest_snapshot

MATPLOTLIB_HINT = "matplotlib is needed for plots: pip install matplotlib"
PEAK_SEPARATION = 0.15
"""Two peaks picked for the snapshots are at least this fraction of a period apart."""
PEAK_SMOOTHING = 0.01
"""s: the peaks are picked on a running mean over this time, so a one-sample spike of the raw
(noisy) MPS pressure does not win over a real impact; the plots show the raw record."""


class PlotError(RsmpsError):
    """A figure cannot be drawn (matplotlib missing, no results in the directory)."""


def pyplot() -> Any:
    """matplotlib.pyplot with the Agg backend, or PlotError with the install hint."""
    try:
        import matplotlib
    except ImportError:
        raise PlotError(MATPLOTLIB_HINT) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass
class ProbeData:
    name: str
    kind: str
    units: str
    position: tuple[float, ...]
    time: NDArray[np.float64]
    value: NDArray[np.float64]


@dataclass
class RunData:
    """What the figures need from one run directory."""

    run_dir: Path
    case: dict[str, Any]
    """the resolved case (/case of results.h5)"""
    status: str
    probes: dict[str, ProbeData]

    @property
    def name(self) -> str:
        return str(self.case["case"]["name"])

    @property
    def dimension(self) -> int:
        return int(self.case["case"]["dimension"])

    @property
    def end_time(self) -> float:
        """s: the last probe sample (the case's end for a completed run)."""
        ends = [float(p.time[-1]) for p in self.probes.values() if len(p.time)]
        return max(ends) if ends else 0.0

    @property
    def particles(self) -> Path:
        return self.run_dir / PARTICLES_FILE

    def pressure_probes(self) -> list[str]:
        return sorted(n for n, p in self.probes.items() if p.kind == "pressure")


def load_run(run_dir: str | Path) -> RunData:
    """Read results.h5 of `run_dir`; PlotError when there is none."""
    run_dir = Path(run_dir)
    path = run_dir / "results.h5"
    if not path.is_file():
        raise PlotError(f"{run_dir}: no results.h5 (not a run directory)")
    try:
        with h5py.File(path, "r") as f:
            case = json.loads(f["case"].asstr()[()])
            status = str(f["run"].attrs.get("status", "unknown"))
            probes = {}
            for name, g in f["probes"].items():
                pos = g.attrs.get("position")
                probes[name] = ProbeData(
                    name=name,
                    kind=str(g.attrs["kind"]),
                    units=str(g.attrs["units"]),
                    position=tuple(float(x) for x in pos) if pos is not None else (),
                    time=g["time"][()],
                    value=g["value"][()],
                )
    except (OSError, KeyError) as e:
        raise PlotError(f"{path}: unreadable results ({e})") from e
    return RunData(run_dir=run_dir, case=case, status=status, probes=probes)


def probe_groups(names: list[str]) -> dict[str, list[str]]:
    """Probe names grouped by their leading letters (A1, A2 -> "A"), both sorted."""
    groups: dict[str, list[str]] = {}
    for n in sorted(names):
        m = re.match(r"[A-Za-z]+", n)
        groups.setdefault(m.group(0) if m else n, []).append(n)
    return groups


def excitation_period(case: dict[str, Any]) -> float | None:
    """s: 2 pi / the smallest omega of the case's harmonics, or None (no harmonic motion)."""
    motion = case.get("motion") or {}
    omegas = [v["omega"] for v in motion.values() if isinstance(v, dict) and "omega" in v]
    omegas = [w for w in omegas if w > 0]
    return 2.0 * math.pi / min(omegas) if omegas else None


def pressure_peaks(
    time: NDArray[np.float64], value: NDArray[np.float64], period: float | None, n: int = 2
) -> list[float]:
    """Times (s) of the `n` largest local maxima of `value` in the last `period` of the record
    (the whole record when `period` is None or longer), at least PEAK_SEPARATION periods apart,
    in time order. Picked on a running mean over PEAK_SMOOTHING."""
    if len(time) < 3:
        return []
    start = time[-1] - period if period is not None else time[0]
    sel = np.nonzero(time >= start)[0]
    t, v = time[sel], value[sel]
    if len(t) < 3:
        return []
    dt = float(np.median(np.diff(t)))
    width = max(1, int(round(PEAK_SMOOTHING / dt))) if dt > 0 else 1
    if width > 1 and len(v) > width:
        v = np.convolve(v, np.ones(width) / width, mode="same")
    inner = np.nonzero((v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:]))[0] + 1
    order = inner[np.argsort(v[inner], kind="stable")[::-1]]
    gap = PEAK_SEPARATION * (period if period is not None else t[-1] - t[0])
    picked: list[float] = []
    for i in order:
        if all(abs(t[i] - p) >= gap for p in picked):
            picked.append(float(t[i]))
            if len(picked) == n:
                break
    return sorted(picked)


def peak_probe(run: RunData) -> str | None:
    """The group-A-type probe: "A1" if present, else the first probe of the first group."""
    names = run.pressure_probes()
    if not names:
        return None
    if "A1" in names:
        return "A1"
    return next(iter(probe_groups(names).values()))[0]


def _probe_label(p: ProbeData) -> str:
    if p.position:
        return f"{p.name} (" + ", ".join(f"{x:g}" for x in p.position) + " m)"
    return p.name


def plot_histories(run: RunData, kind: str, path: Path) -> Path | None:
    """The histories of the `kind` probes of `run`, one panel per group; None if it has none."""
    names = sorted(n for n, p in run.probes.items() if p.kind == kind)
    if not names:
        return None
    plt = pyplot()
    groups = probe_groups(names)
    fig, axes = plt.subplots(
        len(groups), 1, figsize=(9, 2.8 * len(groups) + 0.6), sharex=True, squeeze=False
    )
    scale, units = (1e-3, "kPa") if kind == "pressure" else (1.0, run.probes[names[0]].units)
    quantity = {"pressure": "pressure", "elevation": "surface elevation"}.get(kind, kind)
    for ax, (group, members) in zip(axes[:, 0], groups.items(), strict=True):
        for n in members:
            p = run.probes[n]
            ax.plot(p.time, p.value * scale, lw=0.8, label=_probe_label(p))
        ax.set_ylabel(f"{quantity} [{units}]")
        ax.set_title(f"group {group}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{run.name}: {quantity} probes", fontsize=10)
    fig.tight_layout()
    return _save(plt, fig, path)


def _save(plt: Any, fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    png = io.BytesIO()
    fig.savefig(png, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    replace_file(path, png.getvalue())
    return path


def plot_snapshots(run: RunData, path: Path, probe: str | None = None) -> Path | None:
    """The snapshots nearest the two largest peaks of `probe` (default `peak_probe`) in the
    last excitation period; None without particles.vtkhdf, snapshots or a pressure probe."""
    probe = probe or peak_probe(run)
    if probe is None or not run.particles.is_file():
        return None
    p = run.probes[probe]
    peaks = pressure_peaks(p.time, p.value, excitation_period(run.case))
    shots = [(tp, nearest_snapshot(run.particles, tp)) for tp in peaks]
    shots2 = [(tp, s) for tp, s in shots if s is not None]
    if not shots2:
        return None
    plt = pyplot()
    three_d = run.dimension == 3
    size = run.case["tank"]["size"]
    ncols = 2 if three_d else 1
    fig, axes = plt.subplots(
        len(shots2), ncols, figsize=(6.5 * ncols, 3.4 * len(shots2) + 0.6), squeeze=False
    )
    pmax = max(float(np.percentile(s.pressure, 99.5)) for _, s in shots2) * 1e-3
    pmax = pmax if pmax > 0 else 1.0
    for row, (tp, s) in enumerate(shots2):
        peak_kpa = float(np.interp(tp, p.time, p.value)) * 1e-3
        what = f"{probe} peak {peak_kpa:.3g} kPa at t = {tp:.3f} s (snapshot t = {s.time:.3f} s)"
        ax = axes[row, 0]
        _side_view(fig, ax, s, size, three_d, pmax)
        ax.plot([p.position[0]], [p.position[-1]], marker="x", color="k", ms=8, mew=2)
        ax.set_title(what + (", side view from -y" if three_d else ""), fontsize=8)
        if three_d:
            _top_view(fig, axes[row, 1], s, size)
            axes[row, 1].set_title(f"free surface seen from above, t = {s.time:.3f} s", fontsize=8)
    fig.suptitle(f"{run.name}: free surface at the {probe} pressure peaks", fontsize=10)
    fig.tight_layout()
    return _save(plt, fig, path)


def _side_view(
    fig: Any, ax: Any, s: Snapshot, size: list[float], three_d: bool, pmax: float
) -> None:
    x, z = s.positions[:, 0], s.positions[:, -1]
    order = np.argsort(-s.positions[:, 1], kind="stable") if three_d else np.arange(len(x))
    sc = ax.scatter(
        x[order],
        z[order],
        c=s.pressure[order] * 1e-3,
        s=4,
        cmap="viridis",
        vmin=0.0,
        vmax=pmax,
        linewidths=0,
    )
    fig.colorbar(sc, ax=ax, label="pressure [kPa]")
    _tank_outline(ax, size[0], size[-1])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")


def _top_view(fig: Any, ax: Any, s: Snapshot, size: list[float]) -> None:
    surf = s.positions[s.free_surface] if s.free_surface.any() else s.positions
    order = np.argsort(surf[:, 2], kind="stable")
    sc = ax.scatter(
        surf[order, 0],
        surf[order, 1],
        c=surf[order, 2],
        s=5,
        cmap="coolwarm",
        vmin=float(np.percentile(surf[:, 2], 1)),
        vmax=float(np.percentile(surf[:, 2], 99)),
        linewidths=0,
    )
    fig.colorbar(sc, ax=ax, label="surface height z [m]")
    ax.plot(*_rect(size[0], size[1], centred=True), color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _rect(w: float, h: float, centred: bool) -> tuple[list[float], list[float]]:
    y0 = -h / 2 if centred else 0.0
    return [-w / 2, w / 2, w / 2, -w / 2, -w / 2], [y0, y0, y0 + h, y0 + h, y0]


def _tank_outline(ax: Any, length: float, height: float) -> None:
    ax.plot(*_rect(length, height, centred=False), color="k", lw=0.8)
    ax.set_aspect("equal")


def plot_run(
    run_dir: str | Path, out_dir: str | Path | None = None, prefix: str = ""
) -> list[Path]:
    """The per-case figures of one run directory into `out_dir` (default RUN_DIR/plots),
    named `<prefix>pressure.png`, `<prefix>elevation.png`, `<prefix>snapshots.png`."""
    pyplot()
    run = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else run.run_dir / "plots"
    made = [
        plot_histories(run, "pressure", out / f"{prefix}pressure.png"),
        plot_histories(run, "elevation", out / f"{prefix}elevation.png"),
        plot_snapshots(run, out / f"{prefix}snapshots.png"),
    ]
    return [m for m in made if m is not None]


# --------------------------------------------------------------------------------------------
# Study figures.
# --------------------------------------------------------------------------------------------


def _harmonics(case: dict[str, Any]) -> dict[str, dict[str, float]] | None:
    """dof -> harmonic of a purely harmonic motion, None for a table motion or none."""
    motion = case.get("motion")
    if not motion or "table" in motion:
        return None
    return {k: v for k, v in motion.items() if isinstance(v, dict) and "omega" in v}


def surge_phase(case: dict[str, Any]) -> float | None:
    """deg in [0, 360): surge phase minus sway phase of a sway + surge case (harmonic sway and
    surge, same omega, nothing else), else None."""
    h = _harmonics(case)
    if h is None or set(h) != {"sway", "surge"} or h["sway"]["omega"] != h["surge"]["omega"]:
        return None
    return float((h["surge"]["phase"] - h["sway"]["phase"]) % 360.0)


def _sway_key(case: dict[str, Any]) -> tuple[float, float] | None:
    h = _harmonics(case)
    if h is None or "sway" not in h:
        return None
    return (h["sway"]["amplitude"], h["sway"]["omega"])


def plot_phase_overlays(
    runs: dict[str, RunData], out_dir: str | Path, periods: float = 2.0
) -> list[Path]:
    """One figure per pressure probe overlaying the sway + surge cases of `runs` (label -> run)
    by surge phase, over their last `periods` excitation periods, with the sway-only case of the
    same sway harmonic as reference. Nothing when fewer than two phases are present."""
    phased = {k: r for k, r in runs.items() if surge_phase(r.case) is not None}
    if len(phased) < 2:
        return []
    # the sway harmonic shared by most of the phase cases
    keys = [_sway_key(r.case) for r in phased.values()]
    key = max(set(keys), key=keys.count)
    phased = dict(
        sorted(
            ((k, r) for k, r in phased.items() if _sway_key(r.case) == key),
            key=lambda kr: surge_phase(kr[1].case) or 0.0,
        )
    )
    reference = [
        (k, r)
        for k, r in runs.items()
        if _harmonics(r.case) is not None
        and set(_harmonics(r.case) or {}) == {"sway"}
        and _sway_key(r.case) == key
    ]
    common = set.intersection(*(set(r.pressure_probes()) for r in phased.values()))
    period = 2.0 * math.pi / key[1]
    plt = pyplot()
    out = Path(out_dir)
    made = []
    for name in sorted(common):
        fig, ax = plt.subplots(figsize=(9, 3.6))
        for label, r in phased.items():
            _overlay_line(
                ax, r, name, period, periods, f"surge phase {surge_phase(r.case):g} deg ({label})"
            )
        for label, r in reference[:1]:
            if name in r.probes:
                _overlay_line(
                    ax, r, name, period, periods, f"sway only ({label})", color="k", ls="--"
                )
        p = next(iter(phased.values())).probes[name]
        ax.set_xlabel("time [s]")
        ax.set_ylabel("pressure [kPa]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title(
            f"{_probe_label(p)}: sway + surge by phase, A = {key[0]:g} m, "
            f"omega = {key[1]:g} rad/s, last {periods:g} periods",
            fontsize=9,
        )
        fig.tight_layout()
        made.append(_save(plt, fig, out / f"phase_{name}.png"))
    return made


def _overlay_line(
    ax: Any, run: RunData, name: str, period: float, periods: float, label: str, **style: Any
) -> None:
    p = run.probes[name]
    if not len(p.time):
        return
    sel = p.time >= p.time[-1] - periods * period
    ax.plot(p.time[sel], p.value[sel] * 1e-3, lw=0.8, label=label, **style)
