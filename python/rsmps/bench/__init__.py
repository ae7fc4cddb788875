"""The performance benchmarks: `python -m rsmps.bench [B1] [B2] [B3] [options]`.

Benchmarks (default: B1 B2), defined in `rsmps.bench.cases`:

- **B1**: cases/dam_break_2d.toml as is (2D Koshizuka & Oka dam break, l0 = 0.146/50), 1,000 steps.
- **B2**: cases/seed/seed_case1_sway.toml at l0 = 10 mm, 200 steps.
- **B3**: cases/seed/seed_case1_sway.toml at its own l0 = 5 mm (the paper's resolution), 20 steps.

For each benchmark the particles and the `Simulation` are built (timed apart, as set-up), a few
warm-up steps are run and not counted, then the measured steps are run with one `advance_to`
(`rsmps.bench.measure`). Reported per benchmark (`rsmps.bench.report`): machine (and its vector
loops), threads, case, particles by kind, steps, wall seconds, seconds per step, particle-steps
per second, mean PCG iterations per step, time by phase (from the core's cumulative
`stats()["seconds"]`; "other" is wall time outside the core's timed phases: the end-of-step
checks and the bindings), peak memory and set-up time. B2 also measures the speed-up from one
thread to all (`--scaling N`): N steps on each after the measured ones, alternately, so that
both counts see the same minutes of the machine.

Peak memory is the process's peak resident set (`getrusage` `ru_maxrss`), so every benchmark
runs in a fresh subprocess (`python -m rsmps.bench --one B2 ...`); the top-level command
(`rsmps.bench.cli`) only spawns those and gathers their results. `--json PATH` writes every
figure as JSON.

All figures are measurements of one machine at one moment: other load on the machine, its
clock and its memory change them. There is no pass or fail here; nothing asserts on a timing.
"""
