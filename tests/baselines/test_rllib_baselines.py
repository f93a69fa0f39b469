"""PPO and SAC from RLlib: tuned settings, resources, the test protocol, checkpoints."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from terl_ray.algorithms.config import run_config
from terl_ray.core.config import to_dict
from terl_ray.core.outputs import read_events

from .helpers import assert_shared_format

SMALL = {
    "env": "Pendulum-v1",
    "seed": 2,
    "checkpoint_every": 0,
    "td3": {"learning_starts": 250},
    "terl": {"test_every": 250, "test_episodes": 2},
    "rllib": {"hidden_sizes": [16, 16], "train_batch_size": 250, "minibatch_size": 16,
              "num_epochs": 2, "replay_capacity": 5000},
}


def small(algo: str, **over):
    return run_config({**SMALL, "algo": algo}, **over)


# ----------------------------------------------------------------- settings, no Ray session


def test_settings_are_rllibs_tuned_mujoco_values():
    from terl_ray.baselines.rllib import resolved_settings

    ppo = resolved_settings(run_config(algo="ppo", env="Hopper-v5"))
    t = ppo["training"]
    assert (t["train_batch_size_per_learner"], t["minibatch_size"], t["num_epochs"], t["lr"]) == (2048, 512, 10, 3e-4)
    assert (t["gamma"], t["lambda_"], t["clip_param"], t["vf_clip_param"], t["kl_coeff"]) == (0.99, 0.95, 0.2, 10.0, 0.5)
    assert t["entropy_coeff"] == [[0, 0.01], [2_000_000, 0.0]] and t["grad_clip"] == 50.0
    assert ppo["model"]["fcnet_hiddens"] == [256, 256] and ppo["model"]["fcnet_activation"] == "tanh"
    assert ppo["env_runners"]["obs_filter"] == "MeanStdFilter"

    sac = resolved_settings(run_config(algo="sac", env="Hopper-v5"))
    t = sac["training"]
    assert (t["actor_lr"], t["critic_lr"], t["alpha_lr"], t["initial_alpha"]) == (2e-4, 8e-4, 9e-4, 1.001)
    assert (t["tau"], t["n_step"], t["train_batch_size_per_learner"]) == (0.005, (1, 5), 256)
    # Replay is uniform by default (speed: docs/baselines.md); the tuned prioritized buffer
    # is one setting away.
    assert t["replay_buffer_config"] == {"type": "EpisodeReplayBuffer", "capacity": 100_000}
    tuned = resolved_settings(run_config(algo="sac", env="Hopper-v5", **{"rllib.replay": "prioritized"}))
    assert tuned["training"]["replay_buffer_config"] == {"type": "PrioritizedEpisodeReplayBuffer",
                                                         "capacity": 100_000, "alpha": 0.6, "beta": 0.4}
    assert t["num_steps_sampled_before_learning_starts"] == 10_000  # = td3.learning_starts default
    assert sac["model"]["fcnet_hiddens"] == [256, 256] and sac["model"]["fcnet_activation"] == "relu"
    # The tuned tables themselves are untouched by overrides.
    resolved_settings(small("sac"))
    assert resolved_settings(run_config(algo="sac"))["training"]["replay_buffer_config"]["capacity"] == 100_000
    # SAC's warm-up follows the TD3 baseline's unless set.
    assert resolved_settings(run_config(algo="sac", **{"td3.learning_starts": 1000}))["training"][
        "num_steps_sampled_before_learning_starts"] == 1000
    assert resolved_settings(run_config(algo="sac", **{"rllib.learning_starts": 7}))["training"][
        "num_steps_sampled_before_learning_starts"] == 7


@pytest.mark.parametrize("runners", [0, 2])
def test_sac_makes_one_update_per_environment_step(runners):
    """Checked with RLlib's own round-robin rule (dqn.calculate_rr_weights)."""
    from ray.rllib.algorithms.dqn.dqn import calculate_rr_weights

    from terl_ray.baselines.rllib import build_algo_config

    conf = build_algo_config(run_config(algo="sac", env="Hopper-v5", **{"rllib.num_env_runners": runners}))
    conf.validate()
    store, train = calculate_rr_weights(conf)
    sampled = store * conf.get_rollout_fragment_length() * conf.num_envs_per_env_runner * max(runners, 1)
    assert train == sampled, (store, train, sampled)
    assert 5000 % conf.get_rollout_fragment_length() == 0  # tests fall on multiples of test_every
    # The target nets take a polyak step after every update, not once per fragment (RLlib
    # counts target_network_update_freq in sampled steps, which all F updates share).
    assert conf.target_network_update_freq == 0
    natural = build_algo_config(run_config(algo="sac", **{"rllib.updates_per_step": None}))
    assert natural.training_intensity is None


def test_rllib_bundles_count_env_runners_and_learners():
    from terl_ray.baselines.rllib import rllib_bundles
    from terl_ray.service.trials import trial_bundles
    from terl_ray.service.tune import trial_resources

    assert rllib_bundles(to_dict(run_config(algo="sac"))) == [{"CPU": 1.0}]
    run = to_dict(run_config(algo="ppo", **{"rllib.num_env_runners": 3, "rllib.cpus_per_env_runner": 0.5,
                                            "rllib.num_learners": 2, "rllib.gpus_per_learner": 0.25,
                                            "rllib.cpus_main": 0.7}))
    b = rllib_bundles(run)
    assert b[0] == {"CPU": 0.7}
    assert b[1:4] == [{"CPU": 0.5}] * 3
    assert b[4:] == [{"CPU": 1.0, "GPU": 0.25}] * 2
    # Local learner (num_learners = 0): its GPU goes to the trial's own bundle.
    assert rllib_bundles(to_dict(run_config(algo="ppo", **{"rllib.gpus_per_learner": 1.0})))[0]["GPU"] == 1.0
    # The grid dispatch picks the bundles per trial.
    assert trial_resources(run) == b
    td3 = to_dict(run_config(algo="td3", **{"terl.pop_size": 1}))
    assert trial_resources(td3, 0.1) == trial_bundles(td3, 0.1)


# ----------------------------------------------------------------- runs


@pytest.mark.slow
def test_ppo_runs_tests_deterministically_and_resumes(ray_session, tmp_path):
    from terl_ray.baselines.rllib import RLlibRun, list_checkpoints, run_rllib
    from terl_ray.core.envs import env_rng_state, set_env_rng_state

    # The test episodes use the inference path: the same env states give the same returns,
    # and the observation filter's statistics do not move.
    run = RLlibRun(small("ppo", total_steps=500), tmp_path / "probe")
    try:
        run.run_iteration()
        assert run.t == 250
        filt = run.tester._obs_filter(run.algo)
        pieces = [p for p in run.algo.env_runner._env_to_module.connectors if type(p).__name__ == "MeanStdFilter"]
        assert len(pieces) == 1
        n_before = pieces[0]._filters[None].running_stats.n
        state = env_rng_state(run.tester.env)
        first = run.tester.run(run.algo, 2)
        set_env_rng_state(run.tester.env, state)
        assert run.tester.run(run.algo, 2) == first
        assert pieces[0]._filters[None].running_stats.n == n_before
        assert filt(np.zeros(3)).shape == (3,)
    finally:
        run.stop()

    cfg = small("ppo", total_steps=1000, checkpoint_every=500)
    out = tmp_path / "ppo"
    assert run_rllib(cfg, out, until_t=500) is None
    assert not (out / "summary.json").exists()
    ckpt = list_checkpoints(out)[-1]
    assert ckpt.name == "step_0000000500" and (ckpt / "algorithm").is_dir()
    # RLlib checkpoints are pickles: a resume is refused (one line, nothing changed) unless trusted.
    from terl_ray.core.checkpoints import CheckpointError

    before = (out / "events.jsonl").read_bytes()
    with pytest.raises(CheckpointError, match="--trust-checkpoint"):
        run_rllib(cfg, out, resume_from=ckpt)
    assert (out / "events.jsonl").read_bytes() == before
    assert (ckpt / "manifest.json").is_file()
    summary = run_rllib(cfg, out, resume_from=ckpt, trust_checkpoint=True)
    assert summary["algo"] == "ppo" and summary["total_steps"] == 1000
    tests = assert_shared_format(out, "ppo", "Pendulum-v1", 2, 1000, 2)
    assert [e["t"] for e in tests] == [250, 500, 750, 1000]
    assert all(e["stage"] == 1 and e["individual"] == 0 for e in tests)
    events = read_events(out / "events.jsonl")
    resumed = [e for e in events if e["kind"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["t"] == 500
    assert summary["rllib"]["training"]["train_batch_size_per_learner"] == 250
    # tb/ like every other run: one point per test (the resume's purge hides nothing kept),
    # and the training episodes' mean return RLlib reported (a Pendulum episode is 200 steps).
    from terl_ray.core.outputs import read_tensorboard

    tb = read_tensorboard(out)
    assert tb["test/return_mean"] == [(e["t"], pytest.approx(e["return_mean"])) for e in tests]
    assert [s for s, _ in tb["train/return_mean"]] == [e["t"] for e in tests]
    assert [v for _, v in tb["train/return_mean"]] == pytest.approx([e["train_return"] for e in tests])


@pytest.mark.slow
def test_sac_runs_and_resumes_with_its_replay_buffer(ray_session, tmp_path):
    from terl_ray.baselines.rllib import RLlibRun, list_checkpoints, run_rllib

    cfg = small("sac", total_steps=750)
    out = tmp_path / "sac"
    assert run_rllib(cfg, out, until_t=500) is None
    ckpt = list_checkpoints(out)[-1]
    assert json.loads((ckpt / "rllib_state.json").read_text())["t"] == 500
    probe = RLlibRun(cfg, tmp_path / "probe", resume_from=ckpt, trust_checkpoint=True)
    try:
        assert probe.t == 500
        assert probe.algo.local_replay_buffer.get_num_timesteps() == 500
        assert probe.algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime")) == 500
        # The test action is the squashed Gaussian's mode, tanh(loc), mapped to the bounds.
        import torch

        env = probe.tester.env
        obs = np.asarray(env.observation_space.sample(), np.float32)
        inputs = probe.algo.get_module().forward_inference({"obs": torch.as_tensor(obs[None])})["action_dist_inputs"]
        loc = inputs[0, : env.action_space.shape[0]].detach().numpy()
        low, high = env.action_space.low, env.action_space.high
        np.testing.assert_allclose(probe.tester.act_fn(probe.algo)(obs), low + (np.tanh(loc) + 1) * (high - low) / 2,
                                   rtol=1e-5, atol=1e-6)
    finally:
        probe.stop()
    summary = run_rllib(cfg, out, resume_from=ckpt, trust_checkpoint=True)
    assert summary["algo"] == "sac"
    tests = assert_shared_format(out, "sac", "Pendulum-v1", 2, 750, 2)
    # SAC samples in fragments that divide test_every: every test runs exactly when due.
    assert [e["t"] for e in tests] == [250, 500, 750]
    assert all(e["due_t"] == [e["t"]] for e in tests)


@pytest.mark.slow
def test_rllib_trainable_resumes_from_its_tune_checkpoint(ray_session, tmp_path, monkeypatch):
    """The trial function under a stand-in Tune session: it crashes after its first
    checkpoint, then a restarted trial continues from that checkpoint."""
    from ray import tune

    from terl_ray.service.tune import rllib_trainable
    from terl_ray.core.outputs import metrics_of_test as _metrics

    trial_dir = tmp_path / "trial"
    saved = tmp_path / "tune_ckpts"
    reports: list[dict] = []
    state = {"checkpoint": None, "crash": True}

    class Crash(Exception):
        pass

    class Ctx:
        def get_trial_dir(self):
            return str(trial_dir)

    def report(metrics, checkpoint=None):
        reports.append(dict(metrics))
        if checkpoint is not None:
            dst = saved / f"checkpoint_{len(reports):06d}"
            shutil.move(checkpoint.path, dst)
            state["checkpoint"] = tune.Checkpoint.from_directory(str(dst))
            if state["crash"]:
                raise Crash

    monkeypatch.setattr(tune, "get_context", lambda: Ctx())
    monkeypatch.setattr(tune, "report", report)
    monkeypatch.setattr(tune, "get_checkpoint", lambda: state["checkpoint"])
    run = to_dict(small("ppo", total_steps=1000, checkpoint_every=500))
    with pytest.raises(Crash):
        rllib_trainable({"run": run})
    assert [r["t"] for r in reports] == [250, 500] and state["checkpoint"] is not None
    state["crash"] = False
    rllib_trainable({"run": run})
    assert [r["t"] for r in reports] == [250, 500, 750, 1000]
    keys = set(_metrics({"t": 1, "return_mean": 0.0, "returns": [0.0], "stage": 1, "individual": 0}, []))
    assert all(keys <= set(r) for r in reports)
    tests = assert_shared_format(trial_dir, "ppo", "Pendulum-v1", 2, 1000, 2)
    assert [e["t"] for e in tests] == [250, 500, 750, 1000]
    assert [e["kind"] for e in read_events(trial_dir / "events.jsonl")].count("resumed") == 1
    lines = (trial_dir / "commit.txt").read_text().splitlines()  # the commit, then each start and the finish
    assert [line.split()[0] for line in lines[1:]] == ["started", "started", "finished"], lines


def test_cli_refuses_bad_input_before_ray(tmp_path, capsys):
    from terl_ray.baselines.rllib import main

    assert main(["--algo", "sac", "--set", "rllib.num_envs_per_env_runner=0", "--out", str(tmp_path / "x")]) == 2
    assert "rllib.num_envs_per_env_runner" in capsys.readouterr().err
    assert main(["--algo", "sac", "--set", "rllib.replay=fifo", "--out", str(tmp_path / "x")]) == 2
    assert "rllib.replay" in capsys.readouterr().err
    assert main(["--config", str(tmp_path / "missing.yaml"), "--algo", "ppo"]) == 2
    assert main(["--env", "Pendulum-v1", "--out", str(tmp_path / "y")]) == 2  # default algo terl: not RLlib
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
