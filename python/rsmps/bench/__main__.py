"""`python -m rsmps.bench`: the benchmarks' command line (see rsmps.bench.cli)."""

from rsmps.bench.cli import main

raise SystemExit(main())
