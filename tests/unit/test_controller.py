"""TwoStageController on scripted fitness sequences (Algorithm 1 with the spec's fixes).

Expected values are worked out by hand in each test from TERL-SPEC.md; the random
sequences at the end are cross-checked against the independent replay in ``replay.py``.
"""

from __future__ import annotations

import copy
import json
import math
import random

import pytest

from terl_ray.algorithms.terl import TwoStageController, outcome_event

from .replay import ReplayError, check_event_log

INF = math.inf


def make(n=2, total=10_000, ratio=0.5, ls=0, pso=(10_000, 1_000), test_every=5_000):
    return TwoStageController(n, total, ratio=ratio, learning_starts=ls, pso_interval_stage1=pso[0],
                              pso_interval_stage2=pso[1], test_every=test_every)


def run_iteration(c, fitnesses, steps=100):
    """Begin an iteration, feed one fitness per slot, end it. Returns (iteration record, outcomes)."""
    rec = c.begin_iteration()
    outs = []
    for f in fitnesses:
        assert c.has_next()
        s = steps(len(outs)) if callable(steps) else steps
        outs.append(c.record(f, s))
        if outs[-1].done:
            break
    if not outs or not outs[-1].done:
        assert not c.has_next()
    c.end_iteration()
    return rec, outs


def drive_log(c, fitness_of, steps_of, test_episodes=2):
    """Drive the controller to the end like the sequential coordinator; return the event log."""
    ev = []
    last_test_t = None
    k = 0
    while not c.done:
        rec = c.begin_iteration()
        if rec.pop("entered_stage2"):
            ev.append({"kind": "stage", "t": c.t, "stage": 2})
        ev.append(rec)
        while c.has_next():
            i = c.next_individual()
            out = c.record(fitness_of(k, i), steps_of(k, i))
            k += 1
            ev.append(outcome_event(out))
            if out.pso_due:
                ev.append({"kind": "pso", "t": c.t, "stage": c.stage, "gbest": c.b})
            if out.test_points:
                rets = [float(-k), float(-k - 1)][:test_episodes]
                ev.append({"kind": "test", "t": c.t, "stage": c.stage, "individual": c.b, "returns": rets,
                           "return_mean": sum(rets) / len(rets), "due_t": list(out.test_points)})
                last_test_t = c.t
            if out.done:
                break
        c.end_iteration()
    if last_test_t != c.t:
        ev.append({"kind": "test", "t": c.t, "stage": c.stage, "individual": c.b, "returns": [0.0],
                   "return_mean": 0.0, "final": True})
    return ev


# --------------------------------------------------------------------------- stage 1


def test_all_negative_returns_improve_from_minus_inf_and_move_b():
    c = make(n=3, total=100_000, ratio=1.0)
    rec, outs = run_iteration(c, [-500.0, -600.0, -700.0, -550.0, -300.0, -900.0])
    assert rec["index_list"] == [0, 0, 0, 0, 1, 2]
    o = outs[0]  # first evaluation of 0: -500 > -inf
    assert o.improved and o.B == [-500.0, -INF, -INF] and o.L == [0, 0, 0] and o.e == 0 and o.b == 0
    assert [o.L[0] for o in outs[:4]] == [0, 100, 200, 300]  # no further improvement of 0
    assert all(not o.improved for o in outs[1:4])
    o = outs[4]  # individual 1: -300 > -inf and > pop_best (-500) -> b moves
    assert o.improved and o.B == [-500.0, -300.0, -INF] and o.b == 1 and o.e == 1 and o.L == [300, 0, 0]
    assert not o.copied_to_best
    o = outs[5]  # individual 2: -900 improves its own B (-inf) but not the population's
    assert o.improved and o.B == [-500.0, -300.0, -900.0] and o.e == 2 and o.b == 1
    # End: L[e]=L[2]=0 is not > L[b]=L[1]=0, so e stays 2.
    assert c.e == 2 and c.b == 1
    assert c.begin_iteration()["index_list"] == [2, 2, 2, 0, 1, 2]


def test_new_best_in_stage1_moves_b_and_trains_the_evaluated_individual():
    c = make(n=2, ratio=1.0)
    _, outs = run_iteration(c, [10.0, 5.0, 5.0, 20.0])
    assert [o.individual for o in outs] == [0, 0, 0, 1]
    assert [o.b for o in outs] == [0, 0, 0, 1]
    assert [o.trained for o in outs] == [0, 0, 0, 1]  # stage 1 trains i (ls = 0)
    assert [o.updates for o in outs] == [100] * 4
    assert outs[-1].B == [10.0, 20.0]
    assert not any(o.copied_to_best for o in outs)


def test_pop_best_is_taken_before_the_update():
    # A new best that only equals the old maximum does not move b; strictly above does.
    c = make(n=2, ratio=1.0)
    _, outs = run_iteration(c, [10.0, 1.0, 1.0, 10.0])
    assert outs[-1].improved and outs[-1].b == 0 and outs[-1].e == 1
    c = make(n=2, ratio=1.0)
    _, outs = run_iteration(c, [10.0, 1.0, 1.0, 10.5])
    assert outs[-1].b == 1


def test_end_iteration_swaps_e_to_b_only_when_L_e_exceeds_L_b():
    c = make(n=2, total=100_000, ratio=1.0)
    run_iteration(c, [10.0, 5.0, 5.0, 1.0])  # L = [200, 0], e = 1, b = 0
    assert (c.e, c.b, c.L) == (1, 0, [200, 0])
    rec, _ = run_iteration(c, [0.0, 0.0, 0.0, 0.0])  # index_list [1, 1, 0, 1]: L = [300, 300]
    assert rec["index_list"] == [1, 1, 0, 1]
    assert c.L == [300, 300] and c.e == 1  # a tie does not swap
    run_iteration(c, [0.0, 0.0, 0.0, 0.0])  # L = [400, 600]: 600 > 400 -> e = b
    assert c.L == [400, 600] and c.e == 0
    assert c.begin_iteration()["index_list"] == [0, 0, 0, 1]


def test_index_list_is_e_n_times_then_everyone():
    c = make(n=3, ratio=1.0)
    run_iteration(c, [1.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # e = 2 = b
    assert c.e == 2
    rec = c.begin_iteration()
    assert rec["index_list"] == [2, 2, 2, 0, 1, 2]
    assert [c.next_individual()] == [2]


# --------------------------------------------------------------------------- stage 2


def _into_stage2(n=3):
    # ratio * total = 600: iteration 0 (t=0) is stage 1 and takes 6 * 100 = 600 steps.
    c = make(n=n, total=100_000, ratio=0.006)
    run_iteration(c, [5.0, 1.0, 1.0, 1.0, 8.0, 2.0])  # b = 1 (8.0), e = 2
    assert (c.b, c.e, c.B) == (1, 2, [5.0, 8.0, 2.0])
    return c


def test_better_individual_in_stage2_is_copied_into_b():
    c = _into_stage2()
    rec = c.begin_iteration()
    assert rec["stage"] == 2 and rec["entered_stage2"] and rec["index_list"] == [2, 2, 2, 0, 1, 2]
    o = c.record(3.0, 100)  # 2 improves (3 > 2) but not past pop_best 8: no copy
    assert o.improved and not o.copied_to_best and o.B == [5.0, 8.0, 3.0] and o.e == 2 and o.b == 1
    assert o.trained == 1  # stage 2 trains b
    o = c.record(9.5, 100)  # 2 beats the population: its actor goes into b, B[b] = B[i]
    assert o.copied_to_best and o.B == [5.0, 9.5, 9.5] and o.b == 1 and o.e == 2 and o.trained == 1
    assert o.L[2] == 0
    o = c.record(7.0, 100)  # no improvement for 2 any more (9.5)
    assert not o.improved and not o.copied_to_best
    o = c.record(9.6, 100)  # 0 beats 9.5: copied into b again
    assert o.individual == 0 and o.copied_to_best and o.B == [9.6, 9.6, 9.5] and o.b == 1
    o = c.record(9.7, 100)  # b itself improves: nothing to copy, b unchanged
    assert o.individual == 1 and o.improved and not o.copied_to_best and o.B == [9.6, 9.7, 9.5] and o.b == 1
    o = c.record(1.0, 100)
    assert o.b == 1 and all(x.trained == 1 for x in [o])
    c.end_iteration()
    assert c.e == 1  # stage 2: e = b always


def test_stage_switch_at_ratio_times_total_and_fixed_for_an_iteration():
    c = make(n=2, total=1000, ratio=0.3)  # switch once t >= 300
    rec, outs = run_iteration(c, [1.0, 1.0, 1.0, 1.0])
    assert rec["stage"] == 1 and not rec["entered_stage2"]
    assert [o.stage for o in outs] == [1, 1, 1, 1]  # t passes 300 mid-iteration: still stage 1
    assert c.t == 400
    rec, outs = run_iteration(c, [1.0, 1.0, 1.0, 1.0])
    assert rec["stage"] == 2 and rec["entered_stage2"] and rec["t"] == 400
    rec = c.begin_iteration()
    assert rec["stage"] == 2 and not rec["entered_stage2"]


def test_stage_switch_exactly_at_the_boundary():
    c = make(n=1, total=1000, ratio=0.4)  # index_list has 2 slots of 100 steps
    stages = []
    while c.t < 600:
        rec, _ = run_iteration(c, [1.0, 1.0])
        stages.append((rec["t"], rec["stage"]))
    assert stages == [(0, 1), (200, 1), (400, 2)]  # 400 = 0.4 * 1000 is stage 2


def test_ratio_zero_is_stage2_from_the_start_with_b_zero():
    c = make(n=2, ratio=0.0)
    rec = c.begin_iteration()
    assert rec["stage"] == 2 and rec["entered_stage2"] and rec["b"] == 0
    o = c.record(-10.0, 100)  # b = 0 improves from -inf: nothing to copy
    assert o.improved and not o.copied_to_best and o.b == 0 and o.trained == 0
    c.record(-20.0, 100)
    c.record(-30.0, 100)
    o = c.record(-5.0, 100)  # individual 1 beats b: copied, b stays 0
    assert o.individual == 1 and o.copied_to_best and o.B == [-5.0, -5.0] and o.b == 0 and o.trained == 0
    c.end_iteration()
    assert c.e == 0


def test_ratio_one_never_enters_stage2():
    c = make(n=2, total=2000, ratio=1.0)
    stages = set()
    while not c.done:
        rec, outs = run_iteration(c, [float(k) for k in range(4)])
        assert not rec["entered_stage2"]
        stages |= {o.stage for o in outs}
    assert stages == {1}


# --------------------------------------------------------------------------- schedule


def test_pso_due_counts_steps_since_last_pso_checked_after_every_evaluation():
    c = make(n=2, total=100_000, ratio=1.0, pso=(1000, 250))
    dues = []
    for _ in range(3):
        _, outs = run_iteration(c, [0.0] * 4, steps=300)
        dues += [o.t for o in outs if o.pso_due]
    # 300-step evaluations: due once 1000 steps accumulated since the last PSO:
    # 1200 (4 evals), then 2400, 3600: not at 2000 / 3000 (multiples of t).
    assert dues == [1200, 2400, 3600]


def test_pso_interval_stage1_and_stage2_defaults():
    c = TwoStageController(5, 40_000, ratio=0.25, learning_starts=0)
    dues = []
    while not c.done:
        c.begin_iteration()
        while c.has_next():
            o = c.record(0.0, 1000)
            if o.pso_due:
                dues.append((o.stage, o.t))
        c.end_iteration()
    # Stage 1 (iteration 0 at t=0, 10 episodes of 1000 steps): PSO at 10,000.
    # Stage 2 from t=10,000: every 1,000 steps.
    assert dues == [(1, 10_000)] + [(2, t) for t in range(11_000, 40_001, 1000)]


def test_pso_counter_carries_over_the_stage_switch():
    c = make(n=1, total=10_000, ratio=0.04, pso=(1000, 500))  # 2 slots/iteration
    _, outs = run_iteration(c, [0.0, 0.0], steps=300)  # stage 1, 600 steps since PSO, none due
    assert not any(o.pso_due for o in outs)
    _, outs = run_iteration(c, [0.0, 0.0], steps=300)  # stage 2: 900 >= 500 at once, then 300
    assert [o.pso_due for o in outs] == [True, False]


def test_tests_due_every_test_every_steps():
    c = make(n=1, total=100_000, ratio=1.0, test_every=500)
    got = []
    for _ in range(3):
        _, outs = run_iteration(c, [0.0, 0.0], steps=300)
        got += [(o.t, o.test_points) for o in outs]
    assert got == [(300, []), (600, [500]), (900, []), (1200, [1000]), (1500, [1500]), (1800, [])]
    _, outs = run_iteration(c, [0.0, 0.0], steps=1200)  # 3000 crosses 2000, 2500, 3000
    assert [(o.t, o.test_points, o.tests_due) for o in outs] == [(3000, [2000, 2500, 3000], 3),
                                                                  (4200, [3500, 4000], 2)]


def test_learning_starts_gates_updates():
    c = make(n=2, ratio=1.0, ls=250)
    _, outs = run_iteration(c, [0.0] * 4)
    assert [(o.t, o.trained, o.updates) for o in outs] == [(100, None, 0), (200, None, 0), (300, 0, 100),
                                                          (400, 1, 100)]


def test_run_stops_when_budget_reached_mid_iteration():
    c = make(n=2, total=250, ratio=1.0)
    rec = c.begin_iteration()
    outs = [c.record(0.0, 100), c.record(0.0, 100), c.record(0.0, 100)]
    assert [o.done for o in outs] == [False, False, True] and c.done
    assert not c.has_next()
    with pytest.raises(RuntimeError):
        c.record(0.0, 100)
    c.end_iteration()
    with pytest.raises(RuntimeError):
        c.begin_iteration()
    assert rec["index_list"] == [0, 0, 0, 1]


def test_begin_iteration_refuses_while_slots_remain():
    c = make(n=2)
    c.begin_iteration()
    c.record(0.0, 10)
    with pytest.raises(RuntimeError):
        c.begin_iteration()


def test_invalid_arguments():
    with pytest.raises(ValueError):
        TwoStageController(0, 100)
    with pytest.raises(ValueError):
        TwoStageController(2, 100, ratio=1.5)


# --------------------------------------------------------------------------- checkpoints


def _continue(c, fits, steps=100):
    outs = []
    for f in fits:
        if not c.has_next():
            c.end_iteration()
            c.begin_iteration()
        outs.append(c.record(f, steps))
    return outs


@pytest.mark.parametrize("via_json", [True, False])
def test_state_round_trip_continues_identically(via_json):
    c = make(n=3, total=5000, ratio=0.3, ls=200, pso=(700, 300), test_every=450)
    rng = random.Random(3)
    _continue(c, [rng.uniform(-100, 0) for _ in range(10)])  # mid-iteration 1, stage 1
    s = c.state()
    if via_json:
        s = json.loads(json.dumps(s))
    assert s["B"].count(None) == sum(math.isinf(x) for x in c.B)
    d = TwoStageController.from_state(s)
    fits = [rng.uniform(-100, 10) for _ in range(30)]
    assert _continue(c, fits) == _continue(d, fits)
    assert c.state() == d.state()


def test_state_is_a_snapshot():
    c = make(n=2)
    c.begin_iteration()
    c.record(1.0, 100)
    s = c.state()
    frozen = copy.deepcopy(s)
    c.record(2.0, 100)
    c.record(3.0, 100)
    assert s == frozen  # later records do not leak into an earlier snapshot


# --------------------------------------------------------------------------- replay cross-check


@pytest.mark.parametrize("seed", range(12))
def test_random_sequences_match_the_independent_replay(seed):
    rng = random.Random(seed)
    n = rng.randint(1, 4)
    total = rng.randint(500, 4000)
    ratio = rng.choice([0.0, 1.0, rng.random()])
    ls = rng.choice([0, rng.randint(0, total)])
    pso = (rng.randint(50, 1500), rng.randint(20, 500))
    test_every = rng.randint(80, 1200)
    c = make(n=n, total=total, ratio=ratio, ls=ls, pso=pso, test_every=test_every)
    # Few distinct values (ties) and negative returns, episode lengths vary.
    ev = drive_log(c, lambda k, i: float(rng.choice([-50, -20, -10, -5, -1, 0, rng.uniform(-60, 5)])),
                   lambda k, i: rng.randint(5, 120))
    s = check_event_log(ev, n, total, ratio, ls, pso, test_every)
    assert s["t"] == c.t and s["B"] == c.B and s["L"] == c.L and s["b"] == c.b and s["e"] == c.e


def _log(test_every=500):
    c = make(n=3, total=3000, ratio=0.4, ls=300, pso=(600, 200), test_every=test_every)
    rng = random.Random(7)
    ev = drive_log(c, lambda k, i: rng.uniform(-100, 0) + k, lambda k, i: 100)
    args = (3, 3000, 0.4, 300, (600, 200), test_every)
    s = check_event_log(ev, *args)
    assert s["copies"] > 0 and s["pso"] > 0 and s["stage2_t"] is not None and s["trained_none"] > 0
    return ev, args


def _first(ev, pred):
    return next(k for k, x in enumerate(ev) if pred(x))


@pytest.mark.parametrize(
    "mutation",
    [
        "B", "L", "b", "e", "copied", "trained", "updates", "index_list", "stage_ev", "drop_pso",
        "drop_test", "extra_pso", "pso_gbest", "swap_eval", "iter_stage", "test_individual", "drop_final",
    ],
)
def test_replay_rejects_corrupted_logs(mutation):
    ev, args = _log()
    ev = copy.deepcopy(ev)
    evals = [k for k, x in enumerate(ev) if x["kind"] == "evaluation"]
    k = evals[len(evals) // 2]
    if mutation == "B":
        ev[k]["B"][ev[k]["individual"]] = 1e9
    elif mutation == "L":
        ev[k]["L"][0] += 1
    elif mutation == "b":
        ev[k]["b"] = (ev[k]["b"] + 1) % 3
    elif mutation == "e":
        ev[k]["e"] = (ev[k]["e"] + 1) % 3
    elif mutation == "copied":
        k = _first(ev, lambda x: x.get("copied_to_best"))
        ev[k]["copied_to_best"] = False
    elif mutation == "trained":
        k = _first(ev, lambda x: x["kind"] == "evaluation" and x["stage"] == 2)
        ev[k]["trained"] = ev[k]["individual"] if ev[k]["individual"] != ev[k]["b"] else (ev[k]["b"] + 1) % 3
    elif mutation == "updates":
        k = _first(ev, lambda x: x["kind"] == "evaluation" and x["trained"] is not None)
        ev[k]["updates"] -= 1
    elif mutation == "index_list":
        k = _first(ev, lambda x: x["kind"] == "iteration" and x["iteration"] == 1)
        ev[k]["index_list"] = list(reversed(ev[k]["index_list"]))
    elif mutation == "stage_ev":
        del ev[_first(ev, lambda x: x["kind"] == "stage")]
    elif mutation == "drop_pso":
        del ev[_first(ev, lambda x: x["kind"] == "pso")]
    elif mutation == "drop_test":
        del ev[_first(ev, lambda x: x["kind"] == "test")]
    elif mutation == "extra_pso":
        k = _first(ev, lambda x: x["kind"] == "pso")
        ev.insert(k, dict(ev[k]))
    elif mutation == "pso_gbest":
        k = _first(ev, lambda x: x["kind"] == "pso")
        ev[k]["gbest"] = (ev[k]["gbest"] + 1) % 3
    elif mutation == "swap_eval":
        ev[evals[1]], ev[evals[2]] = ev[evals[2]], ev[evals[1]]
    elif mutation == "iter_stage":
        k = _first(ev, lambda x: x["kind"] == "iteration" and x["stage"] == 2)
        ev[k]["stage"] = 1
    elif mutation == "test_individual":
        k = _first(ev, lambda x: x["kind"] == "test")
        ev[k]["individual"] = (ev[k]["individual"] + 1) % 3
    elif mutation == "drop_final":
        assert ev[-1]["kind"] == "test"
        ev.pop()
    with pytest.raises(ReplayError):
        check_event_log(ev, *args)


def test_replay_non_exact_mode_accepts_deferred_pso_and_tests_but_not_wrong_trained():
    ev, args = _log(test_every=250)  # an iteration (600 steps) crosses two test points
    # Move every stage-1 PSO/test event to the end of its iteration, like the parallel
    # schedule, and drop training in one stage-1 slot whose iteration began before
    # learning_starts.
    out, held = [], []
    for x in ev:
        if x["kind"] in ("iteration", "stage") or (x["kind"] == "evaluation" and x["stage"] == 2):
            out += held
            held = []
        if x["kind"] in ("pso", "test") and x["stage"] == 1:
            held.append(x)
            continue
        out.append(x)
    out += held
    # A deferred PSO or test carries the t at which it ran; tests deferred to the same
    # point merge into one that stands for all their points (as the coordinator writes them).
    t, merged = 0, []
    for x in out:
        if x["kind"] == "evaluation":
            t = x["t"]
        elif x["kind"] in ("pso", "test"):
            moved = x["t"] != t
            x["t"] = t
            if x["kind"] == "test" and moved and merged and merged[-1]["kind"] == "test" and merged[-1]["t"] == t:
                merged[-1]["due_t"] += x["due_t"]
                continue
        merged.append(x)
    out = merged
    assert any(x["kind"] == "test" and len(x.get("due_t", [])) > 1 for x in out)
    assert out != ev
    with pytest.raises(ReplayError):
        check_event_log(out, *args)  # strict mode refuses deferred events
    k = _first(out, lambda x: x["kind"] == "evaluation" and x["iteration"] == 0 and x["trained"] is not None)
    out[k]["trained"], out[k]["updates"] = None, 0
    check_event_log(out, *args, exact_training=False)
    bad = copy.deepcopy(out)
    k = _first(bad, lambda x: len(x.get("due_t", [])) > 1)
    bad[k]["t"] = bad[k]["due_t"][0]  # labelled at its first due point instead of when it ran
    with pytest.raises(ReplayError):
        check_event_log(bad, *args, exact_training=False)
    bad = copy.deepcopy(out)
    k = _first(bad, lambda x: len(x.get("due_t", [])) > 1)
    bad[k]["due_t"] = bad[k]["due_t"][:1]  # a test point left out
    with pytest.raises(ReplayError):
        check_event_log(bad, *args, exact_training=False)
    bad = copy.deepcopy(out)
    k = _first(bad, lambda x: x["kind"] == "evaluation" and x["stage"] == 1 and x["trained"] is not None)
    bad[k]["trained"] = (bad[k]["individual"] + 1) % 3
    with pytest.raises(ReplayError):
        check_event_log(bad, *args, exact_training=False)
    bad = copy.deepcopy(out)
    k = _first(bad, lambda x: x["kind"] == "evaluation" and x["stage"] == 1 and x["iteration"] >= 1
               and x["trained"] is not None)
    bad[k]["trained"], bad[k]["updates"] = None, 0  # iteration began with t >= learning_starts
    with pytest.raises(ReplayError):
        check_event_log(bad, *args, exact_training=False)
