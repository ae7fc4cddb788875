"""`python -m rsmps`: the command line (see rsmps.cli)."""

from rsmps.cli import main

raise SystemExit(main())
