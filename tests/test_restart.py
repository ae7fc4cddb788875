"""Checkpoint and restart: a run stopped half-way (by its end time, Ctrl-C or `kill -9`)
and continued with `--restart` is bitwise the run that went straight through; numerical trouble
stops with one line and exit 2 and keeps the last checkpoint. The runs inside pytest use one
thread, the command-line runs all cores: the comparisons also span thread counts."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import rsmps
from conftest import CASE_2D, CASE_3D, cli_env, rsmps_cli, wait_for
from rsmps.checkpoint import read_checkpoint
from rsmps.snapshots import FILE_NAME, read_snapshot, snapshot_times

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

OUTPUT = "\n[output]\nsnapshot_interval = 0.05\ncheckpoint_interval = 0.05\n"
STATIC_2D = CASE_2D.replace("end = 0.5", "end = 0.3") + OUTPUT
MOVING_3D = (
    CASE_3D.replace("end = 0.1", "end = 0.12")
    + '\n[[probes]]\nname = "P1"\nkind = "pressure"\nposition = [-0.1, 0.0, 0.02]\n'
    + '\n[[probes]]\nname = "W1"\nkind = "elevation"\nposition = [0.08, 0.0]\n'
    + '\n[[probes]]\nname = "F1"\nkind = "force"\nwall = "x+"\n'
    + "\n[motion]\nsway = { amplitude = 0.01, period = 0.5 }\n"
    + "surge = { amplitude = 0.005, period = 0.4, phase = 30.0 }\n"
    + OUTPUT.replace("0.05", "0.03")
)
"""A 3D tank swaying along x and y; the split (0.065 s) is off the chunk grid, past a re-sort."""


def assert_same_run(a: Path, b: Path) -> None:
    """Every probe array, the per-step PCG record, probes.csv, the snapshots and the final
    state (the core state of the last checkpoint) are bitwise equal."""
    with h5py.File(a / "results.h5", "r") as fa, h5py.File(b / "results.h5", "r") as fb:
        assert fb["run"].attrs["status"] == "completed"
        assert list(fa["probes"]) == list(fb["probes"])
        for name in fa["probes"]:
            for k in ("time", "value", "validity"):
                x, y = fa[f"probes/{name}/{k}"][()], fb[f"probes/{name}/{k}"][()]
                assert len(x) > 10 and np.array_equal(x, y), f"{name}/{k}"
        for k in ("pcg_iterations", "pcg_residual"):
            x, y = fa[f"run/{k}"][()], fb[f"run/{k}"][()]
            assert len(x) == fa["run"].attrs["steps"] and np.array_equal(x, y), k
        assert fa["run"].attrs["steps"] == fb["run"].attrs["steps"]
    assert (a / "probes.csv").read_bytes() == (b / "probes.csv").read_bytes()
    if (a / FILE_NAME).exists():
        ta, tb = snapshot_times(a / FILE_NAME), snapshot_times(b / FILE_NAME)
        assert len(ta) >= 2 and np.array_equal(ta, tb)
        for k in range(len(ta)):
            sa, sb = read_snapshot(a / FILE_NAME, k), read_snapshot(b / FILE_NAME, k)
            assert np.array_equal(sa.positions, sb.positions)
            assert np.array_equal(sa.pressure, sb.pressure)
    ca, cb = read_checkpoint(a), read_checkpoint(b)
    assert ca.step == cb.step and ca.time == cb.time
    assert set(ca.core) == set(cb.core)
    for k in ca.core:
        assert np.array_equal(ca.core[k], cb.core[k]), k


@pytest.mark.parametrize(
    ("text", "half"), [(STATIC_2D, 0.155), (MOVING_3D, 0.065)], ids=["static-2d", "moving-3d"]
)
def test_restart_is_bitwise_the_straight_run(write_case, tmp_path, text, half):
    case = rsmps.load_case(write_case(text))
    straight = rsmps.run(case, tmp_path / "straight", progress=False, threads=1)
    first = rsmps.run(
        rsmps.load_case(case.path, end=half), tmp_path / "split", progress=False, threads=1
    )
    assert first.steps < straight.steps
    with h5py.File(first.results, "r") as f:
        n_half = len(f["probes/P1/time"])
    resumed = rsmps.run(case, tmp_path / "split", progress=False, restart=True, threads=1)
    assert resumed.steps == straight.steps
    with h5py.File(resumed.results, "r") as f:
        assert f["run"].attrs["restarts"].tolist() == [pytest.approx(half, abs=1e-3)]
        assert len(f["probes/P1/time"]) > n_half
    assert_same_run(tmp_path / "straight", tmp_path / "split")


def test_restart_rejects_another_case(write_case, tmp_path):
    path = write_case(STATIC_2D)
    out = tmp_path / "run"
    with pytest.raises(rsmps.RsmpsError, match="no checkpoint.h5"):
        rsmps.run(rsmps.load_case(path), out, progress=False, restart=True, threads=1)
    rsmps.run(rsmps.load_case(path, end=0.02), out, progress=False, threads=1)
    before = (out / "probes.csv").read_bytes()
    with pytest.raises(rsmps.CaseError, match=r"particles\.spacing = 0\.02 \(checkpoint: 0\.01\)"):
        rsmps.run(rsmps.load_case(path, spacing=0.02), out, progress=False, restart=True, threads=1)
    bad = write_case(
        STATIC_2D.replace("position = [-0.2, 0.05]", "position = [-0.2, 0.06]"), name="bad.toml"
    )
    with pytest.raises(rsmps.CaseError, match=r"probes\[0\]\.position"):
        rsmps.run(rsmps.load_case(bad), out, progress=False, restart=True, threads=1)
    with pytest.raises(rsmps.CaseError, match="lies before the checkpoint"):
        rsmps.run(rsmps.load_case(path, end=0.01), out, progress=False, restart=True, threads=1)
    assert (out / "probes.csv").read_bytes() == before, "a rejected restart writes nothing"


def test_restart_reads_the_checkpoints_of_format_1(write_case, tmp_path):
    """A checkpoint file of format 1 restores, and its run completes, whether its core state is
    of format 2 (the layout of a format-2 file) or of format 1, which has no `solution` (the warm
    start of the next pressure solve; the stored pressure starts it instead). A core state of
    format 2 needs the key; a file of a format above this rsmps's is refused."""
    from rsmps._rsmps import CHECKPOINT_FORMAT

    path = write_case(STATIC_2D)
    out = tmp_path / "run"
    first = rsmps.run(rsmps.load_case(path, end=0.1), out, progress=False, threads=1)
    ckpt = out / "checkpoint.h5"
    with h5py.File(ckpt, "r") as f:
        assert f.attrs["format"] == f["core/format"][()] == CHECKPOINT_FORMAT == 2
        solution, pressure = f["core/solution"][()], f["core/pressure"][()]
    assert (solution < 0).any() and not np.array_equal(solution, pressure)
    written = ckpt.read_bytes()

    def restart() -> rsmps.Result:
        case = rsmps.load_case(path, end=0.15)
        return rsmps.run(case, out, progress=False, restart=True, threads=1)

    with h5py.File(ckpt, "r+") as f:
        f.attrs["format"] = CHECKPOINT_FORMAT + 1
    with pytest.raises(rsmps.RsmpsError, match="checkpoint format 3, this rsmps reads 1 to 2"):
        restart()
    with h5py.File(ckpt, "r+") as f:
        f.attrs["format"] = 1
    result = restart()
    assert result.status == "completed" and result.steps > first.steps
    ckpt.write_bytes(written)
    with h5py.File(ckpt, "r+") as f:
        f.attrs["format"] = 1
        del f["core/solution"]
    with pytest.raises(rsmps.CaseError, match='missing key "solution"'):
        restart()
    with h5py.File(ckpt, "r+") as f:
        del f["core/format"]
        f["core/format"] = 1
    result = restart()
    assert result.status == "completed" and result.steps > first.steps


LONG_2D = CASE_2D.replace("end = 0.5", "end = 1.5") + "\n[output]\ncheckpoint_interval = 0.1\n"
"""About 3000 steps: long enough to be stopped mid-run."""


@pytest.fixture(scope="module")
def long_straight(tmp_path_factory):
    d = tmp_path_factory.mktemp("long")
    (d / "case.toml").write_text(LONG_2D, encoding="utf-8")
    rsmps.run(rsmps.load_case(d / "case.toml"), d / "straight", progress=False, threads=1)
    return d / "case.toml", d / "straight"


def csv_rows(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0


def restart_and_compare(case: Path, out: Path, straight: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "rsmps", "run", str(case), "--restart", str(out)],
        capture_output=True,
        text=True,
        env=cli_env(),
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "rsmps: completed: 3000 steps" in r.stderr
    assert_same_run(straight, out)


# The interrupted runs aim at a far end time, so that a loaded machine cannot let them finish
# before the signal; the restart then ends at the case's own end (time.end may change).
FAR_END = "60"


def test_ctrl_c_checkpoints_and_restart_completes_the_run(long_straight, tmp_path):
    case, straight = long_straight
    out = tmp_path / "run"
    proc = rsmps_cli("run", str(case), "--out", str(out), "--end", FAR_END)
    wait_for(lambda: csv_rows(out / "probes.csv") > 50, proc, "the first probe rows")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    m = re.fullmatch(
        r"rsmps: interrupted at t = ([0-9.]+) s \(step (\d+)\); checkpoint written to (\S+); "
        r"continue with: rsmps run (\S+) --end 60\.0 --restart (\S+)",
        last,
    )
    assert m, last
    assert Path(m[3]) == out / "checkpoint.h5" and Path(m[4]) == case and Path(m[5]) == out
    assert "Traceback" not in err
    ckpt = read_checkpoint(out)
    assert ckpt.step == int(m[2]) and 0 < ckpt.step < 3000, "interrupted after the case's end"
    assert ckpt.time == pytest.approx(float(m[1]), rel=1e-5)
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "interrupted"
        assert len(f["run/pcg_iterations"]) == ckpt.step == f["run"].attrs["steps"]
        t = f["probes/P1/time"][()]
        assert t[-1] == pytest.approx(ckpt.time)
    restart_and_compare(case, out, straight)


def test_kill_9_leaves_readable_files_and_restart_from_the_last_checkpoint(long_straight, tmp_path):
    case, straight = long_straight
    out = tmp_path / "run"
    proc = rsmps_cli("run", str(case), "--out", str(out), "--end", FAR_END)
    wait_for(lambda: (out / "checkpoint.h5").exists(), proc, "the first checkpoint")
    wait_for(lambda: csv_rows(out / "probes.csv") > 300, proc, "probe rows past it")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    ckpt = read_checkpoint(out)
    assert 0 < ckpt.step < 3000, "killed after the case's end"
    assert ckpt.time == pytest.approx(round(ckpt.time, 1))
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "running"
        n = len(f["probes/P1/time"])
        assert n >= ckpt.results["probe_rows"]
        assert np.all(np.isfinite(f["probes/P1/value"][:n]))
    restart_and_compare(case, out, straight)


def test_solver_failure_is_one_line_exit_2_and_keeps_the_last_checkpoint(write_case, tmp_path):
    # A falling column with a tiny Courant limit: it passes a checkpoint at 0.02 s, then stops.
    text = (
        CASE_2D.replace("depth = 0.1", "blocks = [{ min = [-0.2, 0.0], max = [-0.1, 0.2] }]")
        + "\n[solver]\ncourant_max = 0.025\n\n[output]\ncheckpoint_interval = 0.02\n"
    )
    path = write_case(text)
    out = tmp_path / "run"
    proc = rsmps_cli("run", str(path), "--out", str(out))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 2, err
    lines = err.strip().splitlines()
    m = re.fullmatch(
        r"rsmps: error: at t = ([0-9.]+) s \(step (\d+)\): particle (\d+) \(Fluid\) at \[.*\] "
        r"with velocity \[.*\] moves at ([0-9.]+) m/s, Courant number ([0-9.]+) > "
        r"courant_max 0\.025",
        lines[-1],
    )
    assert m, lines[-1]
    assert "Traceback" not in err
    t_fail, speed = float(m[1]), float(m[4])
    assert speed > 0.025 * 0.01 / 5e-4
    from rsmps.geometry import build_tank

    kind = build_tank(rsmps.load_case(path)).kind
    assert kind[int(m[3])] == 0, "the particle is named by its index in the caller's arrays"
    ckpt = read_checkpoint(out)
    assert 0.02 <= ckpt.time < t_fail
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"].startswith("failed: at t = ")
        assert len(f["run/pcg_iterations"]) == int(m[2]) - 1
