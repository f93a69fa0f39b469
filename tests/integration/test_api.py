"""terl_ray.train, the policy files, play, TensorBoard and progress on tiny real runs.

Most runs are in-process (``local=True``: a few seconds each); one goes through Ray.
"""

from __future__ import annotations

import inspect
import json
import os
import signal
from dataclasses import fields

import numpy as np
import pandas as pd
import pytest

import terl_ray
from terl_ray.algorithms.config import RunConfig
from terl_ray.core.config import ConfigError
from terl_ray.core.outputs import read_events, read_tensorboard

TAGS = {"test/return_mean", "test/return_max", "test/return_min", "controller/stage",
        "controller/best_individual", "pso/updates", "perf/env_steps_per_s"}

#: 1,200 steps of Pendulum (200-step episodes), n = 2, 32-32 nets: tests at 800 and 1,200.
TINY = dict(env="Pendulum-v1", total_steps=1200, seed=3, checkpoint_every=600,
            terl={"pop_size": 2, "test_every": 400, "test_episodes": 2},
            td3={"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32})


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    calls = []
    out = tmp_path_factory.mktemp("api") / "run"
    result = terl_ray.train(**TINY, out=str(out), local=True, progress=lambda t, m: calls.append((t, m)))
    return result, calls


def test_train_returns_the_run_and_reports_progress(local_run):
    result, calls = local_run
    d = result.run_dir
    for name in ("config.yaml", "events.jsonl", "tests.csv", "learning_curve.png", "summary.json",
                 "policy.pt", "policy_best.pt"):
        assert (d / name).is_file(), name
    pd.testing.assert_frame_equal(result.tests, pd.read_csv(d / "tests.csv"))
    assert len(result.tests) >= 2 and result.tests["t"].iloc[-1] == 1200
    assert result.summary == json.loads((d / "summary.json").read_text())
    assert (result.summary["budget_steps"], result.summary["steps_taken"]) == (1200, 1200)
    assert result.config.terl.pop_size == 2 and result.config.td3.hidden_sizes == (32, 32)
    # progress(t, metrics) after every test, with the TensorBoard tags
    assert [t for t, _ in calls] == list(result.tests["t"])
    assert all(set(m) == TAGS for _, m in calls)
    assert [m["test/return_mean"] for _, m in calls] == pytest.approx(list(result.tests["return_mean"]))
    # the same metrics in the run folder's TensorBoard files, at the same steps
    tb = read_tensorboard(d)
    assert set(tb) == TAGS
    assert [s for s, _ in tb["test/return_mean"]] == list(result.tests["t"])
    assert [v for _, v in tb["test/return_mean"]] == pytest.approx(list(result.tests["return_mean"]), rel=1e-6)
    assert [v for _, v in tb["pso/updates"]] == [m["pso/updates"] for _, m in calls]


def test_policy_files_hold_the_tested_actors(local_run):
    from terl_ray.core.checkpoints import list_checkpoints
    from terl_ray.loops.individual import Individual

    result, _ = local_run
    last = result.tests.iloc[-1]
    pol = result.policy
    assert pol.info["which"] == "final" and pol.info["t"] == 1200
    assert pol.info["individual"] == last["individual"]
    assert pol.info["return_mean"] == pytest.approx(last["return_mean"])  # the final test tested this actor
    # The file's actor is b's learner at the last checkpoint: same actions, bit for bit.
    ckpt = list_checkpoints(result.run_dir)[-1]
    ind = Individual(int(last["individual"]), result.config)
    ind.set_state((ckpt / "individuals" / f"{int(last['individual'])}.pt").read_bytes())
    obs = np.random.default_rng(1).uniform(-1, 1, size=(32, 3)).astype(np.float32) * [1, 1, 8]
    np.testing.assert_array_equal(np.stack([pol(o) for o in obs]), np.stack([ind.learner.act(o) for o in obs]))
    best = result.policy_best
    i = int(result.tests["return_mean"].idxmax())
    assert best.info["which"] == "best" and best.info["t"] == result.tests["t"][i]
    assert best.info["return_mean"] == pytest.approx(result.tests["return_mean"].max())
    assert best.info["individual"] == result.tests["individual"][i]


def test_play_replays_the_last_test(local_run, capsys):
    """play with the seed of b's test env gives the returns of the run's last test.

    A run's test env is seeded once, at its creation, and every test episode's reset
    continues its generator (terl_ray.core.envs.make_env): the last test's episodes are the
    ones after all the earlier test episodes of the same individual. Pendulum's steps
    draw nothing from that generator (only resets do), so playing the final policy for
    those earlier episodes too, on an env made with the same seed, puts the last
    episodes on exactly the last test's initial states; the final policy is the actor
    that test ran (nothing trained after it), so the returns are equal, not just close.
    """
    from terl_ray.core.envs import make_env
    from terl_ray.loops.individual import individual_seeds
    from terl_ray.play import main, run_episodes

    result, _ = local_run
    tests = [e for e in read_events(result.run_dir / "events.jsonl") if e["kind"] == "test"]
    b, k = tests[-1]["individual"], len(tests[-1]["returns"])
    earlier = sum(len(e["returns"]) for e in tests[:-1] if e["individual"] == b)
    seed = individual_seeds(result.config.seed, b)["test_env"]
    returns = run_episodes(result.policy, make_env("Pendulum-v1", seed), earlier + k)
    assert returns[earlier:] == tests[-1]["returns"]
    assert main([str(result.run_dir), "--episodes", str(earlier + k), "--seed", str(seed)]) == 0
    printed = [line.split()[-1] for line in capsys.readouterr().out.splitlines() if line.startswith("episode ")]
    assert printed[earlier:] == [f"{r:.2f}" for r in tests[-1]["returns"]]


@pytest.mark.slow
def test_play_writes_a_video_of_pendulum(local_run, tmp_path, monkeypatch, capsys):
    pytest.importorskip("pygame", reason="Pendulum renders with pygame")
    from terl_ray.play import main

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    result, _ = local_run
    out = tmp_path / "episode.gif"
    assert main([str(result.run_dir), "--episodes", "1", "--best", "--video", str(out)]) == 0
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == 201 and im.size == (500, 500)  # 200 steps + the first frame, 30 fps
    assert "best policy" in capsys.readouterr().out


def test_play_says_in_one_line_when_rendering_is_unavailable(tmp_path, monkeypatch, capsys):
    """A MuJoCo task with a GL backend that cannot work: exit 3, one line that says why."""
    from terl_ray.core.envs import check_env
    from terl_ray.play import NO_RENDER, main
    from terl_ray.core.policy import policy_record, write_policy

    s = check_env("Hopper-v5")
    n = s.obs_dim * 4 + 4 + 4 * s.act_dim + s.act_dim
    write_policy(tmp_path / "policy.pt", policy_record(np.zeros(n, np.float32), s.env_id, s.obs_dim, s.act_dim,
                                                      [4], s.act_low, s.act_high, which="final", t=0))
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    assert main([str(tmp_path), "--video", str(tmp_path / "v.mp4")]) == NO_RENDER
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot render Hopper-v5 headless" in err[0] and "MUJOCO_GL=no-such-backend" in err[0]
    assert not (tmp_path / "v.mp4").exists()


def test_bad_input_raises_before_any_work(tmp_path, monkeypatch):
    import terl_ray.service.driver

    def no(*a, **k):
        raise AssertionError("work started for a refused run")

    monkeypatch.setattr(terl_ray.service.driver, "init_ray", no)
    monkeypatch.setattr(terl_ray.service.driver, "execute", no)
    out = tmp_path / "x"
    cases = [
        (dict(config=RunConfig(), env="Hopper-v5"), "config= and env= both given"),
        (dict(td3={"bogus": 1}), "unknown config field td3.bogus"),
        (dict(terl=5), "terl = 5 is invalid: give a dict"),
        (dict(terl={"ratio": 1.5}), "terl.ratio = 1.5 is invalid"),
        (dict(env="CartPole-v1"), "Discrete action space"),
        (dict(algo="sac"), "runs through Ray Tune"),
        (dict(config=RunConfig(total_steps=0)), "total_steps = 0 is invalid"),
        (dict(preset="fast"), "preset = 'fast' is invalid"),
        (dict(progress="yes"), "give a function progress"),
    ]
    for kwargs, needle in cases:
        with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
            terl_ray.train(out=str(out), **kwargs)
        assert not out.exists(), kwargs
    out.mkdir()
    (out / "events.jsonl").write_text("{}\n")
    with pytest.raises(ConfigError, match="already holds a run"):
        terl_ray.train(out=str(out))
    assert (out / "events.jsonl").read_text() == "{}\n"


def test_train_takes_every_config_field():
    params = inspect.signature(terl_ray.train).parameters
    assert {f.name for f in fields(RunConfig)} <= set(params)


def test_import_is_cheap():
    import subprocess
    import sys

    code = "import sys, terl_ray; print(sorted({'ray', 'torch', 'gymnasium'} & set(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "[]", r.stderr


@pytest.mark.slow
def test_train_td3_from_a_config_quietly(tmp_path, capsys):
    cfg = {**TINY, "algo": "td3", "total_steps": 800}  # config= in the YAML layout
    result = terl_ray.train(config=cfg, out=str(tmp_path / "td3"), local=True, verbose=False,
                            progress=lambda t, m: print(f"mine {t}"))
    assert result.config.terl.pop_size == 1 and result.config.terl.ratio == 1.0
    assert result.config.schedule == "sequential"  # td3's default when none is chosen, as on the CLI
    assert result.summary["algo"] == "td3" and set(result.tests["individual"]) == {0}
    assert result.policy(np.zeros(3)).shape == (1,)
    # verbose=False silences the run, not the caller's own output
    assert capsys.readouterr().out.splitlines() == [f"mine {t}" for t in result.tests["t"]]


def test_stopped_in_process_run_has_a_policy_and_resumes(tmp_path):
    """Ctrl-C of an in-process run stops after the iteration, with a checkpoint and
    policy.pt; the resumed run keeps the best test from before the stop."""
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.checkpoints import list_checkpoints
    from terl_ray.core.faults import SignalOnEvent
    from terl_ray.core.policy import load_policy
    from terl_ray.run import Prepared, execute, prepare

    cfg = run_config({**TINY, "total_steps": 1600, "schedule": "sequential", "checkpoint_every": 800})
    out = tmp_path / "stop"
    out.mkdir()
    hook = SignalOnEvent(os.getpid(), "evaluation", nth=2, signum=signal.SIGINT)
    assert execute(Prepared(cfg, out, None, 0), progress="off", local=True, coordinator_sinks=[hook]) is None
    ckpt = list_checkpoints(out)[-1]
    state = json.loads((ckpt / "coordinator.json").read_text())
    assert state["num_events"] == len(read_events(out / "events.jsonl"))  # the iteration finished first
    assert load_policy(out).info["t"] == state["controller"]["t"] == 800
    best = load_policy(out, "best")
    assert best.info["return_mean"] == pytest.approx(state["best_test"]["return_mean"])
    flat = np.concatenate([p.detach().numpy().ravel() for p in best._actor.parameters()])
    np.testing.assert_array_equal(flat, np.load(ckpt / "best_actor.npy"))
    _, prep = prepare(["--resume", str(out)])
    assert execute(prep, progress="off", local=True) is not None
    tests = pd.read_csv(out / "tests.csv")
    best = load_policy(out, "best")
    assert best.info["return_mean"] == pytest.approx(tests["return_mean"].max())
    assert best.info["t"] == tests["t"][int(tests["return_mean"].idxmax())]
    assert [s for s, _ in read_tensorboard(out)["test/return_mean"]] == list(tests["t"])


def test_train_on_ray(ray_session, tmp_path):
    calls = []
    result = terl_ray.train(**{**TINY, "total_steps": 800}, out=str(tmp_path / "ray"),
                            progress=lambda t, m: calls.append(t), verbose=False)
    assert "ray_share" in result.summary["perf"]  # the Ray service ran it
    assert [t for t in calls] == list(result.tests["t"]) and calls[-1] == 800
    assert result.policy.info["t"] == 800 and result.policy_best is not None
    assert [s for s, _ in read_tensorboard(result.run_dir)["test/return_mean"]] == calls
