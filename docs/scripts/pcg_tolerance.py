"""Effect of the PCG tolerance on probe pressures (docs/performance.md).

Runs one case at several relative-residual tolerances and compares every pressure probe with the
run at the tightest one: the largest and the RMS difference over the run, against the probe's
RMS signal, and the mean PCG iterations per step.

    .venv/bin/python docs/scripts/pcg_tolerance.py cases/sway_2d.toml --end 1.0
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import h5py
import numpy as np
import rsmps


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("case", type=Path)
    p.add_argument("--end", type=float, default=1.0)
    p.add_argument("--spacing", type=float)
    p.add_argument("--tolerances", default="1e-10,1e-8,1e-7,1e-6,1e-5")
    args = p.parse_args()
    tols = [float(t) for t in args.tolerances.split(",")]
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for tol in tols:
            case = rsmps.load_case(
                args.case,
                end=args.end,
                spacing=args.spacing,
                set={"solver.pcg_tolerance": tol},
            )
            res = rsmps.run(case, Path(tmp) / f"t{tol:g}", progress=False)
            names = [pr.name for pr in case.probes if pr.kind == "pressure"]
            values = np.stack([res.probe(n)[1] for n in names], axis=1)
            with h5py.File(res.results, "r") as f:
                it = np.asarray(f["run/pcg_iterations"]).mean()
            runs[tol] = (names, values, it)
    ref_tol = min(tols)
    names, ref, _ = runs[ref_tol]
    scale = np.sqrt((ref**2).mean(axis=0))
    print(f"{args.case} to t = {args.end} s; reference tolerance {ref_tol:g}")
    print(f"probes {', '.join(names)}; RMS signal {np.round(scale, 1)} Pa")
    for tol in tols:
        _, v, it = runs[tol]
        d = v - ref
        print(
            f"  tol {tol:7.0e}: PCG {it:5.1f} it/step; max |dp| {np.abs(d).max():8.2f} Pa, "
            f"RMS dp / RMS p {100 * np.sqrt((d**2).mean()) / scale.mean():6.3f} %"
        )


if __name__ == "__main__":
    main()
