"""The command line: `rsmps run CASE.toml`, `rsmps info CASE.toml`, `rsmps study CASE_DIR`,
`rsmps plot RUN_DIR` (also `python -m rsmps`).

Exit codes: 0 success; 2 bad input (command line or case file) or solver failure (one line
`rsmps: error: ...` on stderr, no traceback); 130 interrupted by Ctrl-C, 143 by SIGTERM, 129 by
SIGHUP (each stops a run at the end of a step, with a checkpoint).

`--set KEY=VALUE` overrides any case key by its dotted name (`time.end`, `motion.sway.amplitude`,
`probes[0].radius`); VALUE is read as a TOML value (`0.5`, `true`, `[0.4, 0.0, 0.06]`,
`{ amplitude = 0.01, omega = 5.0 }`) and, if it is none, taken as a string (`sum`).
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import signal
import sys
import tomllib
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from rsmps._version import __version__
from rsmps.case import load_case
from rsmps.case_model import Case
from rsmps.case_schema import BYTES_PER_PARTICLE
from rsmps.errors import CaseError, OutputError, RsmpsError, RunInterrupted, stop_on_signals
from rsmps.geometry import build_tank, count_particles
from rsmps.run_dir import dir_name


class _Parser(argparse.ArgumentParser):
    """argparse with the usage errors as one line `rsmps: error: ...` and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"rsmps: error: {message} (see `{self.prog} --help`)\n")


def _dir(text: str) -> Path:
    """A directory option's value; "" (which would mean the current directory) is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: an empty path; name a directory")
    return Path(text)


def parse_value(text: str) -> Any:
    """A `--set` value: a TOML value (number, boolean, string in quotes, array, inline table),
    else the text itself as a string."""
    try:
        parsed = tomllib.loads(f"value = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["value"] if list(parsed) == ["value"] else text


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """`--set KEY=VALUE` options as the `set` overrides of `load_case`."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise CaseError(f"--set {item!r}: expected KEY=VALUE, e.g. --set time.end=0.5")
        out[key.strip()] = parse_value(text.strip())
    return out


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a case key by its dotted name, e.g. --set time.end=0.5 --set "
        "motion.sway.amplitude=0.01 (repeatable; VALUE is read as TOML, else as a string; "
        "keys: docs/case-file.md)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rsmps",
        description="MPS liquid-sloshing solver. Case files: see README.md and cases/*.toml.",
    )
    parser.add_argument("--version", action="version", version=f"rsmps {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a case, writing results.h5 and probes.csv")
    run.add_argument("case", type=Path, metavar="CASE.toml")
    run.add_argument(
        "--out", type=_dir, metavar="DIR", help="output directory (default: runs/<case stem>)"
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run in the output directory (once this run has started)",
    )
    run.add_argument("--spacing", type=float, metavar="L0", help="override particles.spacing, m")
    run.add_argument("--end", type=float, metavar="T", help="override time.end, s")
    run.add_argument("--threads", type=int, metavar="N", help="solver threads (default: all)")
    run.add_argument(
        "--restart",
        type=_dir,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its checkpoint.h5 (same case; --end may extend it)",
    )
    _add_set(run)
    talk = run.add_mutually_exclusive_group()
    talk.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    talk.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="the particle counts first, then a progress line per output chunk (0.01 s) with "
        "the step, Courant number and surface particles, and a line per snapshot",
    )
    run.set_defaults(func=_run)

    info = sub.add_parser("info", help="particle counts, n0, lambda, memory, steps; no run")
    info.add_argument("case", type=Path, metavar="CASE.toml")
    info.add_argument("--spacing", type=float, metavar="L0", help="override particles.spacing, m")
    _add_set(info)
    info.set_defaults(func=_info)

    study = sub.add_parser(
        "study", help="run every case file of a folder (resumable), then draw the figures"
    )
    study.add_argument("case_dir", type=Path, metavar="CASE_DIR")
    study.add_argument(
        "--out", type=_dir, metavar="DIR", help="output folder (default: runs/study-<dirname>)"
    )
    study.add_argument("--spacing", type=float, metavar="L0", help="override particles.spacing, m")
    study.add_argument("--end", type=float, metavar="T", help="override time.end, s")
    study.add_argument("--threads", type=int, metavar="N", help="solver threads (default: all)")
    study.add_argument(
        "--only", nargs="+", metavar="NAME", help="run only these cases (file stems)"
    )
    study.add_argument(
        "--snapshot-interval",
        type=float,
        metavar="S",
        help="s between particle snapshots for every case, 0 = none (default: the case's, "
        "or 0.02 where it has none)",
    )
    study.add_argument("--no-plots", action="store_true", help="run only, draw no figures")
    _add_set(study)
    study.set_defaults(func=_study)

    plot = sub.add_parser("plot", help="draw the figures of a run directory into RUN_DIR/plots")
    plot.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    plot.set_defaults(func=_plot)
    return parser


def _study(args: argparse.Namespace) -> int:
    from rsmps.study import study

    result = study(
        args.case_dir,
        args.out,
        spacing=args.spacing,
        end=args.end,
        threads=args.threads,
        only=args.only,
        set=parse_sets(args.set),
        snapshot_interval=args.snapshot_interval,
        plots=not args.no_plots,
    )
    print(
        f"rsmps: study: {len(result.ran)} run, {len(result.skipped)} skipped (completed earlier); "
        f"results in {result.out_dir}",
        file=sys.stderr,
    )
    return 0


def _plot(args: argparse.Namespace) -> int:
    from rsmps.plots import plot_run

    for path in plot_run(args.run_dir):
        print(path)
    return 0


def _run(args: argparse.Namespace) -> int:
    from rsmps.run import run

    case = load_case(args.case, spacing=args.spacing, end=args.end, set=parse_sets(args.set))
    if args.restart is not None and args.out is not None and args.out != args.restart:
        raise CaseError(f"--out {args.out} and --restart {args.restart}: give one directory")
    if args.restart is not None and args.overwrite:
        raise CaseError(f"--overwrite and --restart {args.restart}: give one")
    out = args.restart or args.out or Path("runs") / dir_name(args.case.stem)
    if args.verbose:
        c = count_particles(case)
        print(
            f"rsmps: {case.name} ({case.dimension}D): {c.total:,} particles (fluid {c.fluid:,}, "
            f"wall {c.wall:,}, dummy {c.dummy:,}), dt = {case.time.step:g} s, "
            f"{case.time.steps:,} steps to t = {case.time.end:g} s; output in {out}",
            file=sys.stderr,
        )
    result = run(
        case,
        out,
        threads=args.threads,
        restart=args.restart is not None,
        overwrite=args.overwrite,
        progress=not args.quiet,
        verbose=args.verbose,
    )
    print(
        f"rsmps: {result.status}: {result.steps} steps in {result.wall_time:.1f} s; "
        f"results in {result.results}",
        file=sys.stderr,
    )
    return 0


def _vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _info(args: argparse.Namespace) -> int:
    case = load_case(args.case, spacing=args.spacing, set=parse_sets(args.set))
    particles = build_tank(case)
    lat = particles.lattice
    counts = particles.counts()
    l0 = case.spacing
    roof = "closed" if case.tank.closed else "open"
    size = " x ".join(f"{s:g}" for s in lat.size)
    lines = [
        f"case       {case.name} ({case.dimension}D, {roof} tank {size} m)",
        f"lattice    l0 = {l0:g} m, {' x '.join(map(str, lat.intervals))} intervals, "
        f"{lat.dummy_layers} dummy layers",
        f"particles  {counts.total:,} (fluid {counts.fluid:,}, wall {counts.wall:,}, "
        f"dummy {counts.dummy:,})",
        f"memory     about {counts.total * BYTES_PER_PARTICLE / 1024**2:,.0f} MiB "
        f"(budget {BYTES_PER_PARTICLE} B per particle)",
        f"time       dt = {case.time.step:g} s, end = {case.time.end:g} s, "
        f"{case.time.steps:,} steps",
    ]
    height = _fluid_height(case)
    u = math.sqrt(2.0 * case.fluid.gravity * height)
    lines.append(
        f"courant    free-fall speed sqrt(2 g h) = {u:.3g} m/s gives u dt / l0 = "
        f"{u * case.time.step / l0:.3g} (limit {case.solver.courant_max:g})"
    )
    lat_obstacles = [lat.box_coords(*lat.snap_box(b.min, b.max)) for b in case.obstacles]
    for i, (lo, hi) in enumerate(lat_obstacles):
        lines.append(f"obstacle   {i}: {_vec(lo)} to {_vec(hi)} m (snapped to the lattice)")
    lines.extend(_motion_lines(case))
    for p in case.probes:
        if p.kind == "pressure":
            where = (
                f"at {_vec(p.position)} m, normal {_vec(p.normal)}, face {p.diameter:g} m, "
                f"radius {p.radius:g} m"
            )
        elif p.kind == "elevation":
            where = f"on the vertical line {_vec(p.position)} m, radius {p.radius:g} m"
        else:
            where = f"on the wall {p.wall}"
        lines.append(f"probe      {p.name}: {p.kind} {where}")
    lines.extend(_lattice_constants(case, particles))
    print("\n".join(lines))
    return 0


def _motion_lines(case: Case) -> list[str]:
    motion = case.motion
    if motion is None:
        return ["motion     none (tank at rest)"]
    lines = []
    for h in motion.harmonics:
        unit = "deg" if h.dof in ("roll", "pitch", "yaw") else "m"
        ramp = f", ramp {h.ramp:g} s" if h.ramp > 0 else ""
        lines.append(
            f"motion     {h.dof}: {h.amplitude:g} {unit} sin({h.omega:g} t + {h.phase:g} deg)"
            f" (period {2 * math.pi / h.omega:.4g} s{ramp})"
        )
    if motion.table is not None:
        t = motion.table.data["t"]
        cols = ", ".join(f"{ours} = {theirs!r}" for ours, theirs in motion.table.columns)
        scale = "".join(f", {n} x {f:g}" for n, f in motion.table.scale)
        lines.append(
            f"motion     table {motion.table.path}: {len(t):,} rows, t = {t[0]:g} to {t[-1]:g} s; "
            f"{cols}{scale}"
        )
    lines.append(f"pivot      {_vec(motion.pivot)} m")
    return lines


def _fluid_height(case: Case) -> float:
    if case.fluid.depth is not None:
        return case.fluid.depth
    return max(b.max[-1] for b in case.fluid.blocks or ())


def _lattice_constants(case: Case, particles: Any) -> list[str]:
    """n0 and lambda read from the core, if the extension is built."""
    try:
        from rsmps import _rsmps  # noqa: F401
    except ImportError:
        return ["n0, lambda  (the extension is not built: run `make dev`)"]
    from rsmps.run import create_simulation

    sim = create_simulation(case, particles)
    l0 = case.spacing
    s = case.solver
    return [
        f"n0         {sim.n0:.6g} (re = {s.re_number_density:g} l0); n0_laplacian "
        f"{sim.n0_laplacian:.6g} (re = {s.re_laplacian:g} l0)",
        f"lambda     {sim.lambda_laplacian:.6g} m^2 = {sim.lambda_laplacian / l0**2:.6g} l0^2",
    ]


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    print(f"rsmps: warning: {message}", file=sys.stderr)


def _one_line(e: BaseException, args: argparse.Namespace) -> str:
    """`e` as one line. A `CaseError` that does not name the command's case file (one the solver
    core raised, naming only the parameter, array or checkpoint key) is prefixed with it, and
    with the run directory of `--restart`."""
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    else:
        text = str(e)
    text = " ".join(text.split())
    case, restart = getattr(args, "case", None), getattr(args, "restart", None)
    if isinstance(e, CaseError) and case is not None and str(case) not in text:
        about = str(case) if restart is None else f"{case} (restart from {restart})"
        text = f"{about}: {text}"
    return text


def _end_progress_line(args: argparse.Namespace) -> None:
    quiet = getattr(args, "quiet", False)
    if args.command in ("run", "study") and not quiet and sys.stderr.isatty():
        print(file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rsmps` command; returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # --help, --version, or a usage error already printed
        return 0 if e.code is None else e.code if isinstance(e.code, int) else 2
    warnings.showwarning = _show_warning
    try:
        with stop_on_signals():
            return int(args.func(args))
    except RunInterrupted as e:
        _end_progress_line(args)
        line = (
            f"rsmps: {_stopped(e)} at t = {e.time:.6g} s (step {e.step}); checkpoint written to "
            f"{e.checkpoint}"
        )
        if args.command == "run":
            again = [a for a in ("--spacing", "--end") if getattr(args, a[2:]) is not None]
            options = "".join(f" {a} {getattr(args, a[2:])}" for a in again)
            options += "".join(f" --set {shlex.quote(item)}" for item in args.set or ())
            line += f"; continue with: rsmps run {args.case}{options} --restart {e.out_dir}"
        print(line, file=sys.stderr)
        return 128 + e.signum
    except KeyboardInterrupt as e:
        _end_progress_line(args)
        print(f"rsmps: {_stopped(e)}", file=sys.stderr)
        return 128 + getattr(e, "signum", signal.SIGINT)
    except (RsmpsError, OSError) as e:
        _end_progress_line(args)
        print(f"rsmps: error: {_one_line(e, args)}", file=sys.stderr)
        if isinstance(e, OutputError) and e.broken:
            # HDF5 still holds the file a write failed in and would try to write it again at
            # exit (and crash): end here, the line said what is kept.
            sys.stderr.flush()
            os._exit(2)
        return 2


def _stopped(e: KeyboardInterrupt) -> str:
    """ "interrupted" (Ctrl-C) or "terminated by SIGTERM" (SIGHUP)."""
    signum = getattr(e, "signum", signal.SIGINT)
    return (
        "interrupted" if signum == signal.SIGINT else f"terminated by {signal.Signals(signum).name}"
    )
