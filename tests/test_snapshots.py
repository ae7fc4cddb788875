"""particles.vtkhdf: the temporal VTKHDF PolyData layout, read back by h5py, by our reader and by
VTK's own vtkHDFReader, and readable after the run is killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass

import h5py
import numpy as np
import pytest
from conftest import CASE_2D, CASE_3D, ROOT
from rsmps.case import load_case
from rsmps.run import run
from rsmps.snapshots import (
    TOPOLOGIES,
    SnapshotWriter,
    nearest_snapshot,
    read_snapshot,
    snapshot_times,
)

VTK_REASON = "VTK (pip install vtk) is needed to read particles.vtkhdf with vtkHDFReader"


@dataclass
class FakeSim:
    """The attributes of `Simulation` the snapshot writer reads, with known values."""

    time: float
    positions: np.ndarray
    velocities: np.ndarray
    pressures: np.ndarray
    kind: np.ndarray
    free_surface: np.ndarray


def fake_sims(dim: int, steps: int) -> list[FakeSim]:
    """`steps` states of 7 fluid, 3 wall and 2 dummy particles; every value differs by step."""
    rng = np.random.default_rng(dim)
    kind = np.array([0] * 7 + [1] * 3 + [2] * 2, dtype=np.uint8)
    out = []
    for k in range(steps):
        n = len(kind)
        out.append(
            FakeSim(
                time=0.1 * k,
                positions=rng.uniform(-0.1, 0.1, (n, dim)),
                velocities=rng.uniform(-1.0, 1.0, (n, dim)),
                pressures=1000.0 * k + np.arange(n, dtype=float),
                kind=kind,
                free_surface=(np.arange(n) + k) % 3 == 0,
            )
        )
    return out


def write_fake(tmp_path, write_case, dim: int, steps: int = 3):
    case = load_case(write_case(CASE_2D if dim == 2 else CASE_3D))
    sims = fake_sims(dim, steps)
    with SnapshotWriter(tmp_path / "out", case, interval=0.1) as w:
        for sim in sims:
            assert w.maybe_write(sim)
    return tmp_path / "out" / "particles.vtkhdf", sims


@pytest.mark.parametrize("dim", [2, 3])
def test_layout_is_temporal_vtkhdf_polydata(tmp_path, write_case, dim):
    path, sims = write_fake(tmp_path, write_case, dim)
    kept = 10  # fluid and wall; dummies are left out
    with h5py.File(path, "r") as f:
        root = f["VTKHDF"]
        assert list(root.attrs["Version"]) == [2, 0]
        assert root.attrs["Type"] == b"PolyData"
        np.testing.assert_array_equal(root["NumberOfPoints"][()], [kept] * 3)
        points = root["Points"][()]
        assert points.shape == (3 * kept, 3)
        if dim == 2:
            assert (points[:, 2] == 0.0).all()
        for name in TOPOLOGIES:
            g = root[name]
            cells = kept if name == "Vertices" else 0
            np.testing.assert_array_equal(g["NumberOfCells"][()], [cells] * 3)
            np.testing.assert_array_equal(g["NumberOfConnectivityIds"][()], [cells] * 3)
            np.testing.assert_array_equal(g["Offsets"][()], np.tile(np.arange(cells + 1), 3))
            np.testing.assert_array_equal(g["Connectivity"][()], np.tile(np.arange(cells), 3))
        data = root["PointData"]
        assert data["velocity"].shape == (3 * kept, 3)
        assert {"pressure", "kind", "free_surface"} <= set(data)
        steps = root["Steps"]
        assert steps.attrs["NSteps"] == 3
        np.testing.assert_allclose(steps["Values"][()], [0.0, 0.1, 0.2])
        np.testing.assert_array_equal(steps["PartOffsets"][()], [0, 1, 2])
        np.testing.assert_array_equal(steps["NumberOfParts"][()], [1, 1, 1])
        np.testing.assert_array_equal(steps["PointOffsets"][()], [0, kept, 2 * kept])
        np.testing.assert_array_equal(
            steps["CellOffsets"][()], [[0, 0, 0, 0], [kept, 0, 0, 0], [2 * kept, 0, 0, 0]]
        )
        np.testing.assert_array_equal(steps["ConnectivityIdOffsets"][()], steps["CellOffsets"][()])
        for name in ("velocity", "pressure", "kind", "free_surface"):
            np.testing.assert_array_equal(
                steps["PointDataOffsets"][name][()], steps["PointOffsets"][()]
            )
    # our reader gives the fluid particles of each step back
    np.testing.assert_allclose(snapshot_times(path), [0.0, 0.1, 0.2])
    for k, sim in enumerate(sims):
        s = read_snapshot(path, k)
        fluid = sim.kind == 0
        np.testing.assert_allclose(s.positions, sim.positions[fluid], rtol=1e-6)
        np.testing.assert_allclose(s.velocities, sim.velocities[fluid], rtol=1e-6)
        np.testing.assert_array_equal(s.pressure, sim.pressures[fluid])
        np.testing.assert_array_equal(s.free_surface, sim.free_surface[fluid])
    assert nearest_snapshot(path, 0.16).time == pytest.approx(0.2)


def vtk_read_steps(path) -> list[dict[str, object]]:
    """Every step of `path` as VTK's vtkHDFReader gives it."""
    pytest.importorskip("vtk", reason=VTK_REASON)
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOHDF import vtkHDFReader

    reader = vtkHDFReader()
    assert reader.CanReadFile(str(path))
    reader.SetFileName(str(path))
    reader.Update()
    out = []
    for k in range(reader.GetNumberOfSteps()):
        reader.SetStep(k)
        reader.Update()
        poly = reader.GetOutput()
        data = poly.GetPointData()
        out.append(
            {
                "class": poly.GetClassName(),
                "time": reader.GetTimeValue(),
                "points": vtk_to_numpy(poly.GetPoints().GetData()).copy(),
                "vertices": poly.GetNumberOfVerts(),
                "other cells": poly.GetNumberOfLines()
                + poly.GetNumberOfPolys()
                + poly.GetNumberOfStrips(),
                **{
                    name: vtk_to_numpy(data.GetArray(name)).copy()
                    for name in ("velocity", "pressure", "kind", "free_surface")
                },
            }
        )
    return out


@pytest.mark.heavy
@pytest.mark.parametrize("dim", [2, 3])
def test_vtk_reads_every_step_with_its_values(tmp_path, write_case, dim):
    path, sims = write_fake(tmp_path, write_case, dim, steps=4)
    steps = vtk_read_steps(path)
    assert len(steps) == 4
    for step, sim in zip(steps, sims, strict=True):
        keep = sim.kind != 2
        assert step["class"] == "vtkPolyData"
        assert step["time"] == pytest.approx(sim.time)
        assert step["points"].shape == (keep.sum(), 3)
        assert step["vertices"] == keep.sum() and step["other cells"] == 0
        np.testing.assert_allclose(step["points"][:, :dim], sim.positions[keep], rtol=1e-6)
        np.testing.assert_allclose(step["velocity"][:, :dim], sim.velocities[keep], rtol=1e-6)
        if dim == 2:
            assert (step["points"][:, 2] == 0).all() and (step["velocity"][:, 2] == 0).all()
        np.testing.assert_array_equal(step["pressure"], sim.pressures[keep])
        np.testing.assert_array_equal(step["kind"], sim.kind[keep])
        np.testing.assert_array_equal(step["free_surface"], sim.free_surface[keep])


def test_vtk_reads_a_3d_run(tmp_path):
    """A real 3D run at rest: VTK sees every snapshot, the fluid and wall particles, and a
    hydrostatic pressure at the bottom once the first step has been solved."""
    pytest.importorskip("rsmps._rsmps", reason="the Rust extension is not built")
    import rsmps
    from rsmps.geometry import build_tank

    text = CASE_3D.replace("end = 0.1", "step = 1e-3\nend = 0.03") + (
        "\n[output]\nsnapshot_interval = 0.01\n"
    )
    path = tmp_path / "box.toml"
    path.write_text(text, encoding="utf-8")
    case = load_case(path)
    rsmps.run(case, tmp_path / "out", progress=False)
    counts = build_tank(case).counts()
    steps = vtk_read_steps(tmp_path / "out" / "particles.vtkhdf")
    assert [s["time"] for s in steps] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    hydrostatic = case.fluid.density * case.fluid.gravity * case.fluid.depth
    for k, step in enumerate(steps):
        assert len(step["points"]) == counts.fluid + counts.wall
        assert (step["kind"] == 0).sum() == counts.fluid
        fluid_p = step["pressure"][step["kind"] == 0]
        if k == 0:
            assert (fluid_p == 0).all()  # nothing solved yet
        else:
            assert 0.6 * hydrostatic < fluid_p.max() < 1.4 * hydrostatic, fluid_p.max()


def test_sigkill_leaves_particles_and_results_readable(tmp_path):
    """A run killed with SIGKILL after its third snapshot: both files open with h5py and hold
    every step up to the last flush."""
    pytest.importorskip("rsmps._rsmps", reason="the Rust extension is not built")
    text = CASE_2D.replace("end = 0.5", "step = 1e-3\nend = 100.0").replace(
        "spacing = 0.01", "spacing = 0.005"
    ) + (
        "\n[motion]\nsway = { amplitude = 0.005, omega = 8.0 }\n"
        "\n[output]\nsnapshot_interval = 0.01\n"
    )
    case = tmp_path / "long.toml"
    case.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(ROOT / "python"), os.environ.get("PYTHONPATH", "")]),
    )
    child = subprocess.Popen(
        [sys.executable, "-m", "rsmps", "run", str(case), "--out", str(out), "--verbose"],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    try:
        assert child.stderr is not None
        seen = []
        for line in child.stderr:
            seen.append(line)
            if line.startswith("rsmps: snapshot 4 "):
                break
        else:
            pytest.fail("the run ended before its fourth snapshot:\n" + "".join(seen))
        child.send_signal(signal.SIGKILL)
        assert child.wait(timeout=60) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    with h5py.File(out / "particles.vtkhdf", "r") as f:
        steps = f["VTKHDF/Steps"]
        n = int(steps.attrs["NSteps"])
        assert n >= 4
        assert len(steps["Values"]) >= n and len(f["VTKHDF/NumberOfPoints"]) >= n
    times = snapshot_times(out / "particles.vtkhdf")
    np.testing.assert_allclose(times[:4], [0.0, 0.01, 0.02, 0.03], atol=1e-9)
    last = read_snapshot(out / "particles.vtkhdf", len(times) - 1)
    assert len(last.positions) > 0 and np.isfinite(last.pressure).all()
    with h5py.File(out / "results.h5", "r") as f:
        assert f["run"].attrs["status"] == "running"
        t = f["probes/P1/time"][()]
        assert len(t) > 0 and (np.diff(t) > 0).all() and t[-1] >= 0.02
        assert len(f["probes/P1/value"]) == len(t)


def test_a_snapshot_interval_below_the_chunk_is_kept(tmp_path, write_case):
    """Snapshots every 2 ms (shorter than the run's 10 ms chunks) are written every 2 ms, not
    coarsened to the chunks (issue 22 item 15)."""
    text = CASE_2D.replace("end = 0.5", "end = 0.01") + "\n[output]\nsnapshot_interval = 0.002\n"
    result = run(load_case(write_case(text)), tmp_path / "run", progress=False)
    times = snapshot_times(result.out_dir / "particles.vtkhdf")
    np.testing.assert_allclose(times, [0.0, 0.002, 0.004, 0.006, 0.008, 0.01], atol=1e-9)
