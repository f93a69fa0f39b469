"""Progress of a run as plain lines, for logs without a terminal (no Ray, no torch).

A progress bar needs a terminal; in a log file (``ray job logs``, a Tune trial, CI, a
``nohup`` run) it becomes noise. There the driver prints one rounded line per test
instead, at most one per ``every_s`` seconds::

    t=41,518/300,000 (13.8%) stage 1 | test 169.1 (best 169.1) | 86 steps/s | ETA 50m
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Iterable, TextIO

#: Default shortest interval between two progress lines, in seconds.
DEFAULT_EVERY_S = 30.0


def format_duration(seconds: float) -> str:
    """A short rounded duration: ``45s``, ``50m``, ``3h12m``, ``4d03h``."""
    s = max(0.0, float(seconds))
    if s < 90:
        return f"{s:.0f}s"
    minutes = int(round(s / 60))  # rounded first, so 59.9 minutes reads 1h00m, not 60m
    if minutes < 60:
        return f"{minutes}m"
    if minutes < 48 * 60:
        h, m = divmod(minutes, 60)
        return f"{h}h{m:02d}m"
    d, h = divmod(int(round(s / 3600)), 24)
    return f"{d}d{h:02d}h"


def _rate(x: float) -> str:
    # Whole steps/s are enough above 10; below, one decimal keeps a slow run readable.
    return f"{x:,.0f}" if x >= 10 else f"{x:.1f}"


def progress_line(t: int, total: int, stage: int, last_test: float | None, best_test: float | None,
                  steps_per_s: float | None) -> str:
    """One progress line.

    Args:
        t: environment steps taken so far.
        total: the step budget.
        stage: the controller's stage (1 or 2).
        last_test: the latest test's mean return (None before the first test).
        best_test: the best test mean return so far (None before the first test).
        steps_per_s: environment steps per second so far (None if not known yet).

    Returns:
        e.g. ``t=41,518/300,000 (13.8%) stage 1 | test 169.1 (best 169.1) | 86 steps/s | ETA 50m``.
    """
    # A run may end up to one episode past its budget: the share stops at 100%.
    pct = 100.0 * min(t, total) / total if total > 0 else 100.0
    test = "no test yet" if last_test is None else f"test {last_test:.1f} (best {best_test:.1f})"
    if steps_per_s is None or steps_per_s <= 0:
        speed, eta = "- steps/s", "ETA -"
    else:
        speed = f"{_rate(steps_per_s)} steps/s"
        eta = f"ETA {format_duration(max(0, total - t) / steps_per_s)}"
    return f"t={t:,}/{total:,} ({pct:.1f}%) stage {stage} | {test} | {speed} | {eta}"


class LineProgress:
    """Prints :func:`progress_line` after a batch of events that holds a test, at most
    once per ``every_s`` seconds (the last batch of the run always prints).

    Args:
        total: the step budget.
        t0: steps already taken when this driver started (a resumed run): the speed
            counts only this session's steps.
        every_s: shortest interval between two lines, in seconds.
        stream: where lines go (default stdout, beside the run's other messages).
        clock: seconds, monotonic (tests pass a fake one).
        history: events logged before (a resumed run): they set the best test so far.
    """

    def __init__(self, total: int, t0: int = 0, every_s: float = DEFAULT_EVERY_S, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, history: Iterable[dict] = ()):
        self.total, self.t0, self.every_s = int(total), int(t0), float(every_s)
        self.stream = stream
        self.clock = clock
        self.start = clock()
        self.last_print: float | None = None
        self.last_test: float | None = None
        self.best_test: float | None = None
        self._tests(history)

    def _tests(self, events: Iterable[dict]) -> bool:
        found = False
        for e in events:
            if e.get("kind") == "test":
                r = float(e["return_mean"])
                self.last_test = r
                self.best_test = r if self.best_test is None else max(self.best_test, r)
                found = True
        return found

    def update(self, events: Iterable[dict], t: int, stage: int, done: bool = False) -> str | None:
        """Take the events of one iteration and the state after it; print a line if a
        test came with them and ``every_s`` has passed since the last line, or if the run
        is done. Returns the line printed, or None."""
        tested = self._tests(events)
        now = self.clock()
        due = self.last_print is None or now - self.last_print >= self.every_s
        if not (done or (tested and due)):
            return None
        elapsed = now - self.start
        rate = (t - self.t0) / elapsed if elapsed > 0 and t > self.t0 else None
        line = progress_line(t, self.total, stage, self.last_test, self.best_test, rate)
        print(line, file=self.stream or sys.stdout, flush=True)
        self.last_print = now
        return line
