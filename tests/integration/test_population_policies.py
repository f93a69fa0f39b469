"""Policy files of the population methods (ERL, CEM-RL, PDERL, ERL-Re2): what their tests
ran, played back bit for bit, and kept across a stop and a resume.

Tiny in-process runs (``terl_ray.train(local=True)``) on Pendulum-v1: 200-step episodes,
small networks, populations of 4.
"""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from tests.tiers import one_fast

import terl_ray
from terl_ray.core.outputs import read_events

COMMON = dict(env="Pendulum-v1", seed=1, checkpoint_every=1000, keep_checkpoints=5,
              td3={"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32},
              terl={"test_every": 700, "test_episodes": 2})
OVER = {
    "erl": {"erl": {"pop_size": 4, "synch_period": 2}},
    "cemrl": {"cemrl": {"pop_size": 4}},
    "pderl": {"pderl": {"pop_size": 4, "synch_period": 2, "genetic_memory": 600, "distil_epochs": 2}},
    "erl-re2": {"erl_re2": {"pop_size": 4, "encoder_sizes": [32, 24], "critic_sizes": [32, 32],
                            "pevfa_sizes": [32, 32], "pr": 8, "batch_size": 32, "train_min_buffer": 500,
                            "time_steps": 50, "synch_period": 2}},
}
ALGOS = list(OVER)
#: Budgets: three rounds of tests each (ERL-Re2 trains far more per step: a shorter run).
STEPS = {"erl": 3000, "cemrl": 3000, "pderl": 3000, "erl-re2": 1800}
#: What each method's tests run (the ``actor`` field of its test records).
DEPLOYED = {"erl": {"champion"}, "cemrl": {"mu"}, "pderl": {"champion"}, "erl-re2": {"champion", "rl"}}


@pytest.fixture(scope="module", params=one_fast(ALGOS, "cemrl"))
def run(request, tmp_path_factory):
    algo = request.param
    out = tmp_path_factory.mktemp(algo.replace("-", "_")) / "run"
    result = terl_ray.train(algo=algo, total_steps=STEPS[algo], **COMMON, **OVER[algo], out=str(out), local=True,
                            verbose=False)
    return algo, result, [e for e in read_events(out / "events.jsonl") if e["kind"] == "test"]


def test_policy_files_hold_the_deployed_actors(run):
    algo, result, tests = run
    final, best = result.policy, result.policy_best
    assert final is not None and best is not None, "a population run writes policy.pt and policy_best.pt"
    assert final.info["algo"] == best.info["algo"] == algo
    assert {e["actor"] for e in tests} == DEPLOYED[algo]
    # ERL-Re2's encoder + head files have a format of their own (an older reader refuses them).
    import torch

    raw = torch.load(result.run_dir / "policy.pt", weights_only=True)
    assert (raw["format"], final.arch) == (("terl_ray.core.policy/2", "encoder_head") if algo == "erl-re2"
                                           else ("terl_ray.core.policy/1", "mlp"))
    # policy.pt: the best-testing actor of the final round of tests (ERL-Re2 tests two).
    t_end = tests[-1]["t"]
    last_round = [e for e in tests if e["t"] == t_end]
    top = max(last_round, key=lambda e: e["return_mean"])
    assert final.info["which"] == "final" and final.info["t"] == t_end == result.summary["steps_taken"]
    assert (final.info["deployed"], final.info["individual"]) == (top["actor"], top["individual"])
    assert final.info["return_mean"] == pytest.approx(top["return_mean"])
    # policy_best.pt: the test with the highest return in the whole log (first one on a tie).
    i = int(np.argmax([e["return_mean"] for e in tests]))
    assert best.info["which"] == "best" and best.info["t"] == tests[i]["t"]
    assert (best.info["deployed"], best.info["individual"]) == (tests[i]["actor"], tests[i]["individual"])
    assert best.info["return_mean"] == pytest.approx(tests[i]["return_mean"])


@pytest.mark.parametrize("which", ["final", "best"])
def test_playing_a_policy_file_gives_its_test_returns(run, which):
    """Every test runs on individual 0's test env, seeded once; each episode's reset
    continues its generator and Pendulum's steps draw nothing from it. Playing the policy
    for as many episodes as all the tests before its own, then its own, on an env with
    that seed puts its episodes on exactly the test's initial states: the returns are
    equal, not close, only if the file holds the very actor that test ran (for ERL-Re2:
    the encoder and head, through their own network code)."""
    from terl_ray.core.envs import make_env
    from terl_ray.loops.generations import TEST_INDIVIDUAL
    from terl_ray.loops.individual import individual_seeds
    from terl_ray.play import run_episodes

    algo, result, tests = run
    pol = result.policy if which == "final" else result.policy_best
    j = next(k for k, e in enumerate(tests) if e["t"] == pol.info["t"] and e["actor"] == pol.info["deployed"])
    earlier = sum(len(e["returns"]) for e in tests[:j])
    seed = individual_seeds(result.config.seed, TEST_INDIVIDUAL)["test_env"]
    k = len(tests[j]["returns"])
    returns = run_episodes(pol, make_env("Pendulum-v1", seed), earlier + k)
    assert returns[earlier:] == tests[j]["returns"]


def test_final_policy_is_the_best_of_the_last_round_of_tests():
    """GenerationLoop.final_policy with a method that deploys two actors (as ERL-Re2
    does): right after a round, the one that tested best; between rounds, the first."""
    from types import SimpleNamespace

    from terl_ray.loops.generations import GenerationLoop

    a, b = np.zeros(3, np.float32), np.ones(3, np.float32)
    method = SimpleNamespace(generation=4, deployed=lambda: [("champion", 2, a), ("rl", 5, b)])
    loop = SimpleNamespace(method=method, t=900, last_round=[
        {"t": 900, "return_mean": -300.0, "individual": 2, "actor": "champion"},
        {"t": 900, "return_mean": -120.0, "individual": 5, "actor": "rl"}])
    flat, meta = GenerationLoop.final_policy(loop)
    np.testing.assert_array_equal(flat, b)
    assert meta == {"which": "final", "t": 900, "return_mean": -120.0, "individual": 5, "deployed": "rl"}
    loop.t = 1100  # a checkpoint after more generations: no test of what is deployed now
    flat, meta = GenerationLoop.final_policy(loop)
    np.testing.assert_array_equal(flat, a)
    assert meta == {"which": "final", "t": 1100, "individual": 2, "deployed": "champion"}
    method.generation = 0
    assert GenerationLoop.final_policy(loop) is None  # nothing deployed before a generation


def test_stop_then_resume_keeps_the_policy_files(run, tmp_path):
    """A stop at a checkpoint leaves policy.pt at that checkpoint's step; the resumed run
    ends with the straight run's policy files (same best test, same final actor)."""
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.checkpoints import list_checkpoints
    from terl_ray.core.faults import SignalOnEvent
    from terl_ray.core.policy import load_policy
    from terl_ray.run import Prepared, execute, prepare

    algo, straight, _ = run
    cfg = run_config({**COMMON, **OVER[algo], "algo": algo, "total_steps": STEPS[algo]})
    out = tmp_path / "stop"
    out.mkdir()
    # SIGINT at the second test record: the run stops at the end of that generation, with
    # a checkpoint there.
    hook = SignalOnEvent(os.getpid(), "test", nth=2, signum=signal.SIGINT)
    assert execute(Prepared(cfg, out, None, 0), progress="off", local=True, coordinator_sinks=[hook]) is None
    ckpt = list_checkpoints(out)[-1]
    state = json.loads((ckpt / "coordinator.json").read_text())
    assert load_policy(out).info["t"] == state["t"] < STEPS[algo]
    assert load_policy(out, "best").info["return_mean"] == pytest.approx(state["best_test"]["return_mean"])
    _, prep = prepare(["--resume", str(out)])
    assert execute(prep, progress="off", local=True) is not None
    rng = np.random.default_rng(2)
    obs = rng.uniform(-1, 1, size=(16, 3)).astype(np.float32) * [1, 1, 8]
    for which in ("final", "best"):
        a, b = load_policy(out, which), load_policy(straight.run_dir, which)
        assert {k: a.info[k] for k in ("t", "deployed", "individual")} == {k: b.info[k] for k in ("t", "deployed", "individual")}
        assert a.info["return_mean"] == pytest.approx(b.info["return_mean"])
        np.testing.assert_array_equal(np.stack([a(o) for o in obs]), np.stack([b(o) for o in obs]))
