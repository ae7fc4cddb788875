"""A study: every case file of a folder run into `OUT/<stem>/`, then the figures in `OUT/plots/`.

`rsmps study CASE_DIR [--spacing L0] [--end T] [--set KEY=VALUE ...] [--out DIR] [--threads N]
[--only NAME ...]`; `--set` overrides a key in every case, as for `rsmps run`.

- The case files (`*.toml` directly in CASE_DIR, sorted by name; `--only` keeps those whose stem
  is given) are all loaded and validated first, so a bad file stops the study before any run.
  `<stem>` below is the file's stem made a safe directory name (`rsmps.run_dir.dir_name`).
- Snapshots for the free-surface figures: a case whose `output.snapshot_interval` is 0 gets
  `DEFAULT_SNAPSHOT_INTERVAL` (`--snapshot-interval S` sets it for every case; 0 = none), and
  snapshots are kept for the last excitation period only (plus two intervals), where the
  figures look for the pressure peaks (at the seed's l0 = 5 mm one snapshot is ~9 MB).
- Resume: a case is skipped when `OUT/<stem>/results.h5` has status "completed" for the same
  resolved case (the /case JSON) and, if snapshots are wanted, particles.vtkhdf exists. A case
  whose `OUT/<stem>/checkpoint.h5` fits it (an interrupted run, or a completed one with an
  earlier end: `rsmps.checkpoint.check_case`) continues from the checkpoint, bitwise as a
  straight run would; anything else is run again from t = 0.
- A case failing with a SolverError does not stop the others; the study then ends with a
  StudyError naming the failed cases (after drawing the figures of the completed ones).
- Figures (rsmps.plots): per case `<stem>_pressure.png`, `<stem>_elevation.png`,
  `<stem>_snapshots.png`; for the sway + surge cases `phase_<probe>.png`.
- Analyses (`rsmps.studies.ANALYSES`, or those given): each one for which a run of one of its
  cases completed is printed and written to its file in OUT.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from rsmps.case import load_case
from rsmps.case_model import Case
from rsmps.checkpoint import check_case, read_checkpoint
from rsmps.errors import CaseError, RsmpsError, SolverError
from rsmps.run_dir import dir_name, replace_file
from rsmps.snapshots import FILE_NAME as PARTICLES_FILE
from rsmps.studies import ANALYSES, Analysis

DEFAULT_SNAPSHOT_INTERVAL = 0.02
"""s between snapshots for a case that sets none (0.02 s is ~1/54 of the seed's period)."""


class StudyError(RsmpsError):
    """Some cases of a study failed (the others completed)."""


@dataclass
class StudyResult:
    out_dir: Path
    ran: list[str] = field(default_factory=list)
    """stems run by this call"""
    skipped: list[str] = field(default_factory=list)
    """stems completed earlier for the same case"""
    failed: dict[str, str] = field(default_factory=dict)
    """stem -> error message"""
    plots: list[Path] = field(default_factory=list)


def case_files(case_dir: str | Path, only: list[str] | None = None) -> list[Path]:
    """The case files of `case_dir`, sorted, filtered by stem; CaseError if there are none."""
    case_dir = Path(case_dir)
    if not case_dir.is_dir():
        raise CaseError(f"{case_dir}: not a folder of case files")
    files = sorted(case_dir.glob("*.toml"))
    if not files:
        raise CaseError(f"{case_dir}: no case files (*.toml) in the folder")
    if only:
        stems = {f.stem for f in files}
        unknown = [n for n in only if n not in stems]
        if unknown:
            raise CaseError(
                f"{case_dir}: --only {', '.join(unknown)}: no such case; cases: "
                f"{', '.join(sorted(stems))}"
            )
        files = [f for f in files if f.stem in set(only)]
    return files


def default_out_dir(case_dir: str | Path) -> Path:
    return Path("runs") / f"study-{Path(case_dir).resolve().name}"


def snapshot_after(case: Case) -> float:
    """s: the start of the snapshot window, the last excitation period plus two intervals
    (0 without harmonic motion: snapshots over the whole run)."""
    from rsmps.plots import excitation_period

    period = excitation_period(json.loads(case.to_json()))
    if period is None:
        return 0.0
    return max(0.0, case.time.end - period - 2.0 * case.output.snapshot_interval)


def completed_earlier(run_dir: Path, case: Case) -> bool:
    """Whether `run_dir` holds a completed run of exactly `case` (and its snapshots, if any)."""
    path = run_dir / "results.h5"
    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            if str(f["run"].attrs.get("status", "")) != "completed":
                return False
            stored = json.loads(f["case"].asstr()[()])
    except (OSError, KeyError, ValueError):
        return False
    if stored != json.loads(case.to_json()):
        return False
    return case.output.snapshot_interval == 0 or (run_dir / PARTICLES_FILE).is_file()


def checkpoint_time(run_dir: Path, case: Case) -> float | None:
    """s: the time of `run_dir`'s checkpoint when a run of `case` can continue from it."""
    try:
        ckpt = read_checkpoint(run_dir)
        check_case(case, ckpt)
    except RsmpsError:
        return None
    return ckpt.time


def _say(text: str, progress: bool) -> None:
    if progress:
        print(f"rsmps: study: {text}", file=sys.stderr, flush=True)


def study(
    case_dir: str | Path,
    out_dir: str | Path | None = None,
    *,
    spacing: float | None = None,
    end: float | None = None,
    threads: int | None = None,
    only: list[str] | None = None,
    set: dict[str, object] | None = None,
    snapshot_interval: float | None = None,
    plots: bool = True,
    progress: bool = True,
    analyses: Sequence[Analysis] | None = None,
) -> StudyResult:
    """Run every case of `case_dir` into `out_dir/<stem>` (default runs/study-<dirname>),
    skipping those completed earlier, then draw the figures into `out_dir/plots` and run the
    `analyses` (default `rsmps.studies.ANALYSES`) that apply (module docstring). Raises
    CaseError before any run, PlotError when matplotlib is missing (checked before any run),
    StudyError when some cases failed."""
    from rsmps.run import run

    files = case_files(case_dir, only)
    out = Path(out_dir) if out_dir is not None else default_out_dir(case_dir)
    if snapshot_interval is not None and snapshot_interval < 0:
        raise CaseError(f"--snapshot-interval {snapshot_interval:g}: must be >= 0 s")
    if plots:
        from rsmps.plots import pyplot

        pyplot()
    cases: dict[str, Case] = {}
    for f in files:
        stem = dir_name(f.stem)
        if stem in cases:
            raise CaseError(
                f"{f}: its run directory {out / stem} is another case file's too; rename one"
            )
        case = load_case(f, spacing=spacing, end=end, set=set)
        interval = snapshot_interval
        if interval is None and case.output.snapshot_interval == 0:
            interval = DEFAULT_SNAPSHOT_INTERVAL
        if interval is not None:
            overrides = {**(set or {}), "output.snapshot_interval": interval}
            case = load_case(f, spacing=spacing, end=end, set=overrides)
        cases[stem] = case

    result = StudyResult(out_dir=out)
    for i, (stem, case) in enumerate(cases.items(), start=1):
        run_dir = out / stem
        if completed_earlier(run_dir, case):
            _say(f"[{i}/{len(cases)}] {stem}: completed earlier, skipped", progress)
            result.skipped.append(stem)
            continue
        resume_at = checkpoint_time(run_dir, case)
        start = "" if resume_at is None else f" (continued from t = {resume_at:g} s)"
        _say(f"[{i}/{len(cases)}] {stem}: {case.name}{start}", progress)
        try:
            r = run(
                case,
                run_dir,
                threads=threads,
                progress=progress,
                snapshot_after=snapshot_after(case),
                restart=resume_at is not None,
                overwrite=True,
            )
        except SolverError as e:
            _say(f"[{i}/{len(cases)}] {stem}: failed: {e}", progress)
            result.failed[stem] = " ".join(str(e).split())
            continue
        _say(f"[{i}/{len(cases)}] {stem}: {r.steps} steps in {r.wall_time:.1f} s", progress)
        result.ran.append(stem)

    if plots:
        result.plots = draw(out, [s for s in cases if s not in result.failed])
        _say(f"{len(result.plots)} figures in {out / 'plots'}", progress)
    done = [s for s in cases if s not in result.failed]
    for analysis in ANALYSES if analyses is None else analyses:
        if any(s in done for s in analysis.cases):
            text = analysis.report(out)
            path = out / analysis.file
            replace_file(path, (text + "\n").encode())
            _say(f"{analysis.name} in {path}:\n{text}", progress)
    if result.failed:
        names = ", ".join(f"{s} ({m})" for s, m in result.failed.items())
        raise StudyError(f"{len(result.failed)} of {len(cases)} cases failed: {names}")
    return result


def draw(out_dir: str | Path, stems: list[str]) -> list[Path]:
    """The study figures of the runs `out_dir/<stem>` into `out_dir/plots`."""
    from rsmps.plots import load_run, plot_phase_overlays, plot_run

    out = Path(out_dir)
    plots_dir = out / "plots"
    made: list[Path] = []
    runs = {}
    for stem in stems:
        made += plot_run(out / stem, plots_dir, prefix=f"{stem}_")
        runs[stem] = load_run(out / stem)
    made += plot_phase_overlays(runs, plots_dir)
    return made
