"""The command line of the benchmarks: the top-level command spawns one process per benchmark
(`--one B`), which measures it and writes its figures; the top level gathers and summarises."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rsmps._version import __version__
from rsmps.bench.cases import BENCHMARKS, DEFAULT_BENCHMARKS, DEFAULT_WARMUP, default_cases_dir
from rsmps.bench.machine import machine_info
from rsmps.bench.measure import measure
from rsmps.bench.report import NOTE, format_block, format_summary, write_document
from rsmps.errors import RsmpsError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m rsmps.bench",
        description="rsmps performance benchmarks. " + NOTE,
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
    except (RsmpsError, RuntimeError, OSError) as e:  # RuntimeError: solver threads not started
        print(f"rsmps.bench {args.one}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(format_block(result, machine), flush=True)
    if args.json is not None:
        write_document(args.json, [result], machine)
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
        print("\n" + format_summary(results))
    if args.json is not None:
        write_document(args.json, results, machine)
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
