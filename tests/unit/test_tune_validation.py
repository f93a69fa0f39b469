"""The tune CLI refuses bad input before Ray starts and before any folder is written: one
``error:`` line, exit status 2 (as a bad grid structure), with or without ``--dry-run``.

What ``python -m terl_ray.run`` checks of a config before Ray (the environment, the
precision on this machine) is checked for every trial; the ``tune:`` options and ``name``
are type- and range-checked; ``base`` takes dotted fields as a variant does."""

from __future__ import annotations

import os
import textwrap
import time
from pathlib import Path

import pytest

from terl_ray.core.config import ConfigError, to_dict
from terl_ray.service import tune as tune_cli
from terl_ray.service.experiment import load_experiment

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_ray(monkeypatch):
    """Starting Ray (or Tune) fails the test: every refusal must come before it."""
    import ray

    import terl_ray.baselines.rllib  # imported first: its own name for init_ray stays the real one
    import terl_ray.raystart
    import terl_ray.service.driver

    def started(*a, **k):
        raise AssertionError("Ray was started")

    monkeypatch.setattr(ray, "init", started)
    monkeypatch.setattr(terl_ray.raystart, "init_ray", started)
    monkeypatch.setattr(terl_ray.service.driver, "init_ray", started)
    monkeypatch.setattr(terl_ray.baselines.rllib, "init_ray", started)
    monkeypatch.setattr(tune_cli, "run_experiment", started)


def _grid(tmp_path: Path, text: str, name: str = "grid.yaml") -> str:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def _refused(grid: str, storage: Path, capsys, *extra: str) -> str:
    """Both a real start and a dry run exit 2 with one error line, writing nothing."""
    for flags in ([], ["--dry-run"]):
        assert tune_cli.main([grid, "--storage", str(storage), *flags, *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), err
        assert not storage.exists(), f"{storage} was written"
    return err[0]


def _refused_on_start_warned_on_dry_run(grid: str, storage: Path, capsys) -> tuple[str, str]:
    """A machine-dependent refusal (GPU, bf16): a start exits 2 with one error line, writing
    nothing; a dry run lists the trials with one warning line per refusal (exit 0)."""
    assert tune_cli.main([grid, "--storage", str(storage)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert not storage.exists(), f"{storage} was written"
    assert tune_cli.main([grid, "--storage", str(storage), "--dry-run"]) == 0
    warn = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("warning: ")]
    assert len(warn) == 1, warn
    assert not storage.exists(), f"{storage} was written"
    return err[0], warn[0]


# ----------------------------------------------------------------- the run CLI's checks per trial


@pytest.mark.parametrize("env, says", [
    ("CartPole-v1", "'CartPole-v1' has a Discrete action space"),
    ("Hoper-v5", "unknown environment 'Hoper-v5': did you mean Hopper-v5"),
])
def test_an_env_the_run_cli_refuses_fails_before_ray(tmp_path, capsys, no_ray, env, says):
    grid = _grid(tmp_path, f"""\
        base: {{total_steps: 100000}}
        grid: {{env: [Pendulum-v1, {env}], seed: [0, 1]}}
        """)
    err = _refused(grid, tmp_path / "s", capsys)
    assert f"grid.yaml: trial terl-{env}-s0: " in err and says in err


def test_a_gpu_on_a_machine_without_one_fails_before_a_local_ray_only(tmp_path, capsys, no_ray, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    grid = _grid(tmp_path, """\
        base: {env: Pendulum-v1, td3.device: cuda}
        grid: {seed: [0, 1]}
        """)
    err, warn = _refused_on_start_warned_on_dry_run(grid, tmp_path / "s", capsys)
    assert "trial terl-Pendulum-v1-s0: td3.device = 'cuda' asks for a GPU" in err
    assert "td3.device = 'cuda' asks for a GPU" in warn
    # A cluster's workers may have the GPUs this machine lacks: not refused there.
    assert tune_cli.main([grid, "--storage", str(tmp_path / "s"), "--dry-run", "--address", "auto"]) == 0


def test_an_rllib_trial_on_a_discrete_env_is_refused_in_the_rllib_baselines_words(tmp_path, capsys, no_ray):
    grid = _grid(tmp_path, "base: {algo: sac, env: CartPole-v1}\n")
    err = _refused(grid, tmp_path / "s", capsys)
    assert "has a Discrete action space: the RLlib SAC baseline" in err and "TERL (TD3)" not in err


def test_a_restored_trial_waits_for_the_attempt_before_it_to_let_go(tmp_path, monkeypatch):
    """restore_trial copies into and renames inside the trial folder: only once the folder
    is free (the process of the attempt before may take a moment to die)."""
    import threading

    from terl_ray.core.outputs import hold_run_dir

    seen = []
    monkeypatch.setattr(tune_cli, "restore_trial", lambda d, f: seen.append((d, f)) or (None, 0))
    monkeypatch.setattr(tune_cli, "RESTORE_WAIT_S", 10.0)
    fd = hold_run_dir(tmp_path)
    threading.Timer(1.0, os.close, [fd]).start()  # the old attempt lets go after a second
    t0 = time.monotonic()
    assert tune_cli._restore_held(tmp_path, "coordinator.json") == (None, 0)
    assert seen == [(tmp_path, "coordinator.json")] and time.monotonic() - t0 >= 0.9
    fd = hold_run_dir(tmp_path)  # one that never lets go: refused after the wait, nothing restored
    monkeypatch.setattr(tune_cli, "RESTORE_WAIT_S", 0.5)
    try:
        with pytest.raises(ConfigError, match="being written by another process"):
            tune_cli._restore_held(tmp_path, "coordinator.json")
    finally:
        os.close(fd)
    assert len(seen) == 1


def test_an_unversioned_env_fails_before_ray(tmp_path, capsys, no_ray):
    grid = _grid(tmp_path, "base: {env: Pendulum}\n")
    assert "gymnasium would pick 'Pendulum-v1'" in _refused(grid, tmp_path / "s", capsys)


def test_bf16_on_a_cpu_without_amx_fails_before_ray(tmp_path, capsys, no_ray, monkeypatch):
    import terl_ray.core.td3 as td3

    monkeypatch.setattr(td3, "cpu_bf16_units", lambda: (False, "a test CPU"))
    monkeypatch.delenv("TERL_BF16_ANY_CPU", raising=False)
    grid = _grid(tmp_path, """\
        base: {env: Pendulum-v1, td3: {precision: bf16}}
        grid: {seed: [0, 1]}
        """)
    err, warn = _refused_on_start_warned_on_dry_run(grid, tmp_path / "s", capsys)
    assert "grid.yaml: trial terl-Pendulum-v1-s0: td3.precision = 'bf16' needs a CPU with AMX" in err
    assert "2 trial(s) (terl-Pendulum-v1-s0, ...): td3.precision = 'bf16' needs a CPU with AMX" in warn
    monkeypatch.setenv("TERL_BF16_ANY_CPU", "1")  # bf16 allowed on this CPU: the same grid passes
    assert tune_cli.main([grid, "--storage", str(tmp_path / "s"), "--dry-run"]) == 0


def test_export_does_not_need_the_env(tmp_path, capsys, no_ray):
    """--export runs nothing: a result stays exportable where its env (or bf16) is not."""
    grid = _grid(tmp_path, "grid: {env: [Hoper-v5]}\n")
    (tmp_path / "s" / "grid").mkdir(parents=True)
    assert tune_cli.main([grid, "--storage", str(tmp_path / "s"), "--export", str(tmp_path / "out")]) == 0
    assert "0 exported" in capsys.readouterr().out


# ----------------------------------------------------------------- tune options and the name


@pytest.mark.parametrize("key, value, shown", [
    ("max_concurrent_trials", "-1", "-1"),
    ("max_concurrent_trials", "two", "'two'"),
    ("max_concurrent_trials", "0", "0"),
    ("max_concurrent_trials", "1.5", "1.5"),
    ("num_to_keep", "0", "0"),
    ("num_to_keep", "null", "None"),
    ("cpus_driver", "-1", "-1"),
    ("cpus_per_individual", "abc", "'abc'"),
    ("cpus_per_individual", "0", "0"),
    ("cpus_per_individual", "true", "True"),
    ("storage_path", "5", "5"),
    ("storage_path", "''", "''"),
])
def test_a_bad_tune_option_names_the_field_the_value_and_what_is_allowed(tmp_path, capsys, no_ray,
                                                                          key, value, shown):
    grid = _grid(tmp_path, f"base: {{env: Pendulum-v1}}\ntune: {{{key}: {value}}}\n")
    err = _refused(grid, tmp_path / "s", capsys)
    assert err.startswith(f"error: grid.yaml: tune.{key} = {shown} is invalid: ")
    assert any(w in err.split("is invalid: ")[1] for w in ("positive", "non-negative", ">= 1", "folder path"))


def test_good_tune_options_pass(tmp_path, no_ray):
    grid = _grid(tmp_path, """\
        base: {env: Pendulum-v1}
        tune: {max_concurrent_trials: null, num_to_keep: 1, cpus_driver: 0, cpus_per_individual: 1,
               storage_path: null}
        """)
    _, exp, _ = tune_cli.prepare([grid, "--storage", str(tmp_path / "s"), "--dry-run"])
    assert exp.trials[0].resources.cpus_per_individual == 1.0


def test_a_tilde_in_storage_path_is_the_home_folder(tmp_path, no_ray, monkeypatch):
    """A grid file's `storage_path: ~/x` is below $HOME, as the shell would give it, not a folder named '~'."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    grid = _grid(tmp_path, """\
        base: {env: Pendulum-v1}
        tune: {storage_path: ~/tune-runs}
        """)
    _, _, storage = tune_cli.prepare([grid, "--dry-run"])
    assert storage == (tmp_path / "home" / "tune-runs").resolve()
    assert not (tmp_path / "~").exists()


@pytest.mark.parametrize("name", ["../../escape", "..", ".", "a/b", " padded", "[x]"])
def test_a_name_that_is_not_one_folder_is_refused(tmp_path, capsys, no_ray, name):
    import yaml

    storage = tmp_path / "a" / "b" / "s"
    grid = _grid(tmp_path, yaml.safe_dump({"name": yaml.safe_load(name) if name == "[x]" else name,
                                           "base": {"env": "Pendulum-v1"}}))
    err = _refused(grid, storage, capsys)
    assert "grid.yaml: name " in err and "must be a plain folder name (no '/', not '.' or '..'" in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["grid.yaml"]  # nothing beside the grid


def test_a_plain_name_and_a_number_name_pass(tmp_path, no_ray):
    for name, folder in (("my-grid_2", "my-grid_2"), (2024, "2024")):
        grid = _grid(tmp_path, f"name: {name}\nbase: {{env: Pendulum-v1}}\n")
        _, exp, storage = tune_cli.prepare([grid, "--storage", str(tmp_path / "s"), "--dry-run"])
        assert exp.name == folder and storage == (tmp_path / "s").resolve()


def test_num_cpus_below_one_is_refused(tmp_path, capsys, no_ray):
    grid = _grid(tmp_path, "base: {env: Pendulum-v1}\n")
    err = _refused(grid, tmp_path / "s", capsys, "--num-cpus", "0")
    assert "--num-cpus 0 is invalid" in err


# ----------------------------------------------------------------- dotted fields in base


def test_base_takes_dotted_fields_as_a_variant_does(tmp_path, no_ray):
    dotted = _grid(tmp_path, """\
        name: g
        base: {env: Pendulum-v1, total_steps: 5000, td3.batch_size: 64, td3.learning_starts: 500,
               terl.ratio: 0.5, terl: {pop_size: 3}}
        grid: {seed: [0, 1]}
        variants: {a: {terl.copy_rule: own_best}, b: {td3.batch_size: 32}}
        """, "dotted.yaml")
    nested = _grid(tmp_path, """\
        name: g
        base: {env: Pendulum-v1, total_steps: 5000, td3: {batch_size: 64, learning_starts: 500},
               terl: {ratio: 0.5, pop_size: 3}}
        grid: {seed: [0, 1]}
        variants: {a: {terl.copy_rule: own_best}, b: {td3.batch_size: 32}}
        """, "nested.yaml")
    for smoke in (True, False):
        a, b = load_experiment(dotted, smoke=smoke), load_experiment(nested, smoke=smoke)
        assert [to_dict(c) for c in a.trials] == [to_dict(c) for c in b.trials]
        assert a.result_names() == b.result_names() and a.name == b.name
        assert a.source == dotted
    got = [(c.td3.batch_size, c.terl.ratio, c.terl.pop_size, c.terl.copy_rule, c.seed) for c in a.trials]
    assert got == [(64, 0.5, 3, "own_best", 0), (32, 0.5, 3, "population_best", 0),
                   (64, 0.5, 3, "own_best", 1), (32, 0.5, 3, "population_best", 1)]
    assert tune_cli.main([dotted, "--dry-run", "--storage", str(tmp_path / "s")]) == 0


@pytest.mark.parametrize("base, says", [
    ("{env: Pendulum-v1, terl.ratio: 0.5, terl: {ratio: 0.3}}", "base sets terl.ratio twice"),
    ("{env: Pendulum-v1, env.id: x}", "base: env.id is invalid: env is a field, not a section"),
    ("{env: Pendulum-v1, terl.popsize: 3}", "unknown config field terl.popsize"),
    ("{env: Pendulum-v1, terl.ratio: 1.5}", "terl.ratio = 1.5 is invalid"),
])
def test_a_bad_dotted_field_in_base_is_refused(tmp_path, capsys, no_ray, base, says):
    grid = _grid(tmp_path, f"base: {base}\n")
    err = _refused(grid, tmp_path / "s", capsys)
    assert err.startswith("error: grid.yaml: ") and says in err


