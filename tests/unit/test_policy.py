"""Policy files: the learner's actor to a small file and back to a callable (no run)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from terl_ray.core.config import TD3Config
from terl_ray.core.envs import check_env
from terl_ray.algorithms.policies import load_policy as load_run_policy
from terl_ray.core.policy import BestTest, Policy, load_policy, policy_record, write_policy
from terl_ray.core.td3 import TD3Learner


@pytest.fixture(scope="module")
def learner_and_file(tmp_path_factory):
    spec = check_env("Pendulum-v1")
    learner = TD3Learner(spec.obs_dim, spec.act_dim, spec.act_low, spec.act_high,
                         TD3Config(hidden_sizes=(32, 32)), seed=7)
    # Large weights: many actions saturate at the bounds, so clipping and scaling matter.
    learner.set_actor_flat(learner.get_actor_flat() * 5.0)
    rec = policy_record(learner.get_actor_flat(), spec.env_id, spec.obs_dim, spec.act_dim, (32, 32),
                        spec.act_low, spec.act_high, which="final", t=123, individual=1, return_mean=-150.5)
    d = tmp_path_factory.mktemp("run")
    write_policy(d / "policy.pt", rec)
    return learner, d


def test_round_trip_gives_the_learners_actions(learner_and_file):
    learner, d = learner_and_file
    policy = load_policy(d)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-8, 8, size=(64, 3)).astype(np.float32)
    want = np.stack([learner.act(o) for o in obs])
    got = np.stack([policy(o) for o in obs])
    assert got.dtype == np.float32 and got.shape == (64, 1)
    np.testing.assert_array_equal(got, want)  # one observation at a time: bit for bit
    batch = policy(obs.astype(np.float64))  # a batch, and any float dtype in
    assert batch.dtype == np.float32 and batch.shape == (64, 1)
    # (a batch goes through other matrix kernels: equal up to float32 rounding)
    np.testing.assert_allclose(batch, want, rtol=1e-5, atol=1e-5)
    assert policy(obs[0].tolist()).shape == (1,)  # plain lists too
    assert np.all(batch >= -2.0) and np.all(batch <= 2.0) and np.any(np.abs(batch) > 1.99)
    assert (policy.env_id, policy.obs_dim, policy.act_dim) == ("Pendulum-v1", 3, 1)
    assert policy.info == {"which": "final", "t": 123, "individual": 1, "return_mean": -150.5}


def test_file_is_plain_data_loadable_with_weights_only(learner_and_file):
    _, d = learner_and_file
    rec = torch.load(d / "policy.pt", weights_only=True)
    assert rec["format"] == "terl_ray.core.policy/1" and rec["hidden_sizes"] == [32, 32]
    assert rec["action_low"] == [-2.0] and rec["action_high"] == [2.0]
    assert sorted(rec["actor"]) == ["net.0.bias", "net.0.weight", "net.2.bias", "net.2.weight",
                                    "net.4.bias", "net.4.weight"]
    assert rec["actor"]["net.0.weight"].shape == (32, 3) and rec["actor"]["net.0.weight"].dtype == torch.float32
    assert (d / "policy.pt").stat().st_size < 20_000  # small: the actor alone


def test_loading_leaves_the_callers_torch_rng_alone(learner_and_file):
    _, d = learner_and_file
    torch.manual_seed(5)
    want = torch.rand(3)
    torch.manual_seed(5)
    load_policy(d)
    assert torch.equal(torch.rand(3), want)


def test_clear_errors(learner_and_file, tmp_path):
    _, d = learner_and_file
    with pytest.raises(FileNotFoundError, match=r"policy_best.pt' does not exist: a run writes policy_best.pt "
                                                r"at its first test"):
        load_policy(d, "best")
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        load_policy(tmp_path / "nothing")
    with pytest.raises(ValueError, match="which = 'last' is invalid"):
        load_policy(d, "last")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable policy file"):
        load_policy(tmp_path / "junk.pt")
    with pytest.raises(ValueError, match=r"takes \(3,\) or \(batch, 3\)"):
        load_policy(d)(np.zeros(4))
    with pytest.raises(ValueError, match="not a terl_ray policy file"):
        Policy({"format": "other"})
    # An RLlib run keeps its policy in its RLlib checkpoint: say so instead of "resume it".
    rl = tmp_path / "sac-run"
    rl.mkdir()
    (rl / "config.yaml").write_text("algo: sac\nenv: Pendulum-v1\n")
    with pytest.raises(FileNotFoundError, match=r"is an RLlib SAC run, which writes no policy.pt: its policy "
                                                r"is in its RLlib checkpoint"):
        load_run_policy(rl)
    (rl / "config.yaml").write_text("algo: td3\n")
    with pytest.raises(FileNotFoundError, match="does not exist: a run writes policy.pt at every checkpoint"):
        load_policy(rl)
    with pytest.raises(FileNotFoundError, match="does not exist: a run writes policy.pt at every checkpoint"):
        load_run_policy(rl)


def test_best_test_keeps_the_strict_maximum_and_fetches_only_new_bests(tmp_path):
    tests = [-300.0, -250.0, -250.0, -400.0, -100.0, -120.0]  # best: index 4; the tie at 2 is not new
    fetched: list[int] = []
    best = BestTest()
    kept = []
    for i, r in enumerate(tests):
        def fetch(i=i):
            fetched.append(i)
            return np.full(3, float(i))
        kept.append(best.offer({"t": 10 * i, "return_mean": r, "individual": i % 2}, fetch))
    assert kept == [True, True, False, False, True, False]
    assert fetched == [0, 1, 4]  # the actor is fetched for a new best only
    assert best.version == 3 and best.test == {"t": 40, "return_mean": -100.0, "individual": 0}
    assert best.actor.dtype == np.float32
    np.testing.assert_array_equal(best.actor, np.full(3, 4.0))

    # A checkpoint round trip keeps the test, the weights and the version.
    best.save(tmp_path)
    back = BestTest()
    back.load(best.state(), tmp_path)
    assert back.test == best.test and back.version == 3
    np.testing.assert_array_equal(back.actor, best.actor)
    # The offered summary is copied: changing the caller's dict later changes nothing.
    summary = {"t": 99, "return_mean": 0.0, "individual": 1}
    back.offer(summary, np.zeros(3))
    summary["return_mean"] = 1e9
    assert back.test["return_mean"] == 0.0

    # A checkpoint without the weights file (written before the best was kept) restarts the best.
    stale = BestTest()
    stale.load({"best_test": {"t": 1, "return_mean": 5.0, "individual": 0}}, tmp_path / "missing")
    assert stale.test is None and stale.actor is None and stale.version == 0
    assert stale.offer({"t": 2, "return_mean": -1e6, "individual": 0}, np.ones(2))
