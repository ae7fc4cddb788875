"""The command line: info output, one-line errors with exit code 2, and a short run."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import CASE_2D, ROOT


def rsmps(*args: str, cwd=None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", ""), str(ROOT / "python")])
    return subprocess.run(
        [sys.executable, "-m", "rsmps", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=600,
    )


def test_info_prints_particle_counts():
    r = rsmps("info", str(ROOT / "cases" / "hydrostatic_2d.toml"))
    assert r.returncode == 0, r.stderr
    assert "particles  1,116 (fluid 741, wall 121, dummy 254)" in r.stdout
    assert "2,000 steps" in r.stdout


def test_info_spacing_override_changes_the_counts():
    r = rsmps("info", str(ROOT / "cases" / "hydrostatic_2d.toml"), "--spacing", "0.02")
    assert r.returncode == 0, r.stderr
    assert "fluid 171," in r.stdout  # 19 columns x 9 layers


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (CASE_2D.replace("depth = 0.1", "dept = 0.1"), "fluid.dept"),
        (CASE_2D.replace("spacing = 0.01", 'spacing = "fine"'), "particles.spacing"),
        (CASE_2D.replace("[-0.2, 0.05]", "[0.0, 0.05]"), "probes[0].position"),
    ],
)
@pytest.mark.parametrize("command", ["info", "run"])
def test_bad_case_is_one_line_and_exit_2(write_case, tmp_path, text, needle, command):
    r = rsmps(command, str(write_case(text)), cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rsmps: error: ") and needle in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "runs").exists(), "nothing written for an invalid case"


def test_missing_case_file_is_one_line_and_exit_2(tmp_path):
    r = rsmps("info", str(tmp_path / "nope.toml"))
    assert r.returncode == 2
    assert r.stderr.strip() == f"rsmps: error: {tmp_path / 'nope.toml'}: No such file or directory"


def test_run_writes_results(tmp_path):
    pytest.importorskip("rsmps._rsmps")
    import h5py

    out = tmp_path / "out"
    case = ROOT / "cases" / "hydrostatic_2d.toml"
    r = rsmps("run", str(case), "--end", "0.05", "--threads", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    with h5py.File(out / "results.h5", "r") as f:
        run = f["run"]
        assert run.attrs["status"] == "completed"
        assert run.attrs["steps"] == 50 and run.attrs["threads"] == 1
        for name in ("P1", "P2", "P3"):
            t, v = f[f"probes/{name}/time"][()], f[f"probes/{name}/value"][()]
            assert len(t) == len(v) > 0 and (t[1:] > t[:-1]).all()
            assert all(abs(x) < 1e6 for x in v)
    assert (out / "probes.csv").read_text().startswith("time [s],P1 [Pa],P2 [Pa],P3 [Pa]\n")
