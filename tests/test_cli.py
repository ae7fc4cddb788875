"""The command line: info output, one-line errors with exit code 2, and a short run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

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


def test_parse_value_reads_toml_and_falls_back_to_a_string():
    from rsmps.cli import parse_sets, parse_value

    assert parse_value("0.5") == 0.5 and parse_value("3") == 3 and parse_value("true") is True
    assert parse_value("[0.4, 0.0, 0.06]") == [0.4, 0.0, 0.06]
    assert parse_value("{ amplitude = 0.01, omega = 5.0 }") == {"amplitude": 0.01, "omega": 5.0}
    assert parse_value('"quoted"') == "quoted"
    assert parse_value("sum") == "sum" and parse_value("My case") == "My case"
    assert parse_value("1\nx = 2") == "1\nx = 2"  # one value, not a TOML document
    assert parse_sets(["time.end=0.5", " motion.sway.amplitude = 0.01 ", "case.name=a=b"]) == {
        "time.end": 0.5,
        "motion.sway.amplitude": 0.01,
        "case.name": "a=b",
    }


def test_info_set_overrides_any_key(write_case):
    path = write_case(CASE_2D)
    r = rsmps(
        "info",
        str(path),
        "--set",
        "particles.spacing=0.02",
        "--set",
        "case.name=My box",
        "--set",
        "motion.sway={ amplitude = 0.01, omega = 5.0 }",
        "--set",
        "motion.sway.amplitude=0.02",
        "--set",
        "probes[0].radius=0.05",
    )
    assert r.returncode == 0, r.stderr
    assert "case       My box (2D" in r.stdout
    assert "l0 = 0.02 m" in r.stdout
    assert "motion     sway: 0.02 m sin(5 t + 0 deg)" in r.stdout
    assert "radius 0.05 m" in r.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--set", "time.ned=3"], "'time.ned' (= 3): no key 'ned' in [time]"),
        (["--set", "time.end=soon"], 'time.end = "soon" (from override): expected a number'),
        (["--set", "motion.sway.amp=1"], "motion.sway has the keys amplitude"),
        (["--set", "probes[2].radius=0.1"], "the case has 1 [[probes]] tables"),
        (["--set", "nokey"], "--set 'nokey': expected KEY=VALUE"),
        (["--set", "fluid.depth=-1"], "fluid.depth = -1 (from override): must be > 0"),
        (["--spacing", "fine"], "argument --spacing: invalid float value: 'fine'"),
        (["--threads"], "argument --threads: expected one argument"),
        (["--quiet", "--verbose"], "not allowed with argument"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_bad_command_line_is_one_line_and_exit_2(write_case, tmp_path, args, needle):
    r = rsmps("run", str(write_case(CASE_2D)), *args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rsmps: error: "), r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "runs").exists()


def test_an_error_of_the_core_is_one_line_naming_the_case(write_case, tmp_path):
    """The core's messages name the parameter, not the case file: the command line adds it (and
    the run directory of a restart)."""
    pytest.importorskip("rsmps._rsmps")
    path = write_case(CASE_2D)
    r = rsmps("run", str(path), "--threads", "0", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == f"rsmps: error: {path}: threads = 0: must be >= 1"
    out = tmp_path / "out"
    assert rsmps("run", str(path), "--end", "0.01", "--out", str(out), cwd=tmp_path).returncode == 0
    r = rsmps("run", str(path), "--restart", str(out), "--threads", "0", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == (
        f"rsmps: error: {path} (restart from {out}): threads = 0: must be >= 1"
    )


@pytest.mark.parametrize(
    ("threads", "bound"), [("-1", "must be >= 1"), ("100000", "must be <= 1024")]
)
def test_a_thread_count_out_of_range_is_one_line(write_case, tmp_path, threads, bound):
    """A negative or absurd thread count is refused by name, not by an overflow's traceback."""
    pytest.importorskip("rsmps._rsmps")
    path = write_case(CASE_2D)
    r = rsmps("run", str(path), "--threads", threads, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"rsmps: error: {path}: threads = {threads}: {bound}"


def test_main_in_process_returns_2_for_usage_errors(capsys):
    from rsmps.cli import main

    assert main(["frobnicate"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rsmps: error: argument COMMAND: invalid choice")
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("rsmps ")


PROGRESS = re.compile(
    r"^t = +(?P<t>[\d.]+)/(?P<end>[\d.]+) s +(?P<rate>[\d.]+) steps/s +PCG +(?P<pcg>\d+) it"
    r" +res (?P<res>[\d.e+-]+) +(?P<n>[\d,]+) particles +ETA (?P<eta>\d+:\d\d:\d\d)"
)


def _progress_lines(stderr: str) -> list[re.Match[str]]:
    return [m for line in stderr.splitlines() if (m := PROGRESS.match(line))]


@pytest.mark.parametrize("mode", ["default", "quiet", "verbose"])
def test_run_progress_line_quiet_and_verbose(write_case, tmp_path, mode):
    pytest.importorskip("rsmps._rsmps")
    path = write_case(CASE_2D + "\n[output]\nsnapshot_interval = 0.02\n")
    flags = {"default": [], "quiet": ["--quiet"], "verbose": ["--verbose"]}[mode]
    r = rsmps("run", str(path), "--set", "time.end=0.05", "--out", str(tmp_path / "o"), *flags)
    assert r.returncode == 0, r.stderr
    lines = _progress_lines(r.stderr)
    assert r.stderr.splitlines()[-1].startswith("rsmps: completed: 100 steps")
    if mode == "quiet":
        assert lines == [] and len(r.stderr.splitlines()) == 1
        return
    info = rsmps("info", str(path))
    total = re.search(r"particles  ([\d,]+) ", info.stdout)
    assert total is not None
    final = lines[-1]
    assert final["t"] == final["end"] == "0.050"
    assert final["n"] == total.group(1) and final["eta"] == "0:00:00"
    assert float(final["rate"]) > 0 and int(final["pcg"]) >= 1
    assert 0 < float(final["res"]) <= 1e-8  # solver.pcg_tolerance
    if mode == "verbose":
        assert [m["t"] for m in lines] == ["0.010", "0.020", "0.030", "0.040", "0.050"]
        assert all("Courant" in m.string and "surface" in m.string for m in lines)
        snaps = [line for line in r.stderr.splitlines() if line.startswith("rsmps: snapshot")]
        assert snaps == ["rsmps: snapshot 2 at t = 0.02 s", "rsmps: snapshot 3 at t = 0.04 s"]
        assert r.stderr.startswith(f"rsmps: box 2d (2D): {total.group(1)} particles")
    else:
        assert "Courant" not in r.stderr and "rsmps: snapshot" not in r.stderr


@pytest.mark.heavy
def test_entry_point_and_python_m_both_work(tmp_path):
    script = Path(sys.executable).parent / "rsmps"
    if not script.is_file():
        pytest.skip(f"no console script beside {sys.executable} (install the package)")
    case = str(ROOT / "cases" / "hydrostatic_2d.toml")
    a = subprocess.run([str(script), "info", case], capture_output=True, text=True, timeout=600)
    b = rsmps("info", case)
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    assert a.stdout == b.stdout and "particles  1,116" in a.stdout
    bad = subprocess.run(
        [str(script), "info", str(tmp_path / "x.toml")], capture_output=True, text=True
    )
    assert bad.returncode == 2 and bad.stderr.startswith("rsmps: error: ")
