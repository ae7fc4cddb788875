"""The benchmark entry point on a tiny run: the JSON it writes has every figure, with sane values.

No assertion on how fast anything is: timings depend on the machine and its load.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT
from rsmps.case import load_case
from rsmps.geometry import count_particles

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")


PHASES = {
    "neighbors",
    "explicit",
    "collision",
    "surface",
    "assembly",
    "precondition",
    "solve",
    "correction",
    "probes",
    "other",
}


def _positive(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def test_bench_b1_tiny(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "rsmps.bench", "B1", "--steps", "3", "--warmup", "1"]
        + ["--scaling", "2", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,  # the cases directory must not depend on the working directory
    )
    assert proc.returncode == 0, proc.stderr
    assert "this machine at this moment" in proc.stdout
    assert "B1" in proc.stdout

    doc = json.loads(out.read_text(encoding="utf-8"))
    assert "this machine at this moment" in doc["note"]
    machine = doc["machine"]
    assert machine["cpu_model"]
    assert machine["logical_cpus"] >= 1 and machine["usable_cpus"] >= 1
    assert machine["vector_loops"] in ("avx2", "scalar")
    assert len(doc["benchmarks"]) == 1

    r = doc["benchmarks"][0]
    assert r["benchmark"] == "B1"
    assert r["steps"] == 3 and r["warmup_steps"] == 1
    assert r["threads"] >= 1

    expected = count_particles(load_case(ROOT / "cases" / "dam_break_2d.toml"))
    assert r["particles"] == {
        "total": expected.total,
        "fluid": expected.fluid,
        "wall": expected.wall,
        "dummy": expected.dummy,
    }
    assert r["case"]["spacing_m"] == pytest.approx(0.146 / 50)

    for key in ("wall_seconds", "seconds_per_step", "particle_steps_per_second"):
        assert _positive(r[key]), (key, r[key])
    assert r["seconds_per_step"] == pytest.approx(r["wall_seconds"] / 3)
    assert r["particle_steps_per_second"] == pytest.approx(expected.total * 3 / r["wall_seconds"])
    assert r["pcg_iterations_per_step"] >= 1
    ls = r["last_step"]
    assert 0 < ls["unknowns"] <= expected.fluid + expected.wall
    # a row holds its diagonal and its unknown neighbours, all of them on the neighbour lists
    assert ls["unknowns"] < ls["matrix_entries"] <= ls["unknowns"] + ls["neighbor_pairs"]

    assert set(r["phases"]) == PHASES
    for name, ph in r["phases"].items():
        assert ph["seconds"] >= 0 and ph["percent"] >= 0, name
    assert _positive(r["phases"]["solve"]["seconds"])
    total = sum(ph["seconds"] for ph in r["phases"].values())
    assert total == pytest.approx(r["wall_seconds"], rel=0.05)

    sc = r["scaling"]
    if r["threads"] == 1:
        assert sc is None
    else:  # two steps on each of one thread and all, the phases timed on both
        assert sc["threads"] == r["threads"] and sc["steps_each"] == 2
        assert set(sc["seconds_per_step"]) == {"1", str(r["threads"])}
        one, many = sc["seconds_per_step"].values()
        assert _positive(one) and _positive(many)
        assert sc["speedup"] == pytest.approx(one / many)
        assert _positive(sc["phase_speedup"]["solve"])
        assert set(sc["machine_speedup"]) == {"compute", "triad"}
        assert all(_positive(v) for v in sc["machine_speedup"].values())
        assert "1 -> " in proc.stdout
    mem = r["memory"]
    assert _positive(mem["peak_rss_bytes"])
    assert mem["peak_rss_bytes_per_particle"] == pytest.approx(
        mem["peak_rss_bytes"] / expected.total
    )

    setup = r["setup_seconds"]
    assert _positive(setup["build_particles"]) and _positive(setup["create_simulation"])
    assert setup["total"] >= setup["build_particles"] + setup["create_simulation"]


def test_bench_rejects_unknown_benchmark() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rsmps.bench", "B9"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert "B9" in proc.stderr


def test_bench_starts_from_a_run_checkpoint(tmp_path: Path) -> None:
    """`--from RUN_DIR` measures the steps after the run's checkpoint, not from rest; a run of
    another case is refused with the case key that differs."""
    case = ROOT / "cases" / "dam_break_2d.toml"
    run_dir = tmp_path / "run"
    subprocess.run(
        [sys.executable, "-m", "rsmps", "run", str(case), "--end", "0.02", "--out", str(run_dir)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    out = tmp_path / "bench.json"
    cmd = [sys.executable, "-m", "rsmps.bench", "B1", "--steps", "2", "--warmup", "0"]
    proc = subprocess.run(
        cmd + ["--from", str(run_dir), "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text(encoding="utf-8"))["benchmarks"][0]
    assert r["start"]["checkpoint"] == str(run_dir)
    assert r["start"]["time_s"] == pytest.approx(0.02, abs=1e-3)
    assert "start        checkpoint of" in proc.stdout

    other = tmp_path / "other"
    subprocess.run(
        [sys.executable, "-m", "rsmps", "run", str(case), "--end", "0.002", "--spacing", "0.004"]
        + ["--out", str(other)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    proc = subprocess.run(cmd + ["--from", str(other)], capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "spacing" in proc.stderr
