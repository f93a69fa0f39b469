"""Ray Tune grids: the smoke grid end to end, stop-and-resume, and every YAML validates."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from terl_ray.core.config import ConfigError
from terl_ray.service.experiment import load_experiment
from terl_ray.core.outputs import read_events

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted((ROOT / "tune_configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_yaml_parses_and_validates(path):
    exp = load_experiment(path)
    assert exp.trials, f"{path.name} has no trials"
    smoke = load_experiment(path, smoke=True)
    assert len(smoke.trials) == len(exp.trials)
    assert all(c.total_steps <= 5_000 for c in smoke.trials)


def test_grid_sizes_match_the_paper():
    by = {p.stem: load_experiment(p) for p in CONFIGS}
    assert len(by["paper_mujoco"].trials) == 6 * 5
    assert {c.env for c in by["paper_mujoco"].trials} == {
        "HalfCheetah-v5", "Swimmer-v5", "Reacher-v5", "Hopper-v5", "Ant-v5", "Walker2d-v5"}
    assert all(c.total_steps == 1_000_000 and c.terl.ratio == 0.25 for c in by["paper_mujoco"].trials)
    assert len(by["paper_classic"].trials) == 3 * 5
    abl = by["ablation"].trials
    assert len(abl) == 3 * 3 * 5 and {c.terl.ratio for c in abl} == {0.25, 1.0, 0.0}
    assert {c.terl.ratio for c in by["ratio_sweep"].trials} == {0.1, 0.25, 0.5}


def test_bad_grid_fails_before_any_trial(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {env: Pendulum-v1}\ngrid: {terl.ratio: [0.5, 1.5]}\n")
    with pytest.raises(ConfigError, match=r"terl.ratio=1.5.*terl.ratio"):
        load_experiment(bad)
    bad.write_text("base: {env: Pendulum-v1, terl: {popsize: 3}}\n")
    with pytest.raises(ConfigError, match="unknown config field terl.popsize"):
        load_experiment(bad)
    bad.write_text("grid: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_experiment(bad)
    r = subprocess.run([sys.executable, "-m", "terl_ray.tune", str(bad), "--storage", str(tmp_path / "s")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error: ")
    assert not (tmp_path / "s").exists()


def _trial_dirs(exp_dir: Path) -> list[Path]:
    return sorted(p for p in exp_dir.iterdir() if p.is_dir() and (p / "params.json").exists())


def test_smoke_grid_runs_and_reports(ray_session, tmp_path):
    from terl_ray.service.tune import prepare, run_experiment

    import tempfile

    args, exp, storage = prepare([str(ROOT / "tune_configs" / "smoke.yaml"), "--storage", str(tmp_path)])
    staging = lambda: set(Path(tempfile.gettempdir()).glob("terl_tune_ckpt_*"))  # noqa: E731
    before = staging()
    t0 = time.perf_counter()
    results = run_experiment(args, exp, storage)
    print(f"smoke grid: {len(results)} trials in {time.perf_counter() - t0:.1f} s")
    assert len(results) >= 2 and not any(r.error for r in results)
    for r in results:
        df = r.metrics_dataframe
        assert "test/return_mean" in df.columns and df["test/return_mean"].notna().all()
        assert list(df["t"]) == sorted(df["t"]) and df["t"].iloc[-1] == exp.trials[0].total_steps
    trials = _trial_dirs(storage / exp.name)
    assert len(trials) == len(results)
    for d in trials:  # our files beside Tune's
        for name in ("events.jsonl", "tests.csv", "config.yaml", "result.json", "progress.csv"):
            assert (d / name).is_file(), f"{d.name}/{name}"
        assert list(d.glob("events.out.tfevents*")), "no TensorBoard log"
        tests = [e for e in read_events(d / "events.jsonl") if e["kind"] == "test"]
        assert len(tests) == len(r.metrics_dataframe)
        assert list(d.glob("checkpoint_0*/checkpoints/step_*/buffer.npz")), f"{d.name}: no Tune checkpoint"
    # Each Tune checkpoint is staged in a temp folder whose hard links would pin every
    # rotated-out buffer on the disk: none may outlive its report.
    assert staging() - before == set()


@pytest.mark.slow
def test_interrupted_grid_resumes_without_starting_over(tmp_path):
    cfg = ROOT / "tune_configs" / "smoke.yaml"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "terl_ray.tune", str(cfg), "--storage", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
    exp_dir = tmp_path / "smoke"
    deadline = time.time() + 400
    try:
        while time.time() < deadline:  # stop once both trials have a Tune checkpoint
            if exp_dir.exists() and len(list(exp_dir.glob("*/checkpoint_000000"))) >= 2:
                break
            if proc.poll() is not None:
                pytest.fail("the grid ended before it could be interrupted:\n" + proc.stdout.read()[-3000:])
            time.sleep(0.5)
        else:
            pytest.fail("no checkpoint appeared in time")
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    unfinished = [d for d in _trial_dirs(exp_dir)
                  if not (d / "summary.json").exists() and list(d.glob("checkpoint_0*"))]
    assert unfinished, "every trial had already finished: nothing to resume"
    # Stopped: exit 130 and the CLI's own resume command, which is what the test runs next.
    assert proc.returncode == 130, out[-3000:]
    hints = [line for line in out.splitlines() if "trials not finished; continue with: " in line]
    assert hints, out[-3000:]
    resume = shlex.split(hints[-1].split("continue with: ", 1)[1])
    assert resume == ["python", "-m", "terl_ray.tune", str(cfg), "--storage", str(tmp_path), "--resume"]
    r = subprocess.run([sys.executable, *resume[1:]], capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for d in _trial_dirs(exp_dir):
        summary = json.loads((d / "summary.json").read_text())
        assert summary["total_steps"] >= 2000
        events = read_events(d / "events.jsonl")
        ts = [e["t"] for e in events if e["kind"] == "evaluation"]
        assert ts == sorted(ts) and len(set(ts)) == len(ts), f"{d.name}: steps repeat: started over"
    for d in unfinished:
        events = read_events(d / "events.jsonl")
        resumed = [e for e in events if e["kind"] == "resumed"]
        assert resumed and resumed[0]["t"] > 0, f"{d.name} started over from zero"
        assert [e["t"] for e in events if e["kind"] == "iteration"][0] == 0
        # commit.txt keeps the first start's line (the Tune checkpoint carries it).
        lines = (d / "commit.txt").read_text().splitlines()
        assert [line.split()[0] for line in lines[1:]] == ["started", "started", "finished"], lines


@pytest.mark.slow
def test_variants_grid_runs_exports_and_replays(ray_session, tmp_path):
    """A tiny grid with variants (exploitation only, own_best) through Tune, then
    --export: the study layout, and each exported log replays under its own config."""
    import gzip

    import yaml

    from terl_ray.service.tune import main, prepare, run_experiment
    from tests.unit.replay import check_run_log

    grid = tmp_path / "tiny.yaml"
    grid.write_text(
        "name: tiny_variants\n"
        "base:\n"
        "  env: Pendulum-v1\n  total_steps: 1200\n  checkpoint_every: 600\n  schedule: sequential\n"
        "  td3: {learning_starts: 400, hidden_sizes: [32, 32], batch_size: 32, buffer_capacity: 100000}\n"
        "  terl: {pop_size: 2, test_every: 600, test_episodes: 1}\n"
        "  resources: {cpus_per_individual: 0.45}\n"
        "grid:\n  seed: [0]\n"
        "variants:\n  exploitation-only: {terl.ratio: 0.0}\n  own-best: {terl.copy_rule: own_best}\n"
        "tune:\n  max_concurrent_trials: 2\n")
    storage = tmp_path / "storage"
    args, exp, storage = prepare([str(grid), "--storage", str(storage)])
    results = run_experiment(args, exp, storage)
    assert len(results) == 2 and not any(r.error for r in results)
    dest = tmp_path / "results"
    assert main([str(grid), "--storage", str(storage), "--export", str(dest)]) == 0
    for variant, (ratio, rule) in {"exploitation-only": (0.0, "population_best"),
                                   "own-best": (0.25, "own_best")}.items():
        out = dest / "Pendulum-v1" / f"{variant}-s0"
        names = {p.name for p in out.iterdir()}
        assert {"config.yaml", "tests.csv", "summary.json", "events.jsonl.gz", "commit.txt"} <= names
        cfg = yaml.safe_load((out / "config.yaml").read_text())
        assert (cfg["terl"]["ratio"], cfg["terl"]["copy_rule"]) == (ratio, rule)
        with gzip.open(out / "events.jsonl.gz", "rt") as fh:
            events = [json.loads(line) for line in fh if line.strip()]
        s = check_run_log(events, cfg)
        assert s["t"] >= 1200 and (s["stage2_t"] == 0) == (ratio == 0.0)
        commit = (out / "commit.txt").read_text().splitlines()
        assert commit[1].startswith("started ") and commit[-1].startswith("finished ")
    # A new machine (the experiment folder gone), one result lost: --skip-exported runs just
    # that trial through Tune, and the experiment's exit status and --export count only it.
    import shutil

    from terl_ray.service.tune import SKIPPED_FILE

    shutil.rmtree(dest / "Pendulum-v1" / "own-best-s0")
    storage2 = tmp_path / "storage2"
    assert main([str(grid), "--storage", str(storage2), "--skip-exported", str(dest)]) == 0
    assert [d.name for d in _trial_dirs(storage2 / "tiny_variants")] == ["terl-own-Pendulum-v1-s0"]
    assert json.loads((storage2 / "tiny_variants" / SKIPPED_FILE).read_text())["skipped"] == [
        {"trial": "terl-r0-Pendulum-v1-s0", "result": "Pendulum-v1/exploitation-only-s0"}]
    assert main([str(grid), "--storage", str(storage2), "--resume"]) == 0  # nothing left: Tune finds all done
    assert main([str(grid), "--storage", str(storage2), "--export", str(dest)]) == 0
    assert (dest / "Pendulum-v1" / "own-best-s0" / "summary.json").is_file()
