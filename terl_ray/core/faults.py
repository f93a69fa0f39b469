"""Fault drills: event subscribers that break a run on purpose, at an exact event.

The failure-path tests use them, and so can a user who wants to see what a stop costs
before trusting a long run to a cluster. Each is a plain picklable callable: pass it to
``terl_ray.run.execute(..., coordinator_sinks=[...])`` and it runs inside the coordinator
actor, seeing every event as it is emitted (before the driver hears of it).
"""

from __future__ import annotations

import os
import signal
from typing import Any


class SignalOnEvent:
    """Send ``signum`` to process ``pid`` when the ``nth`` event of ``kind`` is emitted.

    With the driver's pid and SIGTERM (what ``ray job stop`` sends) or SIGINT (Ctrl-C) this
    stops a run in the middle of an iteration, deterministically; with SIGKILL the driver
    dies at that exact point.
    """

    def __init__(self, pid: int, kind: str, nth: int = 1, signum: int = signal.SIGTERM):
        if nth < 1:
            raise ValueError(f"nth = {nth} is invalid: count events from 1")
        self.pid, self.kind, self.nth, self.signum = int(pid), kind, int(nth), int(signum)
        self.seen = 0

    def __call__(self, rec: dict[str, Any]) -> None:
        if rec.get("kind") == self.kind:
            self.seen += 1
            if self.seen == self.nth:
                os.kill(self.pid, self.signum)
