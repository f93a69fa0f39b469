"""Tests that read the networks, not only the log: every PSO move, stage-2 copy and
training block of a real in-process run is checked against the actors' weights and
update counters (a reversed copy, PSO applied to b, or training the wrong individual
would pass the log replay but fails here)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from terl_ray.algorithms.config import run_config
from terl_ray.loops.coordinator import Coordinator, LocalPopulation


class JournalPopulation(LocalPopulation):
    """A LocalPopulation that journals every call with the actors' weights and update
    counters before and after it."""

    def __init__(self, cfg, journal):
        super().__init__(cfg)
        self.journal = journal

    def snap(self):
        return {"x": [ind.learner.get_actor_flat() for ind in self.individuals],
                "updates": [ind.updates_done for ind in self.individuals]}

    def submit(self, target, method, *args):
        before = self.snap()
        h = super().submit(target, method, *args)
        self.journal.append(("call", target, method, before, self.snap()))
        return h


def journal_run(schedule, **over):
    # Seed 2 makes two stage-2 copies into b (checked below, so a change that loses them
    # fails loudly rather than testing nothing).
    base = {"env": "Pendulum-v1", "total_steps": 3200, "seed": 2, "schedule": schedule,
            "terl.pop_size": 3, "terl.ratio": 0.25, "terl.test_every": 800, "terl.test_episodes": 1,
            "td3.learning_starts": 400, "td3.hidden_sizes": [16, 16], "td3.batch_size": 16,
            "pso.interval_stage1": 600, "pso.interval_stage2": 200, "checkpoint_every": 0}
    cfg = run_config(**{**base, **over})
    journal: list = []
    pop = JournalPopulation(cfg, journal)
    coord = Coordinator(cfg, pop)

    def sink(rec):  # with the PSO generator's state and velocities as of this event
        journal.append(("event", rec, copy.deepcopy(coord.pso_rng.bit_generator.state),
                        None if coord.velocities is None else [v.copy() for v in coord.velocities]))

    coord.sinks.append(sink)
    coord.run()
    return cfg, journal


def segments(journal):
    """(event, calls since the previous event, PSO state at the previous event)."""
    calls, prev_state = [], None
    for item in journal:
        if item[0] == "call":
            calls.append(item)
        else:
            yield item[1], calls, prev_state
            calls, prev_state = [], (item[2], item[3])


def expected_pso(xs, vels, b, rng_state, w, c1, c2):
    """TERL-SPEC's PSO, written out: v = w v + c1 r1 (x - x) + c2 r2 (g - x), x += v, for
    every i != b in index order, r1 then r2 drawn U(0, 1) per parameter (float32)."""
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    out = []
    for i, x in enumerate(xs):
        if i == b:
            out.append(x)
            continue
        v = vels[i] if vels is not None else np.zeros_like(x)
        r1 = rng.random(x.shape, dtype=np.float32)
        r2 = rng.random(x.shape, dtype=np.float32)
        out.append(x + (w * v + c1 * r1 * (x - x) + c2 * r2 * (xs[b] - x)).astype(np.float32))
    return out


@pytest.mark.parametrize("schedule", ["sequential", "parallel"])
def test_pso_copy_and_training_act_on_the_right_networks(schedule):
    cfg, journal = journal_run(schedule)
    n = cfg.terl.pop_size
    seen = {"pso": 0, "copy": 0, "trained": 0}
    for ev, calls, prev in segments(journal):
        if ev["kind"] == "pso":
            b = ev["gbest"]
            before, after = calls[0][3], calls[-1][4]
            want = expected_pso(before["x"], prev[1], b, prev[0], cfg.pso.w, cfg.pso.c1, cfg.pso.c2)
            for i in range(n):
                np.testing.assert_allclose(after["x"][i], want[i], rtol=0, atol=1e-6, err_msg=f"actor {i}")
            np.testing.assert_array_equal(after["x"][b], before["x"][b])  # b itself never moves
            assert any(not np.array_equal(after["x"][i], before["x"][i]) for i in range(n) if i != b)
            assert after["updates"] == before["updates"]
            seen["pso"] += 1
        elif ev["kind"] == "evaluation":
            i, b = ev["individual"], ev["b"]
            if ev["copied_to_best"]:
                (copy_call,) = [c for c in calls if c[2] == "set_actor"]
                assert copy_call[1] == b
                np.testing.assert_array_equal(copy_call[4]["x"][b], copy_call[3]["x"][i])  # b now holds i's actor
                np.testing.assert_array_equal(copy_call[4]["x"][i], copy_call[3]["x"][i])  # and i keeps it
                seen["copy"] += 1
            else:
                assert not [c for c in calls if c[2] == "set_actor"]
            if calls and schedule == "sequential":  # (parallel stage 1: the next test)
                grew = [calls[-1][4]["updates"][j] - calls[0][3]["updates"][j] for j in range(n)]
                want = [ev["updates"] if j == ev["trained"] else 0 for j in range(n)]
                assert grew == want, (ev, grew)
                seen["trained"] += ev["trained"] is not None
    assert seen["pso"] >= 2 and seen["copy"] >= 1 and (schedule == "parallel" or seen["trained"] >= 5)


def test_parallel_iteration_trains_exactly_the_individuals_the_log_names():
    cfg, journal = journal_run("parallel")
    n = cfg.terl.pop_size
    # Walk iterations: the run_slot calls of a stage-1 iteration come before its evaluation
    # events; their update deltas must add up to what the events say, per individual.
    pending, booked = [0] * n, [0] * n
    for item in journal:
        if item[0] == "call" and item[2] == "run_slot":
            j = item[1]
            pending[j] += item[4]["updates"][j] - item[3]["updates"][j]
        elif item[0] == "event" and item[1]["kind"] == "evaluation" and item[1]["stage"] == 1:
            if item[1]["trained"] is not None:
                booked[item[1]["trained"]] += item[1]["updates"]
        elif item[0] == "event" and item[1]["kind"] == "iteration":
            assert pending == booked, (pending, booked)
    assert pending == booked and sum(booked) > 0
