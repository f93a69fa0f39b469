"""An independent replay of Algorithm 1's bookkeeping from an event log.

:func:`check_event_log` walks the events a coordinator emitted and re-derives, from the
``fitness`` and ``steps`` of each evaluation alone, everything the log claims: the stage,
index_list, B, L, e, b, copied_to_best, who trained and how many updates, when PSO and
tests were due, and when stage 2 began. It follows ``TERL-SPEC.md`` directly and imports
nothing from ``terl_ray``, so a bug in the controller cannot hide behind a shared helper.

It is plain Python and used by the unit tests and by the Ray integration tests::

    from tests.unit.replay import check_event_log, check_run_log
    summary = check_event_log(events, pop_size=..., total_steps=..., ratio=...,
                              learning_starts=..., pso_intervals=(10_000, 1_000),
                              test_every=5_000, copy_rule="population_best")
    summary = check_run_log(events, config)   # every setting from the run's config

Both readings of the stage-2 copy into b (``terl.copy_rule``) are replayed, as the spec's
"Ablations" section words them: ``population_best`` (the default) copies when i's new best
exceeds max(B) taken before the evaluation, then B[b] = B[i]; ``own_best`` copies whenever
i (not b) beats its own previous best B[i], then B[b] = max(B[b], B[i]).
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

#: Event kinds whose content the replay checks; other kinds (checkpoint, restore, ...)
#: carry no bookkeeping and are skipped.
CHECKED_KINDS = ("iteration", "evaluation", "pso", "test", "stage")

#: The spec's two readings of the stage-2 copy (written out here, not imported).
COPY_RULES = ("population_best", "own_best")


class ReplayError(AssertionError):
    """The event log disagrees with the spec's bookkeeping."""


def _b_from_log(values: Sequence[Any]) -> list[float]:
    return [-math.inf if v is None else float(v) for v in values]


def check_event_log(
    events: Iterable[dict],
    pop_size: int,
    total_steps: int,
    ratio: float,
    learning_starts: int,
    pso_intervals: Sequence[int],
    test_every: int,
    exact_training: bool = True,
    complete: bool = True,
    copy_rule: str = "population_best",
) -> dict:
    """Replay ``events`` against the spec and raise :class:`ReplayError` on any mismatch.

    Args:
        events: the event records in emission order (``wall_time`` and unknown keys ignored).
        pop_size, total_steps, ratio, learning_starts, test_every: the run's settings.
        pso_intervals: (stage-1 interval, stage-2 interval) in total environment steps.
        exact_training: True for the sequential schedule: ``trained``/``updates`` must be
            exactly the spec's, and each PSO/test event must follow the evaluation that
            made it due. False for the parallel schedule: ``trained`` is only checked to be
            None or the evaluated individual in stage 1 (None or b in stage 2), it must not
            be None once the iteration started with ``learning_starts`` steps in the buffer,
            and PSO/test events may come at the end of their iteration (PSO events due in
            one iteration may be merged into one; one test covers all the points due).
        complete: the log covers a whole run (t reached total_steps, final test present).
        copy_rule: the run's ``terl.copy_rule``, ``population_best`` or ``own_best``.

    Returns:
        A summary: counts of iterations, evaluations, PSO updates, tests, copies, updates,
        the final B, L, e, b, t, and the t at which stage 2 began (None if never).
    """
    if copy_rule not in COPY_RULES:
        raise ValueError(f"copy_rule must be one of {COPY_RULES}, got {copy_rule!r}")
    n = int(pop_size)
    interval = (int(pso_intervals[0]), int(pso_intervals[1]))

    # State of Algorithm 1 (spec: B starts at -inf, L at 0, e = b = 0).
    B = [-math.inf] * n
    L = [0] * n
    e = b = 0
    t = 0
    iteration = -1
    stage = None
    index_list: list[int] = []
    slot = 0
    iter_start_t = 0
    stage2_t = None
    stage_event_pending = False  # a stage event was seen, its iteration not yet
    # Pending PSO / tests (due but not yet seen in the log).
    steps_since_pso = 0
    next_test_t = int(test_every)
    pso_pending = 0  # strict mode: a due PSO not yet seen (0 or 1)
    pso_seen_this_iter = 0
    pso_due_this_iter = 0
    tests_pending: list[int] = []  # test points (multiples of test_every) due, not yet tested
    last_test_t = None
    final_test_seen = False
    summary = {"iterations": 0, "evaluations": 0, "pso": 0, "tests": 0, "copies": 0,
               "updates": 0, "improvements": 0, "trained_none": 0}

    def fail(msg: str, idx: int, ev: dict) -> None:
        raise ReplayError(f"event #{idx} {ev!r}: {msg}")

    def expect(cond: bool, msg: str, idx: int, ev: dict) -> None:
        if not cond:
            fail(msg, idx, ev)

    def close_iteration(idx: int, ev: dict) -> None:
        """Lines 26-27 and the end-of-iteration checks on deferred PSO/tests."""
        nonlocal e, pso_pending, pso_seen_this_iter, pso_due_this_iter
        if iteration < 0:
            return
        expect(not tests_pending, f"tests due at t={tests_pending} in iteration {iteration} never ran", idx, ev)
        if exact_training:
            expect(pso_pending == 0, f"a PSO update due in iteration {iteration} never ran", idx, ev)
        else:
            if pso_due_this_iter:
                expect(pso_seen_this_iter >= 1, f"PSO was due in iteration {iteration} but none ran", idx, ev)
            expect(pso_seen_this_iter <= pso_due_this_iter,
                   f"{pso_seen_this_iter} PSO updates in iteration {iteration}, only {pso_due_this_iter} due", idx, ev)
        pso_pending = pso_seen_this_iter = pso_due_this_iter = 0
        if L[e] > L[b] or stage == 2:
            e = b

    events = list(events)
    prev_kind = None  # kind of the previous checked event
    for idx, ev in enumerate(events):
        kind = ev.get("kind")
        if kind not in CHECKED_KINDS:
            continue
        done = t >= total_steps

        if kind == "stage":
            expect(stage2_t is None and not stage_event_pending, "stage 2 announced twice", idx, ev)
            expect(ev["stage"] == 2, "a stage event must announce stage 2", idx, ev)
            expect(ev["t"] == t, f"stage event at t={ev['t']}, replay t={t}", idx, ev)
            expect(slot >= len(index_list), "stage event in the middle of an iteration", idx, ev)
            expect(t >= ratio * total_steps, f"stage 2 announced at t={t} < ratio * total_steps", idx, ev)
            stage_event_pending = True

        elif kind == "iteration":
            expect(not done, f"iteration started at t={t} >= total_steps={total_steps}", idx, ev)
            expect(slot >= len(index_list), f"iteration {iteration} ended after {slot} of {len(index_list)} slots",
                   idx, ev)
            close_iteration(idx, ev)
            iteration += 1
            stage = 1 if t < ratio * total_steps else 2  # spec step 1
            if stage == 2 and stage2_t is None:
                expect(stage_event_pending, "first stage-2 iteration without a preceding stage event", idx, ev)
                stage2_t = t
            stage_event_pending = False
            index_list = [e] * n + list(range(n))  # spec step 2
            slot = 0
            iter_start_t = t
            summary["iterations"] += 1
            for key, want in (("iteration", iteration), ("stage", stage), ("t", t), ("e", e), ("b", b),
                              ("index_list", index_list)):
                expect(ev[key] == want, f"{key} = {ev[key]!r}, replay says {want!r}", idx, ev)

        elif kind == "evaluation":
            expect(iteration >= 0, "evaluation before any iteration", idx, ev)
            expect(not done, f"evaluation after the budget ran out (t={t})", idx, ev)
            expect(slot < len(index_list), f"more than {len(index_list)} evaluations in iteration {iteration}",
                   idx, ev)
            if exact_training:
                expect(pso_pending == 0, "a due PSO update did not follow its evaluation", idx, ev)
                expect(not tests_pending, "due tests did not follow their evaluation", idx, ev)
            i = index_list[slot]
            fitness, steps = float(ev["fitness"]), ev["steps"]
            expect(isinstance(steps, int) and steps >= 1, "steps must be a positive integer", idx, ev)
            # Spec step 3.
            t += steps
            L[i] += steps
            pop_best = max(B)  # before this evaluation's update (spec)
            copied = False
            if fitness > B[i]:
                summary["improvements"] += 1
                B[i] = fitness
                L[i] = 0
                e = i
                if stage == 1:
                    if B[i] > pop_best:
                        b = i
                elif i != b and copy_rule == "population_best":
                    if B[i] > pop_best:
                        copied = True
                        B[b] = B[i]
                elif i != b:  # own_best: i beat its own previous best
                    copied = True
                    B[b] = max(B[b], B[i])
            # b always holds the population's best fitness (stage 1: b moves to every new
            # best; stage 2: b receives every new best actor and its fitness; under
            # own_best b keeps the larger of its fitness and the copied one).
            assert B[b] == max(B), "replay invariant B[b] == max(B) broken (checker bug)"
            for key, want in (("iteration", iteration), ("slot", slot), ("stage", stage), ("individual", i),
                              ("t", t), ("L", L), ("e", e), ("b", b), ("copied_to_best", copied)):
                expect(ev[key] == want, f"{key} = {ev[key]!r}, replay says {want!r}", idx, ev)
            expect(_b_from_log(ev["B"]) == B, f"B = {ev['B']!r}, replay says {B!r}", idx, ev)
            # Training: stage 1 trains i, stage 2 trains b, `steps` updates once the buffer
            # (which holds every step taken so far, capacity >= learning_starts) holds
            # learning_starts transitions.
            trained, updates = ev["trained"], ev["updates"]
            expect(updates == (steps if trained is not None else 0),
                   f"updates = {updates!r} with trained = {trained!r}: must be steps ({steps}) or 0", idx, ev)
            if exact_training:
                want_trained = (i if stage == 1 else b) if t >= learning_starts else None
                expect(trained == want_trained, f"trained = {trained!r}, replay says {want_trained!r}", idx, ev)
            else:
                allowed = i if stage == 1 else b
                expect(trained in (None, allowed), f"trained = {trained!r}: must be None or {allowed}", idx, ev)
                if iter_start_t >= learning_starts:
                    expect(trained == allowed,
                           f"trained is None although the buffer held {iter_start_t} >= learning_starts", idx, ev)
            summary["evaluations"] += 1
            summary["copies"] += copied
            summary["updates"] += updates
            summary["trained_none"] += trained is None
            # PSO: interval in total steps since the last PSO update, checked after every
            # evaluation; tests: every test_every total steps.
            steps_since_pso += steps
            if steps_since_pso >= interval[stage - 1]:
                steps_since_pso = 0
                pso_pending += 1
                pso_due_this_iter += 1
            while t >= next_test_t:
                tests_pending.append(next_test_t)
                next_test_t += test_every
            slot += 1

        elif kind == "pso":
            expect(iteration >= 0, "PSO before any iteration", idx, ev)
            if exact_training:
                expect(pso_pending == 1 and prev_kind == "evaluation",
                       "PSO update that does not directly follow the evaluation that made it due", idx, ev)
                pso_pending = 0
            else:
                expect(pso_seen_this_iter < pso_due_this_iter, "PSO update that was not due", idx, ev)
            pso_seen_this_iter += 1
            expect(ev["t"] == t, f"PSO at t={ev['t']}, replay t={t}", idx, ev)
            expect(ev["stage"] == stage, f"PSO stage {ev['stage']}, replay stage {stage}", idx, ev)
            expect(ev["gbest"] == b, f"PSO gbest {ev['gbest']}, replay b = {b}", idx, ev)
            summary["pso"] += 1

        elif kind == "test":
            expect(not final_test_seen, "test after the final test", idx, ev)
            # Every test is recorded at the step count when it ran; `due_t` lists the test
            # points (multiples of test_every) it stands for, all those due by then.
            expect(ev["t"] == t, f"test recorded at t={ev['t']}, it ran at replay t={t}", idx, ev)
            expect("tested_at_t" not in ev, "tested_at_t is gone: t is when the test ran", idx, ev)
            expect(ev["individual"] == b, f"test of {ev['individual']}, replay b = {b}", idx, ev)
            expect(ev.get("stage", stage) == stage, f"test stage {ev.get('stage')}, replay stage {stage}", idx, ev)
            rets = [float(x) for x in ev["returns"]]
            expect(len(rets) >= 1, "a test needs at least one return", idx, ev)
            expect(math.isclose(ev["return_mean"], sum(rets) / len(rets), rel_tol=1e-9, abs_tol=1e-9),
                   "return_mean is not the mean of returns", idx, ev)
            if ev.get("final"):
                expect(done, "final test before the budget ran out", idx, ev)
                expect(not tests_pending, "final test while scheduled tests were still due", idx, ev)
                expect(last_test_t != t, "final test repeats a test taken at the same t", idx, ev)
                expect(not ev.get("due_t"), "the final test stands for no test point", idx, ev)
                final_test_seen = True
            else:
                expect(bool(tests_pending), f"test at t={ev['t']} that was not due", idx, ev)
                expect(ev.get("due_t") == tests_pending,
                       f"test stands for points {ev.get('due_t')}, the points due are {tests_pending}", idx, ev)
                tests_pending = []
            last_test_t = t
            summary["tests"] += 1
        prev_kind = kind

    end_ev = {"kind": "<end of log>"}
    expect(not stage_event_pending, "stage event without a following stage-2 iteration", len(events), end_ev)
    close_iteration(len(events), end_ev)  # the coordinator ends the last iteration too
    if complete:
        expect(t >= total_steps, f"log ends at t={t} < total_steps={total_steps}", len(events), end_ev)
        expect(last_test_t == t, f"no test at the final t={t}", len(events), end_ev)
    if ratio >= 1.0:
        expect(stage2_t is None, "stage 2 ran with ratio 1.0", len(events), end_ev)
    summary.update(B=list(B), L=list(L), e=e, b=b, t=t, stage2_t=stage2_t)
    return summary


def check_run_log(events: Iterable[dict], config: Any, exact_training: bool | None = None,
                  complete: bool = True) -> dict:
    """:func:`check_event_log` with every setting read from the run's config: a RunConfig,
    or its dict (``config.yaml`` of a run folder; every section present). A config without ``terl.copy_rule``
    (written before the field existed) is ``population_best``. ``exact_training`` defaults
    to the schedule's: strict for ``sequential``, relaxed for ``parallel``."""
    if not isinstance(config, dict):  # a RunConfig: its fields as a dict, without importing terl_ray
        config = {k: (vars(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in vars(config).items()}
    terl, td3, pso = config["terl"], config["td3"], config["pso"]
    if exact_training is None:
        exact_training = config["schedule"] == "sequential"
    return check_event_log(
        events, pop_size=terl["pop_size"], total_steps=config["total_steps"], ratio=terl["ratio"],
        learning_starts=td3["learning_starts"], pso_intervals=(pso["interval_stage1"], pso["interval_stage2"]),
        test_every=terl["test_every"], exact_training=exact_training, complete=complete,
        copy_rule=terl.get("copy_rule", "population_best"),
    )


__all__ = ["COPY_RULES", "ReplayError", "check_event_log", "check_run_log"]
