"""The README's Python API example runs as written, so the README cannot rot."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import h5py
import pytest
from conftest import ROOT


def readme_block(heading: str) -> str:
    """The first ```python block after `heading` in README.md."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index(heading)
    m = re.compile(r"```python\n(.*?)```", re.S).search(text, start)
    assert m is not None, f"no python block after {heading!r} in README.md"
    return m.group(1)


@pytest.mark.heavy
def test_python_api_example_runs_as_written(tmp_path):
    pytest.importorskip("rsmps._rsmps", reason="the Rust extension is not built")
    pytest.importorskip("matplotlib", reason="the example plots with matplotlib")
    code = readme_block("### Python API")
    assert 'set={"motion.sway.amplitude": 0.01}' in code
    (tmp_path / "cases").symlink_to(ROOT / "cases")  # the example's paths are relative
    (tmp_path / "example.py").write_text(code, encoding="utf-8")
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "python"), env.get("PYTHONPATH", "")])
    r = subprocess.run(
        [sys.executable, "example.py"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / "runs" / "sway_2d_a10mm"
    assert (out / "A3.png").stat().st_size > 5000
    with h5py.File(out / "results.h5", "r") as f:
        case = json.loads(f["case"].asstr()[()])
        assert case["motion"]["sway"]["amplitude"] == 0.01
        assert case["particles"]["spacing"] == 0.02 and case["time"]["end"] == 1.0
        assert f["run"].attrs["status"] == "completed"
        t = f["probes/A3/time"][()]
        assert t[-1] == pytest.approx(1.0)


def test_reliability_case_count_is_the_catalogues():
    """The README's count of hostile cases is the number of tests pytest collects from
    tests/test_reliability.py."""
    said = re.search(
        r"test_reliability\.py`: (\d+) hostile cases", (ROOT / "README.md").read_text()
    )
    assert said is not None, "README.md: the reliability sentence with its count"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "--collect-only",
            "-q",
            "-p",
            "no:cacheprovider",
            str(ROOT / "tests" / "test_reliability.py"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    collected = [line for line in r.stdout.splitlines() if "::" in line]
    assert len(collected) == int(said.group(1)), f"{len(collected)} tests collected"
