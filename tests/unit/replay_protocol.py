"""The common protocol of population methods (ERL-FAMILY-SPEC.md), replayed from an
event log: steps counted, the budget rule (the run stops at the first episode end at or
after the budget, in the middle of a generation if need be: a ``cut_by_budget``
generation, then one ``budget`` record), tests at the right points. Imports nothing from
terl_ray; used by the replay_<method>.py checkers."""

from __future__ import annotations

import math


class ReplayError(AssertionError):
    """The event log disagrees with the method's rules."""


def expect(cond: bool, msg: str, idx: int, ev: dict) -> None:
    if not cond:
        short = {k: v for k, v in ev.items() if not k.startswith("digests") and k not in ("draws", "member_returns")}
        raise ReplayError(f"event #{idx} {short!r}: {msg}")


def check_protocol(events: list[dict], total_steps: int, test_every: int, deployed, complete: bool = True,
                   also: tuple[str, int] | None = None) -> dict:
    """Steps, budget and tests. ``deployed(gen_record) -> (actor, individual)`` (or a list
    of them: a method that deploys several actors, like ERL-Re2, writes one test record
    each, in that order, at the same step) says what the tests after that generation must
    have tested. ``also`` = (name, individual): an actor tested at every test point but not
    deployed (ERL's and PDERL's RL agent), whose returns every test record carries as
    ``<name>_returns`` / ``<name>_return`` / ``<name>_individual``. Returns counts."""
    t = 0
    gen = -1
    last_gen = None
    next_test = test_every
    pending: list[int] = []
    last_test_t = None
    final = False
    n_tests = 0
    group: dict | None = None  # the test point being read: its step, generation, records so far
    budget = None  # the budget record, once read
    for idx, ev in enumerate(events):
        kind = ev.get("kind")
        if kind == "generation":
            expect(not pending, f"tests due at {pending} never ran", idx, ev)
            expect(not group or group["pos"] == len(group["want"]), "a test point misses a deployed actor", idx, ev)
            expect(t < total_steps, f"a generation started at t={t} >= total_steps", idx, ev)
            gen += 1
            expect(ev["generation"] == gen, f"generation {ev['generation']}, expected {gen}", idx, ev)
            expect(ev["t_start"] == t, f"t_start {ev['t_start']}, replay t {t}", idx, ev)
            steps = sum(ev["member_steps"]) + (ev["rl"]["steps"] if ev.get("rl") else 0)
            cut = bool(ev.get("cut_by_budget"))
            # A generation the budget cut has members that played nothing (0 steps).
            expect(all(isinstance(s, int) and (s > 0 or (cut and s == 0)) for s in ev["member_steps"]),
                   "steps must be positive", idx, ev)
            t += steps
            expect(ev["t"] == t, f"t = {ev['t']}, but t_start + every rollout's steps = {t}", idx, ev)
            expect(not cut or t >= total_steps, "a generation was cut before the budget", idx, ev)
            while t >= next_test:
                pending.append(next_test)
                next_test += test_every
            last_gen = ev
        elif kind == "budget":
            expect(budget is None, "a second budget record", idx, ev)
            expect(last_gen is not None and ev["generation"] == gen, "the budget record names another generation",
                   idx, ev)
            expect(ev["t"] == t and ev["total_steps"] == total_steps and t >= total_steps,
                   f"budget record at t={ev['t']} (replay {t}, budget {total_steps})", idx, ev)
            expect(ev["mid_generation"] == bool(last_gen.get("cut_by_budget")),
                   "mid_generation must say whether the last generation was cut", idx, ev)
            last = ev["last_episode_steps"]
            expect(isinstance(last, int) and last > 0 and t - last < total_steps,
                   f"the run ran past the episode that reached the budget (t={t}, last episode {last})", idx, ev)
            budget = ev
        elif kind == "test":
            expect(last_gen is not None, "a test before any generation", idx, ev)
            expect(t < total_steps or budget is not None, "a test after the budget, before its budget record", idx, ev)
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
            if also is not None:
                name, ind = also
                got = ev.get(f"{name}_returns")
                expect(ev.get(f"{name}_individual") == ind and isinstance(got, list) and len(got) == len(ev["returns"])
                       and isinstance(ev.get(f"{name}_return"), float)
                       and math.isclose(ev[f"{name}_return"], sum(got) / len(got), rel_tol=1e-9, abs_tol=1e-9),
                       f"the test of {name} (individual {ind}) is missing or not the mean of its returns", idx, ev)
            else:
                expect(not any(k_.endswith("_return") for k_ in ev), "a test of an actor the method does not name",
                       idx, ev)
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
    expect(t < total_steps or budget is not None, "the budget was reached but no budget record says so",
           len(events), end)
    if complete:
        expect(t >= total_steps, f"the log ends at t={t} < {total_steps}", len(events), end)
        expect(last_test_t == t, "no test at the final step", len(events), end)
    return {"t": t, "generations": gen + 1, "tests": n_tests,
            "mid_generation": bool(budget and budget["mid_generation"])}


def check_cut_generation(ev: dict, idx: int, asked: list[int], partial: list[float | None],
                         previous_champion: int | None, has_champion: bool = True) -> list[int]:
    """A generation the budget stopped during its evaluation (``cut_by_budget``): the
    episodes ran one at a time in job order (the members, then the RL agent), so the
    jobs before the one that reached the budget played all they were asked and the
    ones after it nothing; ``episodes_skipped`` counts the rest. The champion (if the
    method has one) is the fittest member when all were evaluated in full, else the
    last generation's champion, else (no generation before) the best mean over the
    episodes played (``partial``), member 0 if none played. Returns the episodes played
    per job (the RL agent's last, if it is a job: ``asked`` says)."""
    k = len(ev["member_returns"])
    counts = [len(r) for r in ev["member_returns"]]
    if len(asked) > k:
        counts.append(1 if ev.get("rl") else 0)
    j = 0
    while j < len(counts) and counts[j] == asked[j]:
        j += 1
    expect(j < len(counts), "a cut generation played every episode it asked", idx, ev)
    expect(counts[j] < asked[j] and all(c == 0 for c in counts[j + 1:]), f"episodes {counts} were not played "
           f"in job order (asked {asked})", idx, ev)
    expect(ev["episodes_skipped"] == sum(asked) - sum(counts), "episodes_skipped", idx, ev)
    expect(all((c > 0) == (s > 0) for c, s in zip(counts, ev["member_steps"])), "steps of the members that played",
           idx, ev)
    f = ev["fitness"]
    full = [counts[i] == asked[i] for i in range(k)]
    expect(all((f[i] is not None) == full[i] for i in range(k)), "a fitness exactly for the members evaluated in "
           "full", idx, ev)
    if has_champion:
        if all(full):
            want, src = f.index(max(f)), "generation"
        elif previous_champion is not None:
            want, src = previous_champion, "previous"
        else:
            vals = [(v, i) for i, v in enumerate(partial) if v is not None]
            best = max((v for v, _ in vals), default=None)
            want, src = (next(i for v, i in vals if v == best) if vals else 0), "partial"
        expect(ev["champion"] == want and ev["champion_from"] == src,
               f"champion {ev['champion']} ({ev['champion_from']}), replay {want} ({src})", idx, ev)
    return counts
