"""The performance benchmark (SPEC §7): `python -m rsmps.bench [B1] [B2] [B3] [options]`.

Benchmarks (default: B1 B2):

- **B1**: cases/dam_break_2d.toml as is (2D Koshizuka & Oka dam break, l0 = 0.146/50), 1,000 steps.
- **B2**: cases/seed/seed_case1_sway.toml at l0 = 10 mm, 200 steps.
- **B3**: cases/seed/seed_case1_sway.toml at its own l0 = 5 mm (the paper's resolution), 20 steps.

For each benchmark the particles and the `Simulation` are built (timed apart, as set-up), a few
warm-up steps are run and not counted, then the measured steps are run with one `advance_to`.
Reported per benchmark: machine (and its vector loops), threads, case, particles by kind, steps,
wall seconds, seconds per step, particle-steps per second, mean PCG iterations per step, time by
phase (from the core's cumulative `stats()["seconds"]`; "other" is wall time outside the core's
timed phases: the end-of-step checks and the bindings), peak memory and set-up time. B2 also
measures the speed-up from one thread to all (`--scaling N`): N steps on each after the measured
ones, alternately, so that both counts see the same minutes of the machine.

Peak memory is the process's peak resident set (`getrusage` `ru_maxrss`), so every benchmark
runs in a fresh subprocess (`python -m rsmps.bench --one B2 ...`); the top-level command only
spawns those and gathers their results. `--json PATH` writes every figure as JSON.

All figures are measurements of one machine at one moment: other load on the machine, its
clock and its memory change them. There is no pass or fail here; nothing asserts on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rsmps._version import __version__
from rsmps.case import load_case
from rsmps.checkpoint import check_case, read_checkpoint, restore
from rsmps.errors import RsmpsError
from rsmps.geometry import build_tank
from rsmps.run import create_simulation

NOTE = (
    "Measurements of this machine at this moment, not properties of the code alone: other load "
    "on the machine, CPU frequency and memory change them. Compare only figures taken together."
)
SCHEMA_VERSION = 1
DEFAULT_BENCHMARKS = ("B1", "B2")
DEFAULT_WARMUP = 5


@dataclass(frozen=True)
class Benchmark:
    """One reference benchmark of SPEC §7."""

    name: str
    case_file: str
    """File name under the cases directory."""
    steps: int
    """Measured steps (after the warm-up)."""
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    """Short-name overrides passed to `load_case`."""
    scaling_steps: int = 0
    """Steps on each of one thread and the benchmark's threads, alternately (see
    `measure_scaling`); 0: not measured."""


BENCHMARKS: dict[str, Benchmark] = {
    b.name: b
    for b in (
        Benchmark(
            "B1",
            "dam_break_2d.toml",
            1000,
            "2D Koshizuka & Oka dam break, column 0.146 x 0.292 m, l0 = 0.146/50",
        ),
        Benchmark(
            "B2",
            "seed/seed_case1_sway.toml",
            200,
            "seed tank 800 x 350 x 500 mm, 50 % fill, closed, l0 = 10 mm",
            {"spacing": 0.01},
            scaling_steps=20,
        ),
        Benchmark(
            "B3",
            "seed/seed_case1_sway.toml",
            20,
            "seed tank 800 x 350 x 500 mm, 50 % fill, closed, l0 = 5 mm (the paper's)",
        ),
    )
}


def default_cases_dir() -> Path:
    """The repository's cases/ (next to python/), else ./cases."""
    repo = Path(__file__).resolve().parents[2] / "cases"
    return repo if repo.is_dir() else Path("cases")


# --------------------------------------------------------------------------------------------
# Machine and software description.
# --------------------------------------------------------------------------------------------


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Processor", "cpu model"):
                    if value.strip():
                        return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _memory_total_bytes() -> int | None:
    try:
        with open("/proc/meminfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def machine_info() -> dict[str, Any]:
    """CPU model, core counts, memory, load average now, and the vector loops the solver runs."""
    from rsmps._rsmps import vector_loops

    try:
        load: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu_model": _cpu_model(),
        "logical_cpus": os.cpu_count(),
        "usable_cpus": _usable_cpus(),
        "memory_bytes": _memory_total_bytes(),
        "load_average": load,
        "platform": platform.platform(),
        "vector_loops": vector_loops(),
    }


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def software_info() -> dict[str, Any]:
    return {
        "rsmps": __version__,
        "git": _git_commit(),
        "python": platform.python_version(),
    }


# --------------------------------------------------------------------------------------------
# Measuring one benchmark (in this process).
# --------------------------------------------------------------------------------------------


def _current_rss_bytes() -> int | None:
    """Resident set size now (Linux /proc/self/statm), bytes."""
    try:
        with open("/proc/self/statm", encoding="utf-8") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _peak_rss_bytes() -> int:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024  # Linux: KiB


LARGE_TRIAD_ELEMENTS = 1 << 25
"""Elements per array of the large triad: 3 x 256 MiB, well beyond the caches."""


def measure_bandwidth(sim: Any, threads: int | None) -> dict[str, Any]:
    """The pressure matrix product's rate against the STREAM triad, measured now in this process.

    Two triads: one over the same bytes as one product (the same level of the memory hierarchy)
    and one over 3 x 256 MiB (main memory). Bytes counted as STREAM does (module docs of
    `rust/rsmps/src/bandwidth.rs`).
    """
    from rsmps._rsmps import stream_triad

    mv_bytes, mv_s = sim.matvec_rate(20)
    same_bytes, same_s = stream_triad(max(1, int(mv_bytes / 24)), 20, threads)
    big_bytes, big_s = stream_triad(LARGE_TRIAD_ELEMENTS, 5, threads)
    mv, same, big = mv_bytes / mv_s / 1e9, same_bytes / same_s / 1e9, big_bytes / big_s / 1e9
    return {
        "matvec_bytes": mv_bytes,
        "matvec_seconds": mv_s,
        "matvec_gb_per_s": mv,
        "triad_same_size_gb_per_s": same,
        "triad_large_gb_per_s": big,
        "matvec_fraction_of_triad_same_size": mv / same,
        "matvec_fraction_of_triad_large": mv / big,
    }


COMPUTE_TASKS, COMPUTE_LENGTH = 64, 300_000
"""The compute-bound reference of the thread scaling: chains and multiply-adds per chain (about
20 ms on one core)."""


def machine_scaling(threads: int, rounds: int = 3) -> dict[str, float]:
    """What the machine itself gives from one thread to `threads` in these minutes: the
    compute-bound reference (cores alone) and the STREAM triad over 3 x 256 MiB (main memory),
    each measured alternately on both counts, best of `rounds`."""
    from rsmps._rsmps import compute_seconds, stream_triad

    best: dict[str, dict[int, float]] = {"compute": {}, "triad": {}}
    for _ in range(rounds):
        for t in (1, threads):
            c = compute_seconds(COMPUTE_TASKS, COMPUTE_LENGTH, 1, t)
            _, s = stream_triad(LARGE_TRIAD_ELEMENTS, 1, t)
            best["compute"][t] = min(c, best["compute"].get(t, c))
            best["triad"][t] = min(s, best["triad"].get(t, s))
    return {k: v[1] / v[threads] for k, v in best.items()}


def measure_scaling(sim: Any, steps: int) -> dict[str, Any] | None:
    """Speed-up from one thread to the simulation's threads: `steps` steps on each, alternately
    one on one thread and one on all (`Simulation.set_threads`), each timed by itself. Two runs
    one after the other would compare different minutes of a machine whose speed drifts (by
    10-40 % from hour to hour on a shared host); alternating steps sees the same minutes. With
    it, what the machine gives in the same minutes (`machine_scaling`). None when the
    simulation runs on one thread."""
    threads = int(sim.threads)
    if threads < 2 or steps < 1:
        return None
    wall = {1: 0.0, threads: 0.0}
    phase: dict[int, dict[str, float]] = {1: {}, threads: {}}
    try:
        for k in range(2 * steps):
            t = 1 if k % 2 == 0 else threads
            sim.set_threads(t)
            before = sim.stats()["seconds"]
            w0 = time.perf_counter()
            sim.step()
            wall[t] += time.perf_counter() - w0
            for name, sec in sim.stats()["seconds"].items():
                phase[t][name] = phase[t].get(name, 0.0) + sec - before.get(name, 0.0)
    finally:
        sim.set_threads(threads)
    return {
        "threads": threads,
        "steps_each": steps,
        "machine_speedup": machine_scaling(threads),
        "seconds_per_step": {"1": wall[1] / steps, str(threads): wall[threads] / steps},
        "speedup": wall[1] / wall[threads],
        "phase_speedup": {
            name: sec / phase[threads][name]
            for name, sec in phase[1].items()
            if phase[threads].get(name, 0.0) > 0.0 and sec > 0.0
        },
    }


def measure(
    bench: Benchmark,
    *,
    steps: int | None = None,
    warmup: int = DEFAULT_WARMUP,
    threads: int | None = None,
    cases_dir: Path | None = None,
    start: Path | None = None,
    scaling_steps: int | None = None,
) -> dict[str, Any]:
    """Run `bench` in this process and return its figures (the JSON record of one benchmark).

    `start`: a run directory of the benchmark's case (`rsmps run CASE --spacing ... --out DIR`)
    whose checkpoint the steps start from, to measure a developed flow instead of the tank at
    rest. Peak memory is the process's: call this once per process for a per-case figure.
    `scaling_steps`: steps of the thread-scaling measurement after the measured ones
    (`measure_scaling`; default: the benchmark's).
    """
    n_steps = bench.steps if steps is None else steps
    if n_steps < 1:
        raise ValueError(f"steps = {n_steps}: must be >= 1")
    if warmup < 0:
        raise ValueError(f"warmup = {warmup}: must be >= 0")
    path = (cases_dir or default_cases_dir()) / bench.case_file
    rss_before = _current_rss_bytes()

    t0 = time.perf_counter()
    case = load_case(path, **bench.overrides)
    ckpt = None
    if start is not None:
        ckpt = read_checkpoint(start)
        check_case(case, ckpt)
    t1 = time.perf_counter()
    particles = build_tank(case)
    t2 = time.perf_counter()
    sim = create_simulation(case, particles, threads=threads)
    if ckpt is not None:
        restore(sim, case, ckpt)
    t3 = time.perf_counter()
    counts = particles.counts()
    n = counts.total

    for _ in range(warmup):
        sim.step()
    before = sim.stats()
    steps_before = int(sim.step_count)
    target = float(sim.time) + n_steps * case.time.step
    w0 = time.perf_counter()
    sim.advance_to(target)
    wall = time.perf_counter() - w0
    after = sim.stats()
    done = int(sim.step_count) - steps_before
    if done < 1:
        raise RuntimeError(f"advance_to({target!r}) ran no step (time {sim.time!r})")
    sim.take_probe_samples()  # the buffer a run would drain; not timed
    last = sim.last_step_stats()

    per_step = wall / done
    phase_seconds = {
        k: float(after["seconds"][k]) - float(before["seconds"].get(k, 0.0))
        for k in after["seconds"]
    }
    phase_seconds["other"] = max(0.0, wall - sum(phase_seconds.values()))
    phases = {
        k: {
            "seconds": s,
            "seconds_per_step": s / done,
            "percent": 100.0 * s / wall if wall > 0 else 0.0,
        }
        for k, s in phase_seconds.items()
    }
    pcg = int(after["pcg_iterations"]) - int(before["pcg_iterations"])
    peak = _peak_rss_bytes()  # before the bandwidth arrays below are allocated
    scaling = measure_scaling(sim, bench.scaling_steps if scaling_steps is None else scaling_steps)
    bandwidth = measure_bandwidth(sim, threads)
    return {
        "benchmark": bench.name,
        "description": bench.description,
        "case": {
            "file": str(path),
            "name": case.name,
            "dimension": case.dimension,
            "spacing_m": case.spacing,
            "time_step_s": case.time.step,
            "overrides": dict(bench.overrides),
            "preconditioner": case.solver.preconditioner,
            "pcg_tolerance": case.solver.pcg_tolerance,
        },
        "start": {
            "checkpoint": str(start) if start else None,
            "time_s": ckpt.time if ckpt else 0.0,
        },
        "threads": int(after.get("threads", 0)) or None,
        "particles": {
            "total": n,
            "fluid": counts.fluid,
            "wall": counts.wall,
            "dummy": counts.dummy,
        },
        "warmup_steps": warmup,
        "steps": done,
        "simulated_time_s": done * case.time.step,
        "wall_seconds": wall,
        "seconds_per_step": per_step,
        "particle_steps_per_second": n * done / wall if wall > 0 else None,
        "wall_seconds_per_simulated_second": wall / (done * case.time.step),
        "pcg_iterations_per_step": pcg / done,
        "last_step": {
            "unknowns": int(last["unknowns"]),
            "matrix_entries": int(last["matrix_entries"]),
            "neighbor_pairs": int(last["neighbor_pairs"]),
        },
        "phases": phases,
        "memory": {
            "peak_rss_bytes": peak,
            "peak_rss_bytes_per_particle": peak / n,
            "rss_before_setup_bytes": rss_before,
            "peak_above_start_bytes_per_particle": (
                (peak - rss_before) / n if rss_before is not None else None
            ),
            "note": "process peak resident set (getrusage ru_maxrss) of a process running only "
            "this benchmark; it includes the interpreter and numpy",
        },
        "bandwidth": bandwidth,
        "scaling": scaling,
        "setup_seconds": {
            "load_case": t1 - t0,
            "build_particles": t2 - t1,
            "create_simulation": t3 - t2,
            "total": t3 - t0,
        },
    }


# --------------------------------------------------------------------------------------------
# Report.
# --------------------------------------------------------------------------------------------


def _bytes(b: float) -> str:
    for unit, scale in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if abs(b) >= scale:
            return f"{b / scale:.2f} {unit}"
    return f"{b:.0f} B"


def _seconds(s: float) -> str:
    if s >= 1.0:
        return f"{s:.3f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.3f} ms"
    return f"{s * 1e6:.1f} us"


def _display_path(path: str) -> str:
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def format_block(r: dict[str, Any], machine: dict[str, Any]) -> str:
    """The human-readable block of one benchmark."""
    p = r["particles"]
    c = r["case"]
    ls = r["last_step"]
    m = r["memory"]
    s = r["setup_seconds"]
    load = machine.get("load_average")
    load_text = f", load average {load[0]:.2f} (1 min) at start" if load else ""
    mem_total = machine.get("memory_bytes")
    mem_text = f", {_bytes(mem_total)} RAM" if mem_total else ""
    override = ", ".join(f"{k} = {v}" for k, v in c["overrides"].items())
    lines = [
        f"== {r['benchmark']}: {r['description']}",
        f"   ({NOTE})",
        f"  machine      {machine['cpu_model']}, {machine['logical_cpus']} logical CPUs "
        f"({machine['usable_cpus']} usable){mem_text}{load_text}; "
        f"{machine['vector_loops']} vector loops",
        f"  threads      {r['threads']}",
        f"  case         {_display_path(c['file'])}"
        + (f" with {override}" if override else "")
        + f" (l0 = {c['spacing_m'] * 1e3:g} mm, dt = {c['time_step_s']:g} s, "
        f"{c['preconditioner']} PCG to {c['pcg_tolerance']:g})",
        "  start        "
        + (
            f"checkpoint of {_display_path(r['start']['checkpoint'])} at t = "
            f"{r['start']['time_s']:g} s"
            if r["start"]["checkpoint"]
            else "the tank at rest (t = 0)"
        ),
        f"  particles    {p['total']:,} (fluid {p['fluid']:,}, wall {p['wall']:,}, "
        f"dummy {p['dummy']:,})",
        f"  steps        {r['steps']:,} measured, after {r['warmup_steps']} warm-up step"
        f"{'' if r['warmup_steps'] == 1 else 's'} "
        f"({r['simulated_time_s']:g} s simulated)",
        f"  wall         {r['wall_seconds']:.3f} s "
        f"({r['wall_seconds_per_simulated_second']:.4g} wall s per simulated s)",
        f"  per step     {_seconds(r['seconds_per_step'])}",
        f"  throughput   {r['particle_steps_per_second']:.4g} particle-steps/s",
        f"  PCG          {r['pcg_iterations_per_step']:.2f} iterations per step (mean)",
        f"  last step    {ls['unknowns']:,} unknowns, {ls['matrix_entries']:,} matrix entries "
        f"({ls['matrix_entries'] / max(ls['unknowns'], 1):.1f} per row), "
        f"{ls['neighbor_pairs']:,} neighbour-list entries",
        "  phases       per step       % of step",
    ]
    for name, ph in r["phases"].items():
        lines.append(f"    {name:<12} {_seconds(ph['seconds_per_step']):>11}  {ph['percent']:7.1f}")
    above = m["peak_above_start_bytes_per_particle"]
    above_text = (
        f"; {above:,.0f} B per particle above the {_bytes(m['rss_before_setup_bytes'])} "
        "resident before set-up"
        if above is not None
        else ""
    )
    bw = r.get("bandwidth")
    if bw:
        lines.append(
            f"  bandwidth    PCG matrix product {bw['matvec_gb_per_s']:.1f} GB/s "
            f"({bw['matvec_bytes'] / 1e6:.1f} MB in {_seconds(bw['matvec_seconds'])}); "
            f"STREAM triad {bw['triad_same_size_gb_per_s']:.1f} GB/s over the same bytes "
            f"({100 * bw['matvec_fraction_of_triad_same_size']:.0f} %), "
            f"{bw['triad_large_gb_per_s']:.1f} GB/s over 768 MiB "
            f"({100 * bw['matvec_fraction_of_triad_large']:.0f} %)"
        )
    sc = r.get("scaling")
    if sc:
        t = sc["threads"]
        by_phase = ", ".join(
            f"{k} {v:.2f}x" for k, v in sc["phase_speedup"].items() if k != "probes"
        )
        lines.append(
            f"  scaling      1 -> {t} threads {sc['speedup']:.2f}x "
            f"({_seconds(sc['seconds_per_step']['1'])} / "
            f"{_seconds(sc['seconds_per_step'][str(t)])} per step, {sc['steps_each']} steps "
            f"each, alternately); by phase: {by_phase}; the machine in the same minutes: "
            f"compute-bound reference {sc['machine_speedup']['compute']:.2f}x, "
            f"triad over 768 MiB {sc['machine_speedup']['triad']:.2f}x"
        )
    lines += [
        f"  peak memory  {_bytes(m['peak_rss_bytes'])} (process peak RSS), "
        f"{m['peak_rss_bytes_per_particle']:,.0f} B per particle{above_text}",
        f"  set-up       {_seconds(s['total'])}: build particles {_seconds(s['build_particles'])}, "
        f"create Simulation {_seconds(s['create_simulation'])}, "
        f"load case {_seconds(s['load_case'])}",
    ]
    return "\n".join(lines)


def _document(results: list[dict[str, Any]], machine: dict[str, Any]) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "note": NOTE,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine,
        "software": software_info(),
        "benchmarks": results,
    }


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


# --------------------------------------------------------------------------------------------
# Command line.
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m rsmps.bench",
        description="rsmps performance benchmarks (SPEC §7). " + NOTE,
    )
    p.add_argument(
        "benchmarks",
        nargs="*",
        metavar="B",
        help=f"benchmarks to run: {', '.join(BENCHMARKS)} "
        f"(default: {' '.join(DEFAULT_BENCHMARKS)})",
    )
    p.add_argument("--steps", type=int, help="measured steps (default: per benchmark)")
    p.add_argument(
        "--warmup",
        type=int,
        default=DEFAULT_WARMUP,
        help=f"warm-up steps, not counted (default {DEFAULT_WARMUP})",
    )
    p.add_argument("--threads", type=int, help="rayon threads (default: all usable CPUs)")
    p.add_argument(
        "--scaling",
        type=int,
        metavar="N",
        help="steps on each of 1 and --threads threads, alternately, for the speed-up "
        "(default: 20 for B2, else 0: not measured)",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write all figures as JSON")
    p.add_argument(
        "--cases", type=Path, metavar="DIR", help=f"cases directory (default {default_cases_dir()})"
    )
    p.add_argument(
        "--from",
        dest="start",
        type=Path,
        metavar="RUN_DIR",
        help="start from the checkpoint of this run of the benchmark's case (a developed flow) "
        "instead of the tank at rest; e.g. `rsmps run cases/seed/seed_case1_sway.toml --spacing "
        "0.01 --end 2 --out runs/b2-flow`, then `--from runs/b2-flow B2`",
    )
    p.add_argument(
        "--one",
        metavar="B",
        help="run one benchmark in this process (what the top-level command spawns per benchmark)",
    )
    return p


def _child_args(args: argparse.Namespace, name: str, json_path: Path) -> list[str]:
    cmd = [sys.executable, "-m", "rsmps.bench", "--one", name, "--json", str(json_path)]
    cmd += ["--warmup", str(args.warmup)]
    if args.steps is not None:
        cmd += ["--steps", str(args.steps)]
    if args.threads is not None:
        cmd += ["--threads", str(args.threads)]
    if args.cases is not None:
        cmd += ["--cases", str(args.cases)]
    if args.start is not None:
        cmd += ["--from", str(args.start)]
    if args.scaling is not None:
        cmd += ["--scaling", str(args.scaling)]
    return cmd


def _run_one(args: argparse.Namespace) -> int:
    machine = machine_info()
    try:
        result = measure(
            BENCHMARKS[args.one],
            steps=args.steps,
            warmup=args.warmup,
            threads=args.threads,
            cases_dir=args.cases,
            start=args.start,
            scaling_steps=args.scaling,
        )
    except (RsmpsError, RuntimeError, OSError) as e:  # incl. the extension's SolverError
        print(f"rsmps.bench {args.one}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(format_block(result, machine), flush=True)
    if args.json is not None:
        _write_json(args.json, _document([result], machine))
    return 0


def _run_all(args: argparse.Namespace, names: list[str]) -> int:
    machine = machine_info()
    print(
        f"rsmps {__version__} benchmarks {' '.join(names)}, each in a fresh process\n", flush=True
    )
    results: list[dict[str, Any]] = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="rsmps-bench-") as tmp:
        for i, name in enumerate(names):
            if i:
                print(flush=True)
            part = Path(tmp) / f"{name}.json"
            rc = subprocess.run(_child_args(args, name, part), check=False).returncode
            if rc != 0 or not part.exists():
                print(f"{name}: failed (exit code {rc})", file=sys.stderr, flush=True)
                failed.append(name)
                continue
            results += json.loads(part.read_text(encoding="utf-8"))["benchmarks"]
    if len(results) > 1:
        print("\nsummary (this machine, this moment):")
        for r in results:
            print(
                f"  {r['benchmark']}  {r['particles']['total']:>9,} particles  "
                f"{_seconds(r['seconds_per_step']):>11}/step  "
                f"{r['particle_steps_per_second']:.3g} particle-steps/s  "
                f"PCG {r['pcg_iterations_per_step']:.1f} it/step  "
                f"{r['memory']['peak_rss_bytes_per_particle']:,.0f} B/particle"
                + (
                    f"  1 -> {r['scaling']['threads']} threads {r['scaling']['speedup']:.2f}x"
                    if r.get("scaling")
                    else ""
                )
            )
    if args.json is not None:
        _write_json(args.json, _document(results, machine))
        print(f"\nJSON: {args.json}")
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps {args.steps}: must be >= 1")
    if args.warmup < 0:
        parser.error(f"--warmup {args.warmup}: must be >= 0")
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads {args.threads}: must be >= 1")
    if args.scaling is not None and args.scaling < 0:
        parser.error(f"--scaling {args.scaling}: must be >= 0")
    if args.one is not None:
        if args.benchmarks:
            parser.error("--one runs a single benchmark: give no other benchmark names")
        if args.one not in BENCHMARKS:
            parser.error(f"unknown benchmark {args.one!r}; choose from {', '.join(BENCHMARKS)}")
        return _run_one(args)
    names = list(dict.fromkeys(args.benchmarks)) or list(DEFAULT_BENCHMARKS)
    unknown = [b for b in names if b not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}")
    return _run_all(args, names)


if __name__ == "__main__":
    sys.exit(main())
