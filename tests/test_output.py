"""results.h5 and probes.csv: layout, appending, and the status after success or failure."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import CASE_2D, CASE_3D, ROOT
from rsmps.case import load_case
from rsmps.output import ResultsWriter

TWO_PROBES = CASE_2D + '\n[[probes]]\nname = "P2"\nkind = "pressure"\nposition = [0.2, 0.05]\n'


def test_samples_are_appended_to_h5_and_csv(write_case, tmp_path):
    case = load_case(write_case(TWO_PROBES))
    out = tmp_path / "run"
    with ResultsWriter(out, case, threads=3) as w:
        w.append_probes([0.1, 0.2], [[1.0, 2.0], [3.0, 4.0]], [[1.0, 0.5], [1.0, 1.0]])
        w.append_steps([1, 2], [12, 11], [1e-9, 2e-9])
        w.append_chunk(2, 0.1, 0.7)
        w.flush()
        w.append_probes([0.3], [[5.0, 6.0]], [[1.0, 1.0]])
        w.append_steps([3], [13], [3e-9])
        w.append_chunk(3, 0.2, 1.5)
        w.set_progress(3, 1.5)
        with pytest.raises(ValueError, match="do not continue"):
            w.append_steps([5], [1], [0.0])
    with h5py.File(out / "results.h5", "r") as f:
        assert json.loads(f["case"][()])["case"]["name"] == "box 2d"
        p2 = f["probes/P2"]
        np.testing.assert_array_equal(p2["time"][()], [0.1, 0.2, 0.3])
        np.testing.assert_array_equal(p2["value"][()], [2.0, 4.0, 6.0])
        np.testing.assert_array_equal(p2["validity"][()], [0.5, 1.0, 1.0])
        assert p2.attrs["units"] == "Pa" and p2.attrs["kind"] == "pressure"
        np.testing.assert_array_equal(p2.attrs["normal"], [-1.0, 0.0])
        assert p2.attrs["radius"] == pytest.approx(0.021) and p2.attrs["method"]
        run = f["run"]
        assert run.attrs["status"] == "completed" and run.attrs["steps"] == 3
        assert run.attrs["threads"] == 3 and run.attrs["wall_time_s"] == 1.5
        assert run.attrs["version"] and run.attrs["git_commit"]
        np.testing.assert_array_equal(run["pcg_iterations"][()], [12, 11, 13])
        np.testing.assert_array_equal(run["pcg_residual"][()], [1e-9, 2e-9, 3e-9])
        np.testing.assert_array_equal(run["chunks/step"][()], [2, 3])
        np.testing.assert_array_equal(run["chunks/time"][()], [0.1, 0.2])
    with open(out / "probes.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time [s]", "P1 [Pa]", "P2 [Pa]"]
    assert [float(x) for x in rows[3]] == [0.3, 5.0, 6.0]


def test_files_stay_readable_after_the_writer_dies(write_case, tmp_path):
    """A process killed between batches (no close, no status) leaves both files readable."""
    path = write_case(CASE_2D)
    child = f"""
import os
from rsmps.case import load_case
from rsmps.output import ResultsWriter
w = ResultsWriter({str(tmp_path / "run")!r}, load_case({str(path)!r}))
w.open()
w.append_probes([0.1, 0.2], [[7.0], [8.0]], [[1.0], [1.0]])
w.flush()
w.append_probes([0.3], [[9.0]], [[1.0]])  # never flushed
os._exit(1)
"""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", ""), str(ROOT / "python")])
    r = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True)
    assert r.returncode == 1, r.stderr
    with h5py.File(tmp_path / "run" / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "running"
        assert f["probes/P1/value"][:2].tolist() == [7.0, 8.0]
    rows = (tmp_path / "run" / "probes.csv").read_text().splitlines()
    assert rows[:3] == ["time [s],P1 [Pa]", "0.1,7", "0.2,8"]


@pytest.mark.parametrize(
    ("error", "status"),
    [
        (RuntimeError("PCG did not converge"), "failed: PCG did not converge"),
        (KeyboardInterrupt(), "interrupted"),
    ],
)
def test_status_records_failure_and_interruption(write_case, tmp_path, error, status):
    case = load_case(write_case(CASE_2D))
    with pytest.raises(type(error)), ResultsWriter(tmp_path, case) as w:
        w.append_probes([0.1], [[7.0]], [[1.0]])
        w.flush()
        raise error
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == status
        assert f["probes/P1/value"][()].tolist() == [7.0]


KINDS = (
    CASE_2D
    + '\n[[probes]]\nname = "W1"\nkind = "elevation"\nposition = [0.1]\n'
    + '\n[[probes]]\nname = "F1"\nkind = "force"\nwall = "z-"\n'
)


@pytest.mark.parametrize(("dim", "force_units"), [(2, "N/m"), (3, "N")])
def test_units_and_method_per_probe_kind(write_case, tmp_path, dim, force_units):
    text = KINDS
    if dim == 3:
        text = (
            CASE_3D
            + '\n[[probes]]\nname = "P1"\nkind = "pressure"\nposition = [-0.1, 0.0, 0.02]\n'
            + '\n[[probes]]\nname = "W1"\nkind = "elevation"\nposition = [0.05, 0.0]\n'
            + '\n[[probes]]\nname = "F1"\nkind = "force"\nwall = "z-"\n'
        )
    case = load_case(write_case(text))
    with ResultsWriter(tmp_path, case) as w:
        w.append_probes([0.1], [[1.0, 0.05, 3.0]], [[1.0, 1.0, 1.0]])
    with h5py.File(tmp_path / "results.h5", "r") as f:
        units = {n: f[f"probes/{n}"].attrs["units"] for n in ("P1", "W1", "F1")}
        assert units == {"P1": "Pa", "W1": "m", "F1": force_units}
        assert f["probes/F1/value"].attrs["units"] == force_units
        assert f["probes/F1"].attrs["wall"] == "z-" and "position" not in f["probes/F1"].attrs
        assert "normal" not in f["probes/W1"].attrs and f["probes/W1"].attrs["radius"] > 0
        methods = {n: f[f"probes/{n}"].attrs["method"] for n in ("P1", "W1", "F1")}
        assert "fluid fraction" in methods["W1"] and "l0^(D-1)" in methods["F1"]
        assert len(set(methods.values())) == 3
    header = (tmp_path / "probes.csv").read_text().splitlines()[0]
    assert header == f"time [s],P1 [Pa],W1 [m],F1 [{force_units}]"


def test_resume_cuts_both_files_back_to_the_recorded_position(write_case, tmp_path):
    case = load_case(write_case(CASE_2D))
    with ResultsWriter(tmp_path, case) as w:
        w.append_probes([0.1, 0.2], [[1.0], [2.0]], [[1.0], [1.0]])
        w.append_steps([1, 2], [5, 6], [1e-9, 1e-9])
        w.append_chunk(2, 0.2, 0.5)
        w.set_progress(2, 0.5)
        pos = w.position(0.2)
        w.append_probes([0.3], [[3.0]], [[1.0]])  # after the checkpoint: cut on resume
        w.append_steps([3], [7], [1e-9])
    with ResultsWriter(tmp_path, case, resume=pos) as w:
        assert w.steps == 2 and w.wall_time_s == 0.5
        w.append_probes([0.3], [[4.0]], [[1.0]])
        w.append_steps([3], [8], [2e-9])
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert f["probes/P1/value"][()].tolist() == [1.0, 2.0, 4.0]
        assert f["run/pcg_iterations"][()].tolist() == [5, 6, 8]
        assert f["run"].attrs["restarts"].tolist() == [0.2]
        assert f["run"].attrs["status"] == "completed"
    rows = (tmp_path / "probes.csv").read_text().splitlines()
    assert rows == ["time [s],P1 [Pa]", "0.1,1", "0.2,2", "0.3,4"]
