"""`python -m rsmps` and the `rsmps` command: the command line (see rsmps.cli), imported here
so that Ctrl-C while it loads ends with one line, not a traceback."""

from __future__ import annotations

import signal
import sys


def main() -> int:
    try:
        from rsmps.cli import main as cli_main
    except KeyboardInterrupt:
        print("rsmps: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    return cli_main()


if __name__ == "__main__":
    raise SystemExit(main())
