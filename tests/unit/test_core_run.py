"""In-process TERL runs (no Ray): determinism, checkpoint/resume, replay of the event log.

Budgets are tiny: Pendulum-v1 (200-step episodes), 2 individuals (an iteration is 4
episodes = 800 steps), 32-32 networks. PSO intervals are shortened so that PSO runs in
both stages.
"""

from __future__ import annotations

import json

import pytest

from terl_ray.algorithms.config import run_config
from terl_ray.loops.coordinator import Coordinator, LocalPopulation, run_local
from terl_ray.core.checkpoints import list_checkpoints

from .replay import check_event_log

BASE = {
    "env": "Pendulum-v1",
    "total_steps": 2400,
    "seed": 0,
    "schedule": "sequential",
    "terl.pop_size": 2,
    "terl.ratio": 0.25,  # stage 1 for the iteration at t = 0, stage 2 from t = 800
    "terl.test_every": 1000,
    "terl.test_episodes": 2,
    "td3.learning_starts": 400,
    "td3.hidden_sizes": [32, 32],
    "td3.batch_size": 32,
    "td3.buffer_capacity": 100_000,
    "pso.interval_stage1": 600,
    "pso.interval_stage2": 400,
    "checkpoint_every": 800,
    "keep_checkpoints": 3,
}


def cfg_of(**over):
    return run_config(**{**BASE, **over})


def strip(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events]


def replay(events, cfg, exact=True, complete=True):
    return check_event_log(
        events, cfg.terl.pop_size, cfg.total_steps, cfg.terl.ratio, cfg.td3.learning_starts,
        (cfg.pso.interval_stage1, cfg.pso.interval_stage2), cfg.terl.test_every,
        exact_training=exact, complete=complete, copy_rule=cfg.terl.copy_rule,
    )


def new_coordinator(cfg):
    return Coordinator(cfg, LocalPopulation(cfg))


@pytest.fixture(scope="module")
def seq_run(tmp_path_factory):
    """The straight sequential run, with checkpoints every 800 steps."""
    cfg = cfg_of()
    coord = new_coordinator(cfg)
    ev = coord.run(run_dir=tmp_path_factory.mktemp("straight"))
    return cfg, coord, ev


# --------------------------------------------------------------------------- (a) determinism


def test_same_seed_same_log_different_seed_different(seq_run, tmp_path):
    cfg, _, ev = seq_run
    again = new_coordinator(cfg).run(run_dir=tmp_path / "again")
    assert strip(again) == strip(ev)
    _, other = run_local(cfg_of(seed=1), until_t=800)  # one iteration is enough to differ
    assert strip(other) != strip(ev[: len(other)])
    fit = [e["fitness"] for e in ev if e["kind"] == "evaluation"]
    other_fit = [e["fitness"] for e in other if e["kind"] == "evaluation"]
    assert all(a != b for a, b in zip(fit, other_fit))


def test_log_is_plain_json_and_replays(seq_run):
    cfg, coord, ev = seq_run
    json.dumps(ev, allow_nan=False)  # -inf written as null, no NaN
    s = replay(strip(ev), cfg)
    assert s["t"] == coord.ctrl.t >= cfg.total_steps
    assert s["B"] == coord.ctrl.B and s["b"] == coord.ctrl.b and s["e"] == coord.ctrl.e
    assert s["pso"] >= 3 and s["tests"] >= 3 and s["stage2_t"] == 800
    assert sum(e["kind"] == "checkpoint" for e in ev) == 3  # 800, 1600 and the end
    # Every trained update happened: the individuals' counters add up to the log's.
    pop = coord.pop
    assert sum(ind.updates_done for ind in pop.individuals) == s["updates"] > 0
    assert sum(ind.env_steps for ind in pop.individuals) == s["t"] == pop.buffer.size
    # Stage 2: only b keeps a critic.
    assert [ind.learner.critic is not None for ind in pop.individuals] == [i == s["b"] for i in range(2)]
    # The first evaluation improves from -inf on all-negative Pendulum returns.
    first = next(e for e in ev if e["kind"] == "evaluation")
    assert first["fitness"] < 0 and first["B"][0] == first["fitness"] and first["B"][1] is None
    final = [e for e in ev if e["kind"] == "test"][-1]
    assert final["t"] == s["t"] and final["individual"] == s["b"]


# --------------------------------------------------------------------------- (b) resume


def test_resume_from_checkpoint_equals_straight_run(seq_run, tmp_path):
    cfg, _, full = seq_run
    first = new_coordinator(cfg)
    part = first.run(until_t=1600, run_dir=tmp_path)
    assert first.ctrl.t == 1600 and not first.done
    ckpts = list_checkpoints(tmp_path)
    assert [c.name for c in ckpts] == [f"step_{800:010d}", f"step_{1600:010d}"]
    # From t=800: before stage 2 began (its stage event and the critic release come after
    # the resume), and the events logged after that checkpoint are redone.
    # From t=1600 (the latest): in stage 2, critics of non-best individuals released.
    for ckpt, t in zip(ckpts, (800, 1600)):
        second = new_coordinator(cfg)
        second.load_checkpoint(ckpt)
        assert second.ctrl.t == t
        n = second.num_events
        assert part[n - 1]["kind"] == "checkpoint" and part[n - 1]["t"] == t
        rest = second.run(run_dir=tmp_path / f"from_{t}")
        # The resumed run says once, before anything else, where it resumed from.
        marks = [e for e in rest if e["kind"] == "resumed"]
        assert len(marks) == 1 and rest[0] is marks[0] and marks[0]["t"] == t
        assert strip(part[:n] + rest[1:]) == strip(full)
        replay(strip(part[:n] + rest), cfg)


# --------------------------------------------------------------------------- (c) replay on other schedules


def test_parallel_schedule_replays():
    cfg = cfg_of(schedule="parallel", total_steps=3200, checkpoint_every=0, **{"terl.ratio": 0.5})
    coord, ev = run_local(cfg)
    s = replay(strip(ev), cfg, exact=False)
    assert s["t"] == coord.ctrl.t and s["stage2_t"] == 1600
    evals = [e for e in ev if e["kind"] == "evaluation"]
    assert any(e["trained"] is not None for e in evals if e["stage"] == 1)


def test_ratio_zero_exploitation_only():
    cfg = cfg_of(total_steps=1600, **{"terl.ratio": 0.0})
    coord, ev = run_local(cfg)
    s = replay(strip(ev), cfg)
    assert s["stage2_t"] == 0
    assert ev[0]["kind"] == "stage" and ev[1]["kind"] == "iteration" and ev[1]["stage"] == 2
    evals = [e for e in ev if e["kind"] == "evaluation"]
    assert {e["b"] for e in evals} == {0}
    assert {e["trained"] for e in evals if e["trained"] is not None} == {0}
    assert coord.pop.individuals[1].learner.critic is None and coord.pop.individuals[0].learner.critic is not None


def test_stage2_threads_apply_from_stage_2_only():
    """resources.stage2_threads: b trains with that many torch threads from the stage event
    on (in-process the count is the process's); the log equals one at td3.torch_threads."""
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        seen = []
        cfg = cfg_of(total_steps=1600, **{"resources.stage2_threads": 2})
        coord = new_coordinator(cfg)
        ev = []
        while not coord.done:
            ev += coord.run_iteration()
            seen.append((coord.ctrl.stage, torch.get_num_threads()))
        assert (1, 1) in seen and (2, 2) in seen and (1, 2) not in seen and (2, 1) not in seen
        assert coord.b_threads == 2
        torch.set_num_threads(1)
        _, plain = run_local(cfg_of(total_steps=1600))
        assert strip(ev) == strip(plain[: len(ev)])
    finally:
        torch.set_num_threads(before)


def test_ratio_one_exploration_only():
    cfg = cfg_of(total_steps=1600, **{"terl.ratio": 1.0})
    coord, ev = run_local(cfg)
    s = replay(strip(ev), cfg)
    assert s["stage2_t"] is None and not any(e["kind"] == "stage" for e in ev)
    evals = [e for e in ev if e["kind"] == "evaluation"]
    assert all(e["stage"] == 1 for e in evals)
    assert all(e["trained"] in (None, e["individual"]) for e in evals)
    assert all(ind.learner.critic is not None for ind in coord.pop.individuals)


# --------------------------------------------------------------------------- (d) learning check


@pytest.mark.slow
def test_terl_learns_pendulum():
    cfg = run_config(**{
        "env": "Pendulum-v1", "total_steps": 8000, "seed": 0, "schedule": "sequential",
        "terl.pop_size": 2, "td3.learning_starts": 1000,
    })
    coord, ev = run_local(cfg)
    replay(strip(ev), cfg)
    tests = [e for e in ev if e["kind"] == "test"]
    final = tests[-1]["return_mean"]
    print(f"\nTERL Pendulum-v1, 8000 steps: test returns {[round(e['return_mean'], 1) for e in tests]}")
    assert final > -800, f"final test return {final:.1f} is not clearly above a random policy (~-1200)"
