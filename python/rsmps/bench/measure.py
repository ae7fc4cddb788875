"""Measuring one benchmark in this process: set-up, warm-up, the measured steps, their phases,
peak memory, the pressure matrix product against the STREAM triad, and the speed-up from one
thread to all beside the machine's own in the same minutes."""

from __future__ import annotations

import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

from rsmps.bench.cases import DEFAULT_WARMUP, Benchmark, default_cases_dir
from rsmps.case import load_case
from rsmps.checkpoint import check_case, read_checkpoint
from rsmps.geometry import build_tank
from rsmps.run import create_simulation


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
    from rsmps._rsmps import matvec_rate, stream_triad

    mv_bytes, mv_s = matvec_rate(sim, 20)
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
        sim.restore(ckpt.core)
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
