"""The tune CLI after a stop: which trials count as unfinished, the command it prints to
continue, and its exit status (130 when stopped, as ``python -m terl_ray.run``)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from terl_ray.service import tune as tune_cli

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "tune_configs" / "smoke.yaml")


def _write_summary(trial_dir: Path, **fields) -> None:
    trial_dir.mkdir(parents=True, exist_ok=True)
    (trial_dir / "summary.json").write_text(json.dumps({"total_steps": 2000, **fields}))


def test_unfinished_trials_reads_each_trial_folder(tmp_path):
    args, exp, storage = tune_cli.prepare([SMOKE, "--storage", str(tmp_path), "--dry-run"])
    names = exp.trial_names()
    assert len(names) == 2
    exp_dir = storage / exp.name
    assert tune_cli.unfinished_trials(exp, exp_dir) == names  # nothing ran yet
    _write_summary(exp_dir / names[0])
    assert tune_cli.unfinished_trials(exp, exp_dir) == [names[1]]
    _write_summary(exp_dir / names[1], stopped="non-finite loss")  # stopped on an error
    assert tune_cli.unfinished_trials(exp, exp_dir) == [names[1]]
    (exp_dir / names[1] / "summary.json").write_text("{not json")  # cut off mid-write
    assert tune_cli.unfinished_trials(exp, exp_dir) == [names[1]]
    _write_summary(exp_dir / names[1])
    assert tune_cli.unfinished_trials(exp, exp_dir) == []


@pytest.mark.parametrize("extra", [[], ["--smoke"], ["--storage", "my runs/tune", "--num-cpus", "8"],
                                   ["--address", "auto"]])
def test_resume_command_parses_back_to_the_same_experiment(extra):
    args = tune_cli.build_parser().parse_args([SMOKE, *extra])
    cmd = shlex.split(tune_cli.resume_command(args))
    assert cmd[:3] == ["python", "-m", "terl_ray.tune"]
    again = tune_cli.build_parser().parse_args(cmd[3:])
    assert again.resume and not args.resume
    for k in ("config", "smoke", "storage", "address", "num_cpus"):
        assert getattr(again, k) == getattr(args, k), k
    assert "--export" not in cmd and "--dry-run" not in cmd


def test_resume_hint_names_the_unfinished_count_and_the_command(tmp_path):
    storage = tmp_path / "my storage"
    args, exp, _ = tune_cli.prepare([SMOKE, "--storage", str(storage), "--dry-run"])
    exp_dir = storage / exp.name
    names = exp.trial_names()
    hint = tune_cli.resume_hint(args, exp, exp_dir)
    assert hint == (f"2 of 2 trials not finished; continue with: python -m terl_ray.tune {shlex.quote(SMOKE)} "
                    f"--storage {shlex.quote(str(storage))} --resume")
    _write_summary(exp_dir / names[1])
    assert tune_cli.resume_hint(args, exp, exp_dir).startswith("1 of 2 trials not finished; continue with: ")
    _write_summary(exp_dir / names[0])
    assert tune_cli.resume_hint(args, exp, exp_dir) is None


def test_main_exits_130_when_trials_are_left_and_0_when_all_finished(tmp_path, monkeypatch):
    storage = tmp_path / "s"
    exp_dir = storage / "smoke"
    names = tune_cli.prepare([SMOKE, "--dry-run"])[1].trial_names()

    def stopped_half_way(args, exp, storage_):  # one trial finished, the other stopped by Ctrl-C
        _write_summary(exp_dir / names[0])
        (exp_dir / names[1]).mkdir(parents=True)
        return []

    monkeypatch.setattr(tune_cli, "run_experiment", stopped_half_way)
    assert tune_cli.main([SMOKE, "--storage", str(storage)]) == 130

    def finished(args, exp, storage_):
        assert args.resume
        _write_summary(exp_dir / names[1])
        return []

    monkeypatch.setattr(tune_cli, "run_experiment", finished)
    assert tune_cli.main([SMOKE, "--storage", str(storage), "--resume"]) == 0


def test_dry_run_lists_an_experiment_that_already_ran(tmp_path, capsys):
    storage = tmp_path / "s"
    exp_dir = storage / "smoke"
    exp_dir.mkdir(parents=True)
    (exp_dir / "experiment_state.json").write_text("{}")
    assert tune_cli.main([SMOKE, "--storage", str(storage)]) == 2  # a real start would overwrite it
    assert "already exists: pass --resume" in capsys.readouterr().err
    assert tune_cli.main([SMOKE, "--storage", str(storage), "--dry-run"]) == 0  # a dry run only reads
    out = capsys.readouterr().out
    assert "smoke: 2 trials" in out and out.count("total_steps=2000") == 2
    assert sorted(p.name for p in exp_dir.iterdir()) == ["experiment_state.json"]


def test_dry_run_into_a_closed_pipe_exits_quietly():
    # `--dry-run | head -1`: the reader goes away before the listing is written; Python then
    # raised BrokenPipeError with a traceback (and again at exit when flushing stdout).
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "terl_ray.tune", SMOKE, "--dry-run"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    proc.stdout.close()  # long before the CLI has imported Ray and read the grid
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
