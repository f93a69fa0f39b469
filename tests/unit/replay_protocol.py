"""The common protocol of population methods (ERL-FAMILY-SPEC.md), replayed from an
event log: steps counted, the budget rule, tests at the right points. Imports nothing
from terl_ray; used by replay_erl.py and replay_cemrl.py."""

from __future__ import annotations

import math


class ReplayError(AssertionError):
    """The event log disagrees with the method's rules."""


def expect(cond: bool, msg: str, idx: int, ev: dict) -> None:
    if not cond:
        short = {k: v for k, v in ev.items() if not k.startswith("digests") and k not in ("draws", "member_returns")}
        raise ReplayError(f"event #{idx} {short!r}: {msg}")


def check_protocol(events: list[dict], total_steps: int, test_every: int, deployed, complete: bool = True) -> dict:
    """Steps, budget and tests. ``deployed(gen_record) -> (actor, individual)`` (or a list
    of them: a method that deploys several actors, like ERL-Re2, writes one test record
    each, in that order, at the same step) says what the tests after that generation must
    have tested. Returns counts."""
    t = 0
    gen = -1
    last_gen = None
    next_test = test_every
    pending: list[int] = []
    last_test_t = None
    final = False
    n_tests = 0
    group: dict | None = None  # the test point being read: its step, generation, records so far
    for idx, ev in enumerate(events):
        kind = ev.get("kind")
        if kind == "generation":
            expect(not pending, f"tests due at {pending} never ran", idx, ev)
            expect(not group or group["pos"] == len(group["want"]), "a test point misses a deployed actor", idx, ev)
            expect(t < total_steps, f"a generation started at t={t} >= total_steps", idx, ev)
            gen += 1
            expect(ev["generation"] == gen, f"generation {ev['generation']}, expected {gen}", idx, ev)
            expect(ev["t_start"] == t, f"t_start {ev['t_start']}, replay t {t}", idx, ev)
            steps = sum(ev["member_steps"]) + (ev["rl"]["steps"] if "rl" in ev else 0)
            expect(all(isinstance(s, int) and s > 0 for s in ev["member_steps"]), "steps must be positive", idx, ev)
            t += steps
            expect(ev["t"] == t, f"t = {ev['t']}, but t_start + every rollout's steps = {t}", idx, ev)
            while t >= next_test:
                pending.append(next_test)
                next_test += test_every
            last_gen = ev
        elif kind == "test":
            expect(last_gen is not None, "a test before any generation", idx, ev)
            expect(ev["t"] == t, f"test at t={ev['t']}, it ran at t={t}", idx, ev)
            want = deployed(last_gen)
            want = want if isinstance(want, list) else [want]
            if group and group["pos"] < len(want) and group["t"] == t and group["gen"] == gen:
                pos = group["pos"]  # the next actor of the same test point
                expect(ev.get("due_t") == group["due"] and bool(ev.get("final")) == group["final"],
                       "the records of one test point stand for different points", idx, ev)
            else:
                expect(not group or group["pos"] == len(group["want"]), "a test point misses a deployed actor", idx, ev)
                expect(not final, "a test after the final test", idx, ev)
                pos = 0
                group = {"t": t, "gen": gen, "due": ev.get("due_t"), "final": bool(ev.get("final")), "pos": 0,
                         "want": want}
            group["pos"] = pos + 1
            actor, ind = want[pos]
            expect(ev["actor"] == actor and ev["individual"] == ind,
                   f"tested {ev['actor']} {ev['individual']}, should be {actor} {ind}", idx, ev)
            expect(ev["generation"] == gen, "test of the wrong generation", idx, ev)
            expect(math.isclose(ev["return_mean"], sum(ev["returns"]) / len(ev["returns"]), rel_tol=1e-9, abs_tol=1e-9),
                   "return_mean is not the mean", idx, ev)
            if pos:
                n_tests += 1
                continue
            if ev.get("final"):
                expect(t >= total_steps and not pending and last_test_t != t and not ev.get("due_t"),
                       "a final test must come at the end, once, standing for no point", idx, ev)
                final = True
            else:
                expect(ev.get("due_t") == pending, f"test stands for {ev.get('due_t')}, due were {pending}", idx, ev)
                pending = []
            last_test_t = t
            n_tests += 1
    end = {"kind": "<end of log>"}
    expect(not group or group["pos"] == len(group["want"]), "the last test point misses a deployed actor", len(events), end)
    expect(not pending, f"tests due at {pending} never ran", len(events), end)
    if complete:
        expect(t >= total_steps, f"the log ends at t={t} < {total_steps}", len(events), end)
        expect(last_test_t == t, "no test at the final step", len(events), end)
    return {"t": t, "generations": gen + 1, "tests": n_tests}
