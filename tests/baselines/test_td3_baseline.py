"""TD3 (ours): one implementation with TERL, end to end in the shared format, and it learns."""

from __future__ import annotations

import json
import sys

import pytest
import yaml

from terl_ray.core.outputs import read_events

from .helpers import assert_shared_format

TINY = {
    "env": "Pendulum-v1",
    "total_steps": 1200,
    "seed": 1,
    "checkpoint_every": 600,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 10_000},
    "terl": {"test_every": 400, "test_episodes": 2},
}


def _counting_update(monkeypatch):
    """Count the gradient updates made through TERL's one TD3 learner
    (``terl_ray.core.td3.TD3Learner.updates``, its public update verb: k batches -> k updates)."""
    from terl_ray.core.td3 import TD3Learner

    calls = {"n": 0}
    original = TD3Learner.updates

    def counted(self, batches, *args, **kwargs):
        k = original(self, batches, *args, **kwargs)
        calls["n"] += int(k)
        return k

    monkeypatch.setattr(TD3Learner, "updates", counted)
    return calls


def test_td3_baseline_and_terl_run_the_same_update_code(monkeypatch):
    """Every gradient update of the TD3 baseline goes through terl_ray.core.td3.TD3Learner.updates,
    the very code a TERL individual trains with: a second TD3 for the baseline fails this."""
    import torch

    import terl_ray.baselines.td3 as td3_baseline
    from terl_ray.algorithms.config import run_config
    from terl_ray.loops.coordinator import run_local
    from terl_ray.loops.individual import Individual
    from terl_ray.core.td3 import TD3Learner

    calls = _counting_update(monkeypatch)
    coord, events = td3_baseline.run_td3_local(td3_baseline.td3_config(TINY))
    baseline_updates = sum(e["updates"] for e in events if e["kind"] == "evaluation")
    assert baseline_updates > 0 and calls["n"] == baseline_updates
    assert type(coord.pop.individuals[0]) is Individual
    assert type(coord.pop.individuals[0].learner) is TD3Learner
    assert coord.pop.individuals[0].learner.total_it == baseline_updates

    calls["n"] = 0
    coord, events = run_local(run_config(TINY, **{"terl.pop_size": 2}))
    terl_updates = sum(e["updates"] for e in events if e["kind"] == "evaluation")
    assert terl_updates > 0 and calls["n"] == terl_updates
    assert all(type(ind.learner) is TD3Learner for ind in coord.pop.individuals)

    # The baseline module holds no learning code of its own: no networks, no optimisers.
    own = [v for v in vars(td3_baseline).values() if isinstance(v, type)]
    assert not [c for c in own if issubclass(c, (torch.nn.Module, torch.optim.Optimizer))]


def test_td3_config_is_one_agent_without_pso():
    from terl_ray.baselines.td3 import run_td3_local, td3_config

    cfg = td3_config(TINY, **{"terl.pop_size": 4, "terl.ratio": 0.25})
    assert (cfg.algo, cfg.terl.pop_size, cfg.terl.ratio, cfg.schedule) == ("td3", 1, 1.0, "sequential")
    assert td3_config({**TINY, "schedule": "parallel"}).schedule == "parallel"
    assert td3_config(cfg).schedule == "sequential"
    # PSO intervals small enough that PSO would fall due several times: still no pso event.
    _, events = run_td3_local(td3_config(TINY, **{"pso.interval_stage1": 200}))
    assert not [e for e in events if e["kind"] == "pso"]
    tests = [e for e in events if e["kind"] == "test"]
    assert tests and all(e["stage"] == 1 and e["individual"] == 0 for e in tests)
    assert not [e for e in events if e["kind"] == "stage"]


def _flags(cfg: dict) -> list[str]:
    return ["--env", cfg["env"], "--total-steps", str(cfg["total_steps"]), "--seed", str(cfg["seed"]),
            "--set", f"checkpoint_every={cfg['checkpoint_every']}",
            "--set", f"td3.learning_starts={cfg['td3']['learning_starts']}",
            "--set", f"td3.hidden_sizes={cfg['td3']['hidden_sizes']}",
            "--set", f"td3.batch_size={cfg['td3']['batch_size']}",
            "--set", f"td3.buffer_capacity={cfg['td3']['buffer_capacity']}",
            "--set", f"terl.test_every={cfg['terl']['test_every']}",
            "--set", f"terl.test_episodes={cfg['terl']['test_episodes']}",
            "--no-progress"]


def test_td3_cli_runs_on_ray_and_writes_the_shared_format(ray_session, tmp_path):
    from terl_ray import run
    from terl_ray.baselines import td3

    out = tmp_path / "run-cli"
    assert run.main(["--algo", "td3", *_flags(TINY), "--out", str(out)]) == 0
    tests = assert_shared_format(out, "td3", "Pendulum-v1", 1, 1200, 2)
    # The lone learner holds the session's 2 CPUs (auto share) and trains on both.
    assert json.loads((out / "summary.json").read_text())["perf"]["stage2_threads"] == 2
    one = tmp_path / "run-cli-1cpu"
    assert run.main(["--algo", "td3", *_flags(TINY), "--set", "resources.cpus_per_individual=1",
                     "--out", str(one)]) == 0
    assert json.loads((one / "summary.json").read_text())["perf"]["stage2_threads"] == 1
    events = read_events(out / "events.jsonl")
    assert yaml.safe_load((out / "config.yaml").read_text())["terl"]["pop_size"] == 1
    assert not [e for e in events if e["kind"] == "pso"]
    assert sum(e["updates"] for e in events if e["kind"] == "evaluation") > 0
    assert len(tests) >= 1200 // 400

    out = tmp_path / "run-baseline-entry"
    assert td3.main(_flags(TINY) + ["--out", str(out)]) == 0
    assert_shared_format(out, "td3", "Pendulum-v1", 1, 1200, 2)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert (cfg["terl"]["pop_size"], cfg["terl"]["ratio"], cfg["schedule"]) == (1, 1.0, "sequential")
    tests = [e for e in read_events(out / "events.jsonl") if e["kind"] == "test"]
    assert all(e["stage"] == 1 for e in tests)
    # Sequential: each test runs right after the episode that crossed its point (Pendulum
    # episodes are 200 steps) and is recorded at the step count when it ran.
    assert all(0 <= e["t"] - e["due_t"][-1] < 200 for e in tests if not e.get("final"))


def test_td3_entry_point_refuses_another_algo(capsys):
    from terl_ray.baselines import td3

    assert td3.main(["--algo", "terl", "--out", "/nonexistent/never"]) == 2
    assert "td3 baseline only" in capsys.readouterr().err


@pytest.mark.slow
def test_td3_learns_pendulum(ray_session, tmp_path):
    """256-256 nets, learning_starts 1000, 10,000 steps: far above random (about -1200)."""
    from terl_ray.baselines import td3

    out = tmp_path / "learn"
    argv = ["--env", "Pendulum-v1", "--total-steps", "10000", "--seed", "0",
            "--set", "td3.learning_starts=1000", "--set", "terl.test_every=2000",
            # One CPU, one torch thread: multi-threaded updates collapse when the machine is
            # busy (1,239 s instead of ~2 min beside other runs, 2026-12-17); the thread count
            # does not change the arithmetic (docs/configuration.md).
            "--set", "resources.cpus_per_individual=1",
            "--set", "checkpoint_every=0", "--no-progress", "--out", str(out)]
    assert td3.main(argv) == 0
    tests = assert_shared_format(out, "td3", "Pendulum-v1", 0, 10_000, 5)
    print("TD3 Pendulum test returns:", [(e["t"], round(e["return_mean"], 1)) for e in tests], file=sys.stderr)
    assert tests[-1]["return_mean"] > -800
