"""ERL, CEM-RL, PDERL and ERL-Re2 on the 2-CPU local Ray: the CLI end to end, stop and
--resume, and a Tune grid; every log is replayed by the independent checkers of tests/unit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.tiers import one_fast
import yaml

from terl_ray.algorithms.config import cemrl_settings, erl_re2_settings, erl_settings, pderl_settings, run_config
from terl_ray.core.config import to_dict
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.core.outputs import read_events

from tests.unit.replay_cemrl import check_cemrl_log
from tests.unit.replay_erl import check_erl_log
from tests.unit.replay_erl_re2 import check_erl_re2_log
from tests.unit.replay_pderl import check_pderl_log

ROOT = Path(__file__).resolve().parents[2]

TINY = {
    "env": "Pendulum-v1",
    "total_steps": 2400,
    "seed": 2,
    "checkpoint_every": 1000,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000},
    "terl": {"test_every": 600, "test_episodes": 2},
    "erl": {"pop_size": 4, "synch_period": 2},
    "cemrl": {"pop_size": 4},
    "pderl": {"pop_size": 4, "synch_period": 2, "genetic_memory": 600, "distil_epochs": 2},
    "erl_re2": {"pop_size": 4, "encoder_sizes": [32, 24], "critic_sizes": [32, 32], "pevfa_sizes": [32, 32], "pr": 8,
                "batch_size": 32, "train_min_buffer": 500, "time_steps": 50, "synch_period": 2},
}


def replay(events, cfg, complete=True):
    if cfg.algo == "pderl":
        s = pderl_settings(cfg)
        return check_pderl_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                               s["tournament_size"], s["genetic_memory"], cfg.td3.learning_starts,
                               cfg.td3.buffer_capacity, cfg.total_steps, cfg.terl.test_every, complete=complete)
    if cfg.algo == "erl-re2":
        s = erl_re2_settings(cfg)
        return check_erl_re2_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                                 s["init_steps"], s["time_steps"], s["discount"], s["train_min_buffer"],
                                 cfg.td3.buffer_capacity, cfg.total_steps, cfg.terl.test_every, complete=complete)
    if cfg.algo == "erl":
        s = erl_settings(cfg)
        return check_erl_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                             s["tournament_size"], cfg.td3.learning_starts, cfg.td3.buffer_capacity,
                             cfg.total_steps, cfg.terl.test_every, complete=complete)
    s = cemrl_settings(cfg)
    return check_cemrl_log(events, s["pop_size"], s["n_grad"], s["parents"], s["damp"], s["damp_limit"],
                           s["damp_tau"], s["antithetic"], s["elitism"], cfg.td3.learning_starts, cfg.total_steps,
                           cfg.terl.test_every, s["n_episodes"], complete=complete)


@pytest.mark.parametrize("algo", one_fast(["erl", "cemrl", "pderl", "erl-re2"], "erl-re2"))
def test_cli_end_to_end(ray_session, tmp_path, algo):
    from terl_ray.run import main

    cfg = run_config({**TINY, "algo": algo})
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(to_dict(cfg)))
    out = tmp_path / "run"
    assert main(["--config", str(p), "--out", str(out), "--no-progress"]) == 0
    for name in ("config.yaml", "events.jsonl", "tests.csv", "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    assert list_checkpoints(out)
    events = read_events(out / "events.jsonl")
    summary = replay(events, cfg)
    assert summary["t"] >= cfg.total_steps
    s = json.loads((out / "summary.json").read_text())
    assert s["algo"] == algo and s["pop_size"] == 4 and s["total_steps"] == summary["t"]
    tests = [e for e in events if e["kind"] == "test"]
    last = [e["return_mean"] for e in tests if e["t"] == tests[-1]["t"]]  # ERL-Re2: champion and RL agent
    assert s["final_return"] == pytest.approx(max(last))
    # the members ran on their own actors: one individual per member (+ the RL agent)
    assert len(s["perf"]["peak_rss_mib"]["individuals"]) == (4 if algo == "cemrl" else 5)


@pytest.mark.parametrize("algo", one_fast(["erl", "cemrl", "pderl", "erl-re2"], "cemrl"))
def test_stop_and_resume(ray_session, tmp_path, algo):
    from terl_ray.run import Prepared, execute

    cfg = run_config({**TINY, "algo": algo})
    out = tmp_path / "run"
    out.mkdir()
    assert execute(Prepared(cfg, out, None, 0), progress=False, stop_after_iterations=1) is None
    ckpt = list_checkpoints(out)[-1]
    kept = json.loads((ckpt / "coordinator.json").read_text())["num_events"]
    assert execute(Prepared(cfg, out, ckpt, kept), progress=False) is not None
    events = read_events(out / "events.jsonl")
    resumed = [e for e in events if e["kind"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["t"] > 0
    replay(events, cfg)
    gens = [e["generation"] for e in events if e["kind"] == "generation"]
    assert gens == list(range(len(gens)))  # nothing redone, nothing lost


@pytest.mark.slow
def test_tune_grid_runs_the_four_methods(ray_session, tmp_path):
    from terl_ray.service.tune import prepare, run_experiment

    args, exp, storage = prepare([str(ROOT / "tune_configs" / "erl_family_smoke.yaml"), "--storage", str(tmp_path)])
    results = run_experiment(args, exp, storage)
    assert len(results) == 8 and not any(r.error for r in results)
    by_algo = {}
    for r in results:
        d = Path(r.path)
        cfg = run_config(yaml.safe_load((d / "config.yaml").read_text()))
        events = read_events(d / "events.jsonl")
        replay(events, cfg)
        df = r.metrics_dataframe
        assert df["test/return_mean"].notna().all() and df["t"].iloc[-1] >= cfg.total_steps
        by_algo.setdefault(cfg.algo, []).append(cfg.seed)
    assert {k: sorted(v) for k, v in by_algo.items()} == {a: [0, 1] for a in ("erl", "cemrl", "pderl", "erl-re2")}
