"""The baseline grids: they parse, and one Tune grid runs td3, ppo and sac side by side."""

from __future__ import annotations

import pytest

from pathlib import Path

from terl_ray.service.experiment import load_experiment
from terl_ray.core.outputs import read_events

from .helpers import assert_shared_format

ROOT = Path(__file__).resolve().parents[2]
MUJOCO = {"HalfCheetah-v5", "Swimmer-v5", "Reacher-v5", "Hopper-v5", "Ant-v5", "Walker2d-v5"}
CLASSIC = {"BipedalWalker-v3", "LunarLanderContinuous-v3", "Pendulum-v1"}


def test_baseline_grids_hold_every_algo_env_seed():
    for name, envs in (("baselines_mujoco", MUJOCO), ("baselines_classic", CLASSIC)):
        exp = load_experiment(ROOT / "tune_configs" / f"{name}.yaml")
        combos = {(c.algo, c.env, c.seed) for c in exp.trials}
        # SAC is not in the default grids: RLlib SAC is too slow at one update per step
        # (docs/baselines.md); the smoke grid below still runs it.
        assert combos == {(a, e, s) for a in ("td3", "ppo") for e in envs for s in range(5)}
        assert all(c.total_steps == 1_000_000 and c.terl.test_every == 5000 and c.terl.test_episodes == 5
                   for c in exp.trials)
        assert all(c.terl.pop_size == 1 and c.terl.ratio == 1.0 for c in exp.trials if c.algo == "td3")
        smoke = load_experiment(ROOT / "tune_configs" / f"{name}.yaml", smoke=True)
        assert all(c.total_steps <= 5000 for c in smoke.trials)


@pytest.mark.slow
def test_one_grid_runs_td3_ppo_and_sac(ray_session, tmp_path):
    from terl_ray.core.outputs import metrics_of_test as _metrics
    from terl_ray.service.tune import prepare, run_experiment

    args, exp, storage = prepare([str(ROOT / "tune_configs" / "baselines_smoke.yaml"), "--storage", str(tmp_path)])
    assert sorted(c.algo for c in exp.trials) == ["ppo", "sac", "td3"]
    results = run_experiment(args, exp, storage)
    assert len(results) == 3 and not any(r.error for r in results), [r.error for r in results]
    keys = set(_metrics({"t": 1, "return_mean": 0.0, "returns": [0.0], "stage": 1, "individual": 0}, []))
    by_algo = {}
    for r in results:
        algo = r.config["run"]["algo"]
        by_algo[algo] = (Path(r.path), r.metrics_dataframe)
        df = r.metrics_dataframe
        assert keys <= set(df.columns), f"{algo}: missing Tune metrics {keys - set(df.columns)}"
        assert df["test/return_mean"].notna().all() and list(df["t"]) == sorted(df["t"])
        assert r.checkpoint is not None, f"{algo}: no Tune checkpoint"
    assert set(by_algo) == {"td3", "ppo", "sac"}
    for algo, (d, df) in by_algo.items():
        tests = assert_shared_format(d, algo, "Pendulum-v1", 0, 2000, 2)
        assert {e["t"] for e in tests} == set(df["t"]), f"{algo}: Tune rows and test records differ"
        assert (d / "result.json").is_file() and list(d.glob("events.out.tfevents*"))
    assert not [e for e in read_events(by_algo["td3"][0] / "events.jsonl") if e["kind"] == "pso"]
