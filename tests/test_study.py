"""Particle snapshots, the study over a folder of cases (resume included) and `rsmps plot`."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from rsmps.case import load_case
from rsmps.geometry import build_tank
from rsmps.snapshots import nearest_snapshot, read_snapshot, snapshot_times
from test_cli import rsmps

pytestmark = pytest.mark.heavy

pytest.importorskip("rsmps._rsmps", reason="the Rust extension is not built")

BOX_2D = """
[case]
name = "tiny 2d sway"
dimension = 2

[tank]
size = [0.4, 0.3]
closed = true

[fluid]
depth = 0.1

[particles]
spacing = 0.02

[time]
step = 1e-3
end = 0.2

[motion]
sway = {{ amplitude = 0.01, omega = {omega} }}

[[probes]]
name = "A1"
kind = "pressure"
position = [0.2, 0.03]

[[probes]]
name = "B1"
kind = "pressure"
position = [-0.2, 0.05]

[[probes]]
name = "W1"
kind = "elevation"
position = [0.15]

[output]
snapshot_interval = {interval}
"""

BOX_3D = """
[case]
name = "tiny 3d sway + surge, phase {phase}"
dimension = 3

[tank]
size = [0.2, 0.12, 0.16]
closed = true

[fluid]
depth = 0.06

[particles]
spacing = 0.02

[time]
step = 1e-3
end = 0.1

[motion]
sway = {{ amplitude = 0.005, omega = 20.0 }}
{surge}

[[probes]]
name = "A1"
kind = "pressure"
position = [0.1, 0.0, 0.03]

[[probes]]
name = "B1"
kind = "pressure"
position = [0.0, 0.06, 0.03]
"""


def box_2d(omega: float = 8.0, interval: float = 0.025) -> str:
    return BOX_2D.format(omega=omega, interval=interval)


def box_3d(phase: float | None) -> str:
    surge = (
        "" if phase is None else f"surge = {{ amplitude = 0.005, omega = 20.0, phase = {phase} }}"
    )
    return BOX_3D.format(phase=phase, surge=surge)


def test_snapshots_have_the_fluid_particles_at_the_chunk_ends(tmp_path):
    """0.025 s is not a multiple of the 0.01 s chunk: each snapshot is taken at the first chunk
    end at or after its due time, and that time is recorded."""
    import rsmps

    path = tmp_path / "box.toml"
    path.write_text(box_2d(), encoding="utf-8")
    case = load_case(path)
    rsmps.run(case, tmp_path / "out", progress=False)
    particles = tmp_path / "out" / "particles.vtkhdf"
    times = snapshot_times(particles)
    np.testing.assert_allclose(
        times, [0.0, 0.03, 0.05, 0.08, 0.1, 0.13, 0.15, 0.18, 0.2], atol=1e-9
    )
    counts = build_tank(case).counts()
    with h5py.File(particles, "r") as f:
        n = int(f.attrs["n_fluid"])
        assert f.attrs["dimension"] == 2 and f.attrs["interval"] == 0.025
        root = f["VTKHDF"]
        assert root["Steps"].attrs["NSteps"] == len(times)
        np.testing.assert_array_equal(root["NumberOfPoints"][()], counts.fluid + counts.wall)
        kind = root["PointData/kind"][()]
        assert len(kind) == len(times) * (counts.fluid + counts.wall)
        assert (
            np.bincount(kind, minlength=3) == [n * len(times), counts.wall * len(times), 0]
        ).all()
    assert n == 19 * 4  # 0.36 m / 0.02 m + 1 columns, 0.1 m / 0.02 m - 1 layers
    first, last = read_snapshot(particles, 0), read_snapshot(particles, len(times) - 1)
    assert first.positions[:, 1].max() < 0.1 and first.free_surface.any()
    assert not np.array_equal(first.positions, last.positions)  # the tank sways
    assert nearest_snapshot(particles, 0.12).time == pytest.approx(0.13)


def test_no_snapshot_interval_writes_no_particles_file(tmp_path):
    import rsmps

    path = tmp_path / "box.toml"
    path.write_text(box_2d(interval=0.0).replace("end = 0.2", "end = 0.03"), encoding="utf-8")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "particles.vtkhdf").write_bytes(b"stale")
    rsmps.run(path, tmp_path / "out", progress=False, overwrite=True)
    assert not (tmp_path / "out" / "particles.vtkhdf").exists()


def test_snapshot_after_keeps_only_the_window(tmp_path):
    import rsmps

    path = tmp_path / "box.toml"
    path.write_text(box_2d(interval=0.02), encoding="utf-8")
    rsmps.run(path, tmp_path / "out", progress=False, snapshot_after=0.15)
    np.testing.assert_allclose(
        snapshot_times(tmp_path / "out" / "particles.vtkhdf"), [0.16, 0.18, 0.2], atol=1e-9
    )


@pytest.fixture
def study_dir(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    (cases / "a_sway.toml").write_text(box_2d(), encoding="utf-8")
    (cases / "b_sway_fast.toml").write_text(box_2d(omega=12.0), encoding="utf-8")
    return cases


def test_study_runs_the_folder_resumes_and_draws(study_dir, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "study"
    r = rsmps("study", str(study_dir), "--out", str(out), "--end", "0.1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for stem in ("a_sway", "b_sway_fast"):
        with h5py.File(out / stem / "results.h5", "r") as f:
            assert f["run"].attrs["status"] == "completed"
            assert json.loads(f["case"].asstr()[()])["time"]["end"] == 0.1
        assert (out / stem / "particles.vtkhdf").is_file()
        for fig in ("pressure", "elevation", "snapshots"):
            assert (out / "plots" / f"{stem}_{fig}.png").stat().st_size > 1000
    assert "0 skipped" in r.stderr.splitlines()[-1]

    mtimes = {s: (out / s / "results.h5").stat().st_mtime_ns for s in ("a_sway", "b_sway_fast")}
    r = rsmps("study", str(study_dir), "--out", str(out), "--end", "0.1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "0 run, 2 skipped" in r.stderr.splitlines()[-1]
    assert {s: (out / s / "results.h5").stat().st_mtime_ns for s in mtimes} == mtimes

    # a different resolved case (end time) is run again; --only filters by stem
    r = rsmps(
        "study",
        str(study_dir),
        "--out",
        str(out),
        "--end",
        "0.05",
        "--only",
        "a_sway",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "1 run, 0 skipped" in r.stderr.splitlines()[-1]
    assert (out / "a_sway" / "results.h5").stat().st_mtime_ns != mtimes["a_sway"]
    assert (out / "b_sway_fast" / "results.h5").stat().st_mtime_ns == mtimes["b_sway_fast"]


def test_study_default_out_no_plots_and_set(study_dir, tmp_path):
    r = rsmps(
        "study", str(study_dir), "--end", "0.02", "--no-plots", "--set", "time.step=5e-4",
        cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    for stem in ("a_sway", "b_sway_fast"):
        with h5py.File(tmp_path / "runs" / "study-cases" / stem / "results.h5", "r") as f:
            assert json.loads(f["case"].asstr()[()])["time"]["step"] == 5e-4
    assert not (tmp_path / "runs" / "study-cases" / "plots").exists()


def test_study_phase_overlays_and_3d_snapshots(tmp_path):
    pytest.importorskip("matplotlib")
    from rsmps.study import study

    cases = tmp_path / "cases"
    cases.mkdir()
    (cases / "c1_sway.toml").write_text(box_3d(None), encoding="utf-8")
    for i, phase in enumerate((0.0, 90.0)):
        (cases / f"c{i + 2}_phase.toml").write_text(box_3d(phase), encoding="utf-8")
    result = study(cases, tmp_path / "out", progress=False)
    assert sorted(result.ran) == ["c1_sway", "c2_phase", "c3_phase"]
    names = {p.name for p in result.plots}
    assert {"phase_A1.png", "phase_B1.png", "c2_phase_snapshots.png"} <= names
    assert all(p.stat().st_size > 1000 for p in result.plots)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda tmp: tmp / "nope", "not a folder of case files"),
        (lambda tmp: (tmp / "empty").mkdir() or tmp / "empty", "no case files"),
    ],
)
def test_study_bad_folder_is_one_line_exit_2(tmp_path, make, needle):
    r = rsmps("study", str(make(tmp_path)), cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rsmps: error: ") and needle in lines[0]
    assert not (tmp_path / "runs").exists()


def test_study_unknown_only_and_bad_case_stop_before_any_run(study_dir, tmp_path):
    r = rsmps("study", str(study_dir), "--only", "zzz", cwd=tmp_path)
    assert r.returncode == 2 and "--only zzz: no such case" in r.stderr
    (study_dir / "c_bad.toml").write_text(box_2d().replace("depth", "dept"), encoding="utf-8")
    r = rsmps("study", str(study_dir), cwd=tmp_path)
    assert r.returncode == 2 and "fluid.dept" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists(), "nothing run when one case is invalid"


def test_plot_subcommand_on_a_run_dir(tmp_path):
    pytest.importorskip("matplotlib")
    path = tmp_path / "box.toml"
    path.write_text(box_2d(), encoding="utf-8")
    r = rsmps("run", str(path), "--out", str(tmp_path / "run"), "--end", "0.1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = rsmps("plot", str(tmp_path / "run"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for fig in ("pressure", "elevation", "snapshots"):
        assert (tmp_path / "run" / "plots" / f"{fig}.png").stat().st_size > 1000
    r = rsmps("plot", str(tmp_path), cwd=tmp_path)
    assert r.returncode == 2 and "no results.h5" in r.stderr


def test_missing_matplotlib_is_a_clear_error(monkeypatch):
    import sys

    from rsmps.errors import RsmpsError
    from rsmps.plots import MATPLOTLIB_HINT, pyplot

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(RsmpsError, match="pip install matplotlib"):
        pyplot()
    assert "matplotlib is needed" in MATPLOTLIB_HINT


def test_pressure_peaks_picks_two_separated_maxima_in_the_last_period():
    from rsmps.plots import pressure_peaks

    t = np.linspace(0.0, 3.0, 3001)
    period = 1.0
    p = np.exp(-((((t % 1.0) - 0.3) / 0.02) ** 2)) * 2 + np.exp(-((((t % 1.0) - 0.7) / 0.02) ** 2))
    p[t < 2.0] *= 10  # larger peaks before the last period are ignored
    assert pressure_peaks(t, p, period) == pytest.approx([2.3, 2.7], abs=1e-9)


def test_study_continues_a_shorter_run_from_its_checkpoint(study_dir, tmp_path):
    """A case whose checkpoint fits (here: a completed run to an earlier end) continues from
    it, and ends bitwise where a straight run ends."""
    args = ("--no-plots", "--only", "a_sway")
    r = rsmps("study", str(study_dir), "--out", "split", "--end", "0.05", *args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = rsmps("study", str(study_dir), "--out", "split", "--end", "0.1", *args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "a_sway: " in r.stderr and "(continued from t = 0.05 s)" in r.stderr
    r = rsmps("study", str(study_dir), "--out", "straight", "--end", "0.1", *args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "continued" not in r.stderr
    with (
        h5py.File(tmp_path / "split" / "a_sway" / "results.h5", "r") as a,
        h5py.File(tmp_path / "straight" / "a_sway" / "results.h5", "r") as b,
    ):
        assert a["run"].attrs["status"] == "completed"
        names = sorted(b["probes"])
        assert names and sorted(a["probes"]) == names
        for name in names:
            for field in ("time", "value", "validity"):
                x, y = a["probes"][name][field][()], b["probes"][name][field][()]
                assert len(y) == 100  # 0.1 s at the case's probe rate
                np.testing.assert_array_equal(x, y)
