"""The progress line of a run on stderr.

One line, rewritten in place on a terminal (a new line every `NO_TTY_INTERVAL` s of wall time
when stderr is a file or a pipe): simulated time out of the end time, steps per second of wall
time, the PCG iterations and final relative residual of the last step, the particle count and
the estimated time to the end:

    t = 0.120/0.500 s   812.3 steps/s  PCG   18 it  res 4.1e-09  12,345 particles  ETA 0:00:02

`verbose` prints every chunk's line on a line of its own, with the step number, the Courant
number and the surface and enclosed particle counts of the last step, and notes such as
the snapshots written. Disabled, it prints nothing.
"""

from __future__ import annotations

import math
from typing import IO, Any

NO_TTY_INTERVAL = 10.0
"""s of wall time between progress lines when stderr is not a terminal (and not verbose)."""


def clock(seconds: float) -> str:
    """`seconds` as h:mm:ss."""
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """The status line of one run; `update` after every chunk of the run loop."""

    def __init__(
        self,
        end: float,
        stream: IO[str],
        enabled: bool = True,
        verbose: bool = False,
        t0: float = 0.0,
    ) -> None:
        """`t0`: the simulated time the run (or its restart) starts from, s."""
        self.end = end
        self.t0 = t0
        self.stream = stream
        self.enabled = enabled
        self.verbose = enabled and verbose
        self.tty = enabled and not self.verbose and _isatty(stream)
        self.last_print = -math.inf
        self._open_line = False

    def line(self, t: float, steps: int, wall: float, particles: int, last: dict[str, Any]) -> str:
        """The text of the status line after `steps` steps in `wall` s since `t0`; `last` is
        `Simulation.last_step_stats()` (or {})."""
        rate = steps / wall if wall > 0 else 0.0
        eta = (self.end - t) * wall / (t - self.t0) if t > self.t0 else math.inf
        width = len(f"{self.end:.3f}")
        pcg = int(last.get("pcg_iterations", 0))
        residual = last.get("pcg_residual")
        res = f"  res {float(residual):.1e}" if residual is not None and steps > 0 else ""
        text = (
            f"t = {t:{width}.3f}/{self.end:.3f} s  {rate:7.1f} steps/s  PCG {pcg:4d} it{res}  "
            f"{particles:,} particles  ETA {clock(eta) if math.isfinite(eta) else '?'}"
        )
        if self.verbose:
            extra = [f"step {steps:,}"]
            if "courant" in last:
                extra.append(f"Courant {float(last['courant']):.3g}")
            if "surface_particles" in last:
                extra.append(f"surface {int(last['surface_particles']):,}")
            if "enclosed_particles" in last:
                extra.append(f"enclosed {int(last['enclosed_particles']):,}")
            text += "  (" + ", ".join(extra) + ")"
        return text

    def update(self, sim: Any, steps: int, wall: float, final: bool = False) -> None:
        """Show the state of `sim` after `steps` steps and `wall` s of wall time."""
        if not self.enabled:
            return
        if not (self.tty or self.verbose or final) and wall - self.last_print < NO_TTY_INTERVAL:
            return
        self.last_print = wall
        last = dict(sim.last_step_stats()) if int(sim.step_count) > 0 else {}
        text = self.line(float(sim.time), steps, wall, int(sim.n_particles), last)
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
            self._open_line = not final
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def note(self, text: str) -> None:
        """A line of detail (verbose only)."""
        if self.verbose:
            self.stream.write(f"rsmps: {text}\n")
            self.stream.flush()


def _isatty(stream: IO[str]) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
