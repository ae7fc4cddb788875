"""Shared helpers: write small case files into a test's tmp dir."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = sorted((ROOT / "cases").rglob("*.toml"))
"""Every shipped case file, subfolders included."""


def case_id(path: Path) -> str:
    return str(path.relative_to(ROOT / "cases"))


CASE_2D = """
[case]
name = "box 2d"
dimension = 2

[tank]
size = [0.4, 0.3]
closed = true

[fluid]
depth = 0.1

[particles]
spacing = 0.01

[time]
end = 0.5

[[probes]]
name = "P1"
kind = "pressure"
position = [-0.2, 0.05]
"""

CASE_3D = """
[case]
name = "box 3d"
dimension = 3

[tank]
size = [0.2, 0.1, 0.15]

[fluid]
depth = 0.05

[particles]
spacing = 0.01

[time]
end = 0.1
"""


@pytest.fixture
def write_case(tmp_path: Path) -> Callable[..., Path]:
    """`write_case(text, name="case.toml")` writes a case file and returns its path."""

    def write(text: str, name: str = "case.toml") -> Path:
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        return path

    return write


DATA_ENV = "RSMPS_DATA"
"""Environment variable pointing at the reference data (default: ../shared/data beside the repo)."""


def data_dir(sub: str) -> Path:
    """The reference-data folder `sub`, or skip the test with the reason."""
    import os

    root = Path(os.environ.get(DATA_ENV, ROOT.parent / "shared" / "data"))
    path = root / sub
    if not path.is_dir():
        pytest.skip(f"reference data {path} not found (set {DATA_ENV} to the data folder)")
    return path


def save_plot(path: Path, draw: Callable[..., None]) -> None:
    """Draws with matplotlib into `path` when matplotlib is installed (plots are optional)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    draw(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"plot: {path}")


def load_shipped(path: Path) -> Any:
    """`load_case(path)` of a shipped case; skips when the reference data it reads is absent."""
    import re

    from rsmps.case import load_case

    for sub in re.findall(r"\$\{RSMPS_DATA\}/([^/\"]+)", path.read_text(encoding="utf-8")):
        data_dir(sub)
    return load_case(path)


def cli_env() -> dict[str, str]:
    """The environment of a child `python -m rsmps`: this checkout's package on its path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", ""), str(ROOT / "python")])
    return env


def default_sigint() -> None:
    """A child's `preexec_fn`: a shell without job control starts background commands with
    SIGINT ignored, and Python keeps an ignored SIGINT ignored; run under such a shell (as CI
    may be), the child would never see a test's Ctrl-C. Give it the default disposition, as a
    terminal would."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(cond: Callable[[], bool], proc: subprocess.Popen[str], what: str) -> None:
    """Poll `cond()` until it holds; the child `proc` must still be running (5 minutes at
    most)."""
    deadline = time.monotonic() + 300
    while not cond():
        assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def rsmps_cli(*args: str) -> subprocess.Popen[str]:
    """`rsmps ARGS` in a child process, stdout and stderr piped, SIGINT at its default."""
    return subprocess.Popen(
        [sys.executable, "-m", "rsmps", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
        preexec_fn=default_sigint,
    )
