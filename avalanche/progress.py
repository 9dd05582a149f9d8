"""Progress on stderr for the commands: a one-line bar that redraws itself, or stage notes.

Both write only when stderr is a terminal (and ``quiet`` is false), so logs
and pipes stay clean.
"""
from __future__ import annotations

import sys
import time

__all__ = ["Progress", "note", "enabled"]


def enabled(quiet: bool = False) -> bool:
    """Whether progress is shown: stderr is a terminal and ``quiet`` is false."""
    return not quiet and sys.stderr.isatty()


def note(text: str, quiet: bool = False) -> None:
    """One line of progress (a stage that starts) on stderr, when :func:`enabled`."""
    if enabled(quiet):
        print(text, file=sys.stderr, flush=True)


class Progress:
    """A one-line progress display on stderr, redrawn in place.

    With a ``total`` (> 0) it is a bar with the fraction done and the time
    left; without one (``total=0``: a ramp or a loop of unknown length) it
    shows ``extra`` and the time elapsed.
    """

    def __init__(self, total, label, quiet=False):
        self.total, self.label = total, label
        self.enabled = enabled(quiet)
        self.t0 = time.perf_counter()
        self.done = 0  # a counter for callers that step the bar themselves
        self._drawn = False
        self._first = None  # (time, fraction) of the first update: the rate is measured from there

    def _left(self, now, frac):
        """The time left at the rate since the first update (which may include a first compilation)."""
        t1, f1 = self._first
        if frac <= f1 or now <= t1:
            return "left      ? s"
        return f"left {(now - t1) / (frac - f1) * (1 - frac):6.0f} s"

    def __call__(self, done, extra=""):
        if not self.enabled:
            return
        now = time.perf_counter()
        el = now - self.t0
        if self.total:
            frac = min(1.0, done / self.total)
            if self._first is None:
                self._first = (now, frac)
            left = self._left(now, frac)
            line = f"{self.label} [{'#' * int(30 * frac):<30}] {100 * frac:5.1f}% {extra} {left}"
        else:
            line = f"{self.label}: {extra} ({el:.0f} s)"
        sys.stderr.write("\r" + line + " \x1b[K")
        sys.stderr.flush()
        self._drawn = True

    def close(self):
        """End the line (once; later calls do nothing)."""
        if self.enabled and self._drawn:
            sys.stderr.write("\n")
            sys.stderr.flush()
        self._drawn = False
