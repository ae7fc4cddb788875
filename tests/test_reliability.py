"""The reliability catalogue: bad input and hostile conditions, each through the command line.
Each case of `CATALOGUE` ends with exit code 2 and one line naming the key or file and the
value, and leaves the files of an earlier run intact. Fault injection: concurrent runs into one
directory, SIGTERM and SIGHUP, a full disk."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from conftest import CASE_2D, cli_env, default_sigint, rsmps_cli, wait_for

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps")

SMALL = CASE_2D.replace("end = 0.5", "end = 0.02")
"""40 steps: the earlier run every catalogue case must leave alone."""
LONG = CASE_2D.replace("end = 0.5", "end = 60.0") + "\n[output]\ncheckpoint_interval = 0.05\n"
"""A run that is still running when a test stops it."""
FAILS_AT_STEP_1 = (
    CASE_2D.replace("depth = 0.1", "blocks = [{ min = [-0.2, 0.0], max = [-0.1, 0.2] }]")
    + "\n[solver]\ncourant_max = 1e-6\n"
)
"""A falling column whose first step passes the Courant limit."""


def rsmps(*args: str, cwd: Path | None = None, preexec: Callable[[], None] | None = None):
    return subprocess.run(
        [sys.executable, "-m", "rsmps", *args],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=cwd,
        timeout=300,
        preexec_fn=preexec,
    )


def csv_rows(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0


def digest(run_dir: Path) -> dict[str, str]:
    """SHA-256 of every file of a run directory but its lock file (which names the last run's
    process)."""
    return {
        str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and p.name != ".rsmps.lock"
    }


def read_live(path: Path) -> list[float]:
    """/probes/P1/time of a results.h5 a run is writing, by another process (this one); a
    read that meets the writer's flush half-way fails, and is tried again."""
    for attempt in range(5):
        try:
            with h5py.File(path, "r") as f:
                return list(f["probes/P1/time"][()])
        except OSError:
            if attempt == 4:
                raise
    return []


def one_error_line(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rsmps: error: "), r.stderr
    return lines[0]


@dataclass(frozen=True)
class Earlier:
    """A finished run the catalogue must not touch: its case file, directory and digest."""

    case: Path
    out: Path
    files: dict[str, str]


@pytest.fixture(scope="module")
def earlier(tmp_path_factory) -> Earlier:
    d = tmp_path_factory.mktemp("earlier")
    case = d / "small.toml"
    case.write_text(SMALL, encoding="utf-8")
    r = rsmps("run", str(case), "--out", str(d / "run"), "--quiet")
    assert r.returncode == 0, r.stderr
    return Earlier(case, d / "run", digest(d / "run"))


@dataclass(frozen=True)
class Bad:
    """One catalogue case: the command line (`{case}`, `{out}`, `{tmp}` filled in), files to
    plant in `tmp` first, and the texts the error line must hold."""

    args: tuple[str, ...]
    needles: tuple[str, ...]
    plant: Callable[[Path], None] | None = None


def _plant_link(name: str) -> Callable[[Path], None]:
    def plant(tmp: Path) -> None:
        (tmp / "fresh").mkdir()
        (tmp / "target").write_text("precious\n", encoding="utf-8")
        (tmp / "fresh" / name).symlink_to(tmp / "target")

    return plant


def _plant_fifo(name: str) -> Callable[[Path], None]:
    def plant(tmp: Path) -> None:
        os.mkfifo(tmp / name)

    return plant


def _plant_sparse(name: str, size: int) -> Callable[[Path], None]:
    def plant(tmp: Path) -> None:
        with open(tmp / name, "wb") as fh:
            fh.truncate(size)

    return plant


CATALOGUE = {
    # The run directory (issue 22 items 1, 3, 11)
    "out-empty": Bad(("run", "{case}", "--out", ""), ("--out", "empty path")),
    "study-out-empty": Bad(("study", "{tmp}", "--out", ""), ("--out", "empty path")),
    "restart-empty": Bad(("run", "{case}", "--restart", ""), ("--restart", "empty path")),
    "out-holds-a-run": Bad(("run", "{case}", "--out", "{out}"), ("{out}", "holds an earlier run")),
    "restart-and-overwrite": Bad(
        ("run", "{case}", "--restart", "{out}", "--overwrite"), ("--overwrite", "{out}")
    ),
    "out-is-a-file": Bad(("run", "{case}", "--out", "{case}"), ("{case}", "not a directory")),
    "link-results": Bad(
        ("run", "{case}", "--out", "{tmp}/fresh"),
        ("{tmp}/fresh/results.h5", "symbolic link"),
        _plant_link("results.h5"),
    ),
    "link-csv": Bad(
        ("run", "{case}", "--out", "{tmp}/fresh"),
        ("{tmp}/fresh/probes.csv", "symbolic link"),
        _plant_link("probes.csv"),
    ),
    "link-checkpoint-tmp": Bad(
        ("run", "{case}", "--out", "{tmp}/fresh"),
        ("{tmp}/fresh/checkpoint.h5.tmp", "symbolic link"),
        _plant_link("checkpoint.h5.tmp"),
    ),
    # Probe radii (issue 22 item 4): at most 10 particles.spacing, in `run` and `info`
    "probe-radius-1e4": Bad(
        ("run", "{case}", "--out", "{tmp}/r", "--set", "probes[0].radius=1e4"),
        ("probes[0].radius = 10000.0 (from override)", "at most 10 particles.spacing = 0.1 m"),
    ),
    "info-probe-radius-10": Bad(
        ("info", "{case}", "--set", "probes[0].radius=10.0"),
        ("probes[0].radius = 10.0 (from override)", "at most 10 particles.spacing"),
    ),
    # Devices, FIFOs and oversized files (issue 22 item 8)
    "case-dev-zero": Bad(("run", "/dev/zero", "--out", "{tmp}/r"), ("/dev/zero: a device",)),
    "case-fifo": Bad(
        ("run", "{tmp}/fifo.toml", "--out", "{tmp}/r"),
        ("{tmp}/fifo.toml: a FIFO",),
        _plant_fifo("fifo.toml"),
    ),
    "case-17-mib": Bad(
        ("info", "{tmp}/big.toml"),
        ("{tmp}/big.toml: larger than 16 MiB",),
        _plant_sparse("big.toml", 17 * 2**20),
    ),
    "table-dev-zero": Bad(
        ("run", "{case}", "--out", "{tmp}/r", "--set", 'motion.table="/dev/zero"'),
        ("motion.table", "/dev/zero: a device"),
    ),
    "table-fifo": Bad(
        ("info", "{case}", "--set", 'motion.table="{tmp}/m.csv"'),
        ("motion.table", "{tmp}/m.csv: a FIFO"),
        _plant_fifo("m.csv"),
    ),
    "table-65-mib": Bad(
        ("info", "{case}", "--set", 'motion.table="{tmp}/m.csv"'),
        ("motion.table", "{tmp}/m.csv: larger than 64 MiB"),
        _plant_sparse("m.csv", 65 * 2**20),
    ),
}


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_catalogue_one_line_exit_2_earlier_run_intact(name, earlier, tmp_path):
    bad = CATALOGUE[name]
    if bad.plant is not None:
        bad.plant(tmp_path)
    fill = {"case": str(earlier.case), "out": str(earlier.out), "tmp": str(tmp_path)}
    line = one_error_line(rsmps(*(a.format(**fill) for a in bad.args), cwd=tmp_path))
    for needle in bad.needles:
        assert needle.format(**fill) in line, line
    assert digest(earlier.out) == earlier.files
    if (tmp_path / "target").exists():
        assert (tmp_path / "target").read_text(encoding="utf-8") == "precious\n"
        assert sorted(p.name for p in (tmp_path / "fresh").iterdir() if p.name[0] != ".") == [
            next(p.name for p in (tmp_path / "fresh").iterdir() if p.is_symlink())
        ], "nothing but the planted link"


def _edit_core(key: str, change: Callable[[Any], Any]) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        value = change(f["core"][key][()])
        del f["core"][key]
        if value is not None:
            f["core"][key] = value

    return edit


def _set_attr(group: str, key: str, value: Any) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        if value is None:
            del f[group].attrs[key]
        else:
            f[group].attrs[key] = value

    return edit


def _nan_first(a: Any) -> Any:
    a[0] = np.nan
    return a


def _replace_case(f: h5py.File) -> None:
    del f["case"]
    f["case"] = "{not json"


RESTART_EDITS: dict[str, tuple[Callable[[h5py.File], None], tuple[str, ...]]] = {
    # Hand-edited checkpoints (issue 22 item 10): what `--restart` reads, edited
    "no-positions": (_edit_core("positions", lambda a: None), ('missing key "positions"',)),
    "positions-float32": (
        _edit_core("positions", lambda a: a.astype(np.float32)),
        ("positions must be a 2-d float64 array",),
    ),
    "positions-short": (_edit_core("positions", lambda a: a[:-3]), ("positions has", "particles")),
    "pressure-nan": (_edit_core("pressure", _nan_first), ("non-finite value",)),
    "core-format-99": (_edit_core("format", lambda a: np.int64(99)), ("format 99",)),
    "step-text": (_set_attr("/", "step", "abc"), ("attribute step = 'abc'", "integer >= 0")),
    "time-nan": (_set_attr("/", "time", np.nan), ("attribute time = nan",)),
    "no-csv-bytes": (_set_attr("results", "csv_bytes", None), ("no attribute 'csv_bytes'",)),
    "rows-negative": (_set_attr("results", "probe_rows", -1), ("probe_rows = -1",)),
    "case-not-json": (_replace_case, ("/case is not the case as JSON text",)),
}


def _older_results(run: Path) -> None:
    with h5py.File(run / "results.h5", "r+") as f:
        f["probes/P1/time"].resize((10,))


@pytest.mark.parametrize("name", [*RESTART_EDITS, "results-older-copy"])
def test_restart_from_an_edited_run_is_one_line_and_touches_nothing(name, earlier, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(earlier.out, run)
    if name == "results-older-copy":  # results.h5 restored from an older copy
        _older_results(run)
        needles: tuple[str, ...] = ("/probes/P1/time of results.h5 has 10 rows", "older copy")
    else:
        edit, needles = RESTART_EDITS[name]
        with h5py.File(run / "checkpoint.h5", "r+") as f:
            edit(f)
    before = digest(run)
    line = one_error_line(rsmps("run", str(earlier.case), "--restart", str(run), "--end", "0.04"))
    for needle in needles:
        assert needle in line, line
    assert digest(run) == before


def test_a_case_stem_of_dots_runs_under_runs(tmp_path):
    case = tmp_path / "cases" / "...toml"
    case.parent.mkdir()
    case.write_text(SMALL, encoding="utf-8")
    r = rsmps("run", str(case), "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "runs" / "case" / "results.h5").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases", "runs"]


def test_overwrite_keeps_the_earlier_run_when_the_new_one_fails_and_replaces_it_when_it_runs(
    earlier, tmp_path
):
    out = tmp_path / "run"
    r = rsmps("run", str(earlier.case), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    before = digest(out)
    bad = tmp_path / "falls.toml"
    bad.write_text(FAILS_AT_STEP_1, encoding="utf-8")
    line = one_error_line(rsmps("run", str(bad), "--out", str(out), "--overwrite", "--quiet"))
    assert "courant_max" in line
    assert digest(out) == before, "the failed run put the earlier one back"
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".rsmps.lock"]
    longer = rsmps("run", str(earlier.case), "--out", str(out), "--overwrite", "--end", "0.03")
    assert longer.returncode == 0, longer.stderr
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "completed" and f["run"].attrs["steps"] == 60
    assert not (out / ".rsmps-previous").exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_second_run_is_refused_and_a_stop_signal_checkpoints(signum, tmp_path):
    case = tmp_path / "long.toml"
    case.write_text(LONG, encoding="utf-8")
    out = tmp_path / "run"
    first = rsmps_cli("run", str(case), "--out", str(out))
    wait_for(lambda: (out / "checkpoint.h5").exists(), first, "the first checkpoint")
    before = csv_rows(out / "probes.csv")
    line = one_error_line(rsmps("run", str(case), "--out", str(out), "--overwrite"))
    assert f"{out}: another rsmps run is writing into this directory (process {first.pid})" in line
    wait_for(lambda: csv_rows(out / "probes.csv") > before, first, "more rows after the refusal")
    assert len(read_live(out / "results.h5")) >= before - 1, "results.h5 opens while it is written"
    first.send_signal(signum)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 128 + signum, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    name = signal.Signals(signum).name
    assert last.startswith(f"rsmps: terminated by {name} at t = "), last
    assert f"checkpoint written to {out / 'checkpoint.h5'}" in last and "--restart" in last
    from rsmps.checkpoint import read_checkpoint

    ckpt = read_checkpoint(out)
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "terminated"
        assert len(f["run/pcg_iterations"]) == f["run"].attrs["steps"] == ckpt.step > 0
        assert f["probes/P1/time"][-1] == pytest.approx(ckpt.time)
    assert not (out / "checkpoint.h5.tmp").exists()


def test_ctrl_c_while_the_command_line_loads_is_one_line(monkeypatch, capsys):
    import rsmps.__main__ as entry

    class Loading:
        def __getattr__(self, name: str) -> None:
            raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "rsmps.cli", Loading())
    assert entry.main() == 130
    assert capsys.readouterr().err == "rsmps: interrupted\n"


def test_importing_rsmps_loads_neither_numpy_nor_h5py():
    code = "import sys, rsmps; print(sorted({'numpy', 'h5py'} & set(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=cli_env())
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


def file_size_limit(limit: int) -> Callable[[], None]:
    """A child's pre-exec: files at most `limit` bytes (a full disk), SIGXFSZ ignored so that a
    write past it fails with EFBIG."""
    import resource

    def pre() -> None:
        default_sigint()
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return pre


def test_a_nearly_full_disk_stops_with_a_checkpoint_and_the_run_continues(tmp_path):
    case = tmp_path / "long.toml"
    case.write_text(LONG, encoding="utf-8")
    out = tmp_path / "run"
    r = rsmps("run", str(case), "--out", str(out), "--quiet", preexec=file_size_limit(10**6))
    line = one_error_line(r)
    assert f"{out}: " in line and "MiB left for the output" in line and "--restart" in line
    from rsmps.checkpoint import read_checkpoint

    ckpt = read_checkpoint(out)
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"].startswith("failed: ")
        assert f["probes/P1/time"][-1] == pytest.approx(ckpt.time)
    assert not (out / "checkpoint.h5.tmp").exists()
    again = rsmps("run", str(case), "--restart", str(out), "--end", "0.04", "--quiet")
    assert again.returncode == 0, again.stderr
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "completed" and f["run"].attrs["steps"] == 80


def test_a_failed_write_is_one_line_without_a_crash(tmp_path):
    case = tmp_path / "long.toml"
    case.write_text(LONG, encoding="utf-8")
    out = tmp_path / "run"
    r = rsmps("run", str(case), "--out", str(out), "--quiet", preexec=file_size_limit(20000))
    line = one_error_line(r)
    assert f"{out}: writing the output failed at t = " in line and "(File too large)" in line
    rows = (out / "probes.csv").read_text(encoding="utf-8").splitlines()
    assert rows[0].startswith("time [s],P1 [Pa]") and all(len(x.split(",")) == 2 for x in rows)
    assert not (out / "checkpoint.h5.tmp").exists()


def test_the_memory_guard_honours_the_address_space_limit(earlier):
    import resource

    from rsmps.case_schema import MAX_MEMORY_BYTES, memory_limit

    assert memory_limit(8 << 30, None, None) == (8 << 30, "this machine's memory")
    assert memory_limit(8 << 30, 3 << 30, 5 << 30)[0] == 3 << 30
    assert memory_limit(8 << 30, None, 5 << 30) == (5 << 30, "the cgroup's memory limit")

    if MAX_MEMORY_BYTES < 8 << 30:
        pytest.skip("the machine or cgroup allows less than 8 GiB: the case below fails anyway")

    def two_gib() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    # 4 million fluid particles, about 4 GiB: within the machine's memory, not within 2 GiB
    r = rsmps("info", str(earlier.case), "--spacing", "0.0001", preexec=two_gib)
    line = one_error_line(r)
    assert "particles.spacing = 0.0001 (from override): gives" in line, line
    assert "the room under this process's ulimit -v" in line, line
