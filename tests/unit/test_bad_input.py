"""Bad input to a run gets one line naming the problem and the fix, before Ray starts or
any folder is written; a run folder another process is writing is never touched.

Each case here was a traceback, a silent change of what was asked, or a run that could not
learn, before the check that refuses it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from terl_ray.algorithms.config import run_config
from terl_ray.core.config import ConfigError, load_yaml, parse_set, set_dotted
from terl_ray.core.envs import check_env
from terl_ray.core.outputs import hold_run_dir
from terl_ray.run import prepare, resolve_config, build_parser
from terl_ray.service.driver import Prepared, check_gpu, execute, new_run_dir, no_update_note, prepare_resume


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg, msg
    return msg


# ----------------------------------------------------------------------- --set and config files


def test_set_value_that_is_not_yaml_names_the_item_and_how_to_quote_it():
    with pytest.raises(ConfigError) as exc:
        parse_set(["td3.hidden_sizes=[256"])
    msg = one_line(exc)
    assert "td3.hidden_sizes=[256" in msg and "quote it" in msg


@pytest.mark.parametrize("item", ["=3", " =3", "td3.batch_size"])
def test_set_without_a_field_name_is_refused(item):
    with pytest.raises(ConfigError, match="write FIELD=VALUE"):
        parse_set([item])


def test_set_values_are_still_read_as_yaml():
    assert parse_set(["td3.hidden_sizes=[64, 32]", "terl.ratio=0.5", "env=Hopper-v5"]) == {
        "td3.hidden_sizes": [64, 32], "terl.ratio": 0.5, "env": "Hopper-v5"}


@pytest.mark.parametrize("key, field", [("td3.learning_starts.x", "td3.learning_starts"), ("env.x", "env"),
                                        ("td3.hidden_sizes.a.b", "td3.hidden_sizes")])
def test_a_dotted_field_below_a_plain_field_names_that_field(key, field):
    # The quick preset sets env and td3.learning_starts: --set writes below those values.
    with pytest.raises(ConfigError) as exc:
        resolve(["--set", f"{key}=1"])
    assert field in one_line(exc)
    with pytest.raises(ConfigError) as exc:
        set_dotted({"env": "Hopper-v5", "td3": {"learning_starts": 5, "hidden_sizes": [4]}}, key, 1)
    assert f"{field} is a field, not a section" in one_line(exc)


def test_set_dotted_creates_sections_and_leaves_the_rest():
    d = {"td3": {"batch_size": 7}}
    set_dotted(d, "td3.tau", 0.5)
    set_dotted(d, "terl.ratio", 0.0)
    set_dotted(d, "env", "Hopper-v5")
    assert d == {"td3": {"batch_size": 7, "tau": 0.5}, "terl": {"ratio": 0.0}, "env": "Hopper-v5"}


def test_config_that_is_a_folder_is_not_called_missing(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_yaml(tmp_path)
    assert "is a folder" in one_line(exc)


def test_config_that_is_not_text_is_named(tmp_path):
    p = tmp_path / "binary.yaml"
    p.write_bytes(b"\xff\xfe\x00\x81" * 64)
    with pytest.raises(ConfigError) as exc:
        load_yaml(p)
    assert "not a text file" in one_line(exc)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads any file")
def test_config_that_cannot_be_read_is_named(tmp_path):
    p = tmp_path / "locked.yaml"
    p.write_text("env: Hopper-v5\n")
    p.chmod(0)
    try:
        with pytest.raises(ConfigError) as exc:
            load_yaml(p)
        assert "cannot be read" in one_line(exc)
    finally:
        p.chmod(0o600)


# ----------------------------------------------------------------------- values


@pytest.mark.parametrize("field", ["pso.c1", "pso.c2", "terl.sigma", "td3.policy_noise", "td3.noise_clip",
                                   "td3.tau", "td3.actor_lr"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf"), "nan", "inf"])
def test_non_finite_numbers_are_refused(field, value):
    with pytest.raises(ConfigError) as exc:
        run_config(**{field: value})
    assert field in one_line(exc) and "finite" in one_line(exc)


@pytest.mark.parametrize("written", [".nan", ".inf", "-.inf", "nan", "1e999"])
def test_non_finite_numbers_written_in_yaml_are_refused(written):
    with pytest.raises(ConfigError, match="give a finite number"):
        run_config(**parse_set([f"pso.c1={written}"]))


@pytest.mark.parametrize("field", ["terl.ratio", "pso.c1", "td3.tau"])
def test_true_false_is_not_a_number(field):
    with pytest.raises(ConfigError) as exc:
        run_config(**{field: True})
    assert field in one_line(exc) and "not true/false" in one_line(exc)


def test_numbers_given_as_strings_or_ints_still_coerce():
    cfg = run_config(**{"td3.actor_lr": "3e-4", "pso.c1": 2, "terl.ratio": "0.5"})
    assert (cfg.td3.actor_lr, cfg.pso.c1, cfg.terl.ratio) == (3e-4, 2.0, 0.5)
    assert isinstance(cfg.pso.c1, float)


def test_a_run_that_can_make_no_update_is_warned_about_before_it_starts(tmp_path, capsys, monkeypatch):
    from terl_ray import run as cli

    # At equality the last episode's steps still reach learning_starts: that run trains.
    assert no_update_note(run_config(**{"total_steps": 20_000, "td3.learning_starts": 20_000})) is None
    note = no_update_note(run_config(**{"total_steps": 20_000, "td3.learning_starts": 20_001}))
    assert "td3.learning_starts = 20001" in note and "no gradient updates" in note and "\n" not in note

    def no_ray(*_a, **_k):
        raise RuntimeError("stop here")

    monkeypatch.setattr(cli, "init_ray", no_ray)
    assert cli.main(["--set", "td3.learning_starts=50000", "--out", str(tmp_path / "r")]) == 3
    err = capsys.readouterr().err
    assert err.index("warning: td3.learning_starts = 50000") < err.index("Ray did not start")


# ----------------------------------------------------------------------- the run CLI's flags


def resolve(argv: list[str]):
    return resolve_config(build_parser().parse_args(argv))


@pytest.mark.parametrize("argv, flag", [(["--pop-size", "3"], "--pop-size"), (["--ratio", "0.5"], "--ratio"),
                                        (["--set", "terl.pop_size=2"], "--set terl.pop_size")])
def test_td3_refuses_a_population_or_ratio_it_would_override(argv, flag):
    with pytest.raises(ConfigError) as exc:
        resolve(["--algo", "td3", *argv])
    msg = one_line(exc)
    assert "--algo td3 fixes" in msg and f"drop {flag}" in msg


def test_td3_accepts_the_values_it_fixes():
    cfg = resolve(["--algo", "td3", "--pop-size", "1", "--ratio", "1.0"])
    assert (cfg.terl.pop_size, cfg.terl.ratio) == (1, 1.0)


def test_pop_size_of_a_population_method_is_checked_as_that_methods_field():
    with pytest.raises(ConfigError) as exc:
        resolve(["--algo", "erl", "--pop-size", "0"])
    assert one_line(exc).startswith("erl.pop_size = 0 is invalid")
    cfg = resolve(["--algo", "erl", "--pop-size", "4"])
    assert cfg.erl.pop_size == 4 and cfg.terl.pop_size == run_config().terl.pop_size
    cfg = resolve(["--set", "algo=pderl", "--pop-size", "3"])  # the method named through --set alike
    assert cfg.pderl.pop_size == 3


@pytest.mark.parametrize("argv, msg", [(["--num-cpus", "0"], "--num-cpus 0"),
                                       (["--progress-every", "-5"], "--progress-every -5")])
def test_bad_cli_numbers_are_refused_before_anything(tmp_path, argv, msg):
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=msg):
        prepare([*argv, "--out", str(out)])
    assert not out.exists()


# ----------------------------------------------------------------------- environments


@pytest.mark.parametrize("env_id, picked", [("Pendulum", "Pendulum-v1"), ("MountainCarContinuous",
                                                                           "MountainCarContinuous-v0")])
def test_an_id_without_a_version_is_refused_naming_the_one_gymnasium_would_pick(env_id, picked):
    with pytest.raises(ConfigError) as exc:
        check_env(env_id)
    assert f"gymnasium would pick {picked!r}" in one_line(exc)
    assert check_env(picked).env_id == picked


# ----------------------------------------------------------------------- output folders


def test_out_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep me")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        new_run_dir(f)
    assert f.read_text() == "keep me"


def test_out_below_a_file_or_inside_an_exported_run_is_refused(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep me")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        new_run_dir(f / "sub")
    exported = tmp_path / "results" / "Hopper-v5" / "terl-s0"  # the layout results/ keeps
    exported.mkdir(parents=True)
    (exported / "config.yaml").write_text("env: Hopper-v5\n")
    (exported / "events.jsonl.gz").write_bytes(b"")
    with pytest.raises(ConfigError, match="lies inside the run folder"):
        new_run_dir(exported / "x")


def test_resume_of_a_file_says_so(tmp_path):
    f = tmp_path / "afile"
    f.write_text("")
    with pytest.raises(ConfigError, match="is a file: give the run folder"):
        prepare_resume(f, {})


def test_train_refuses_a_population_for_td3_and_a_gpu_its_ray_lacks(tmp_path, monkeypatch):
    import ray

    from terl_ray import api

    with pytest.raises(ConfigError) as exc:
        api.train("Pendulum-v1", algo="td3", terl={"pop_size": 3}, out=tmp_path / "a", local=True)
    assert "algo = 'td3' fixes terl.pop_size = 1" in one_line(exc)
    assert not (tmp_path / "a").exists()
    # A Ray already connected, without GPUs: train() would wait for one forever.
    monkeypatch.setattr(api, "_ray_started", lambda: True)
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 2.0})
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(ConfigError) as exc:
        api.train("Pendulum-v1", resources={"gpus_per_individual": 0.5}, td3={"device": "auto"},
                  out=tmp_path / "b")
    assert "the Ray this process is connected to has none" in one_line(exc)
    assert not (tmp_path / "b").exists()


def test_the_resume_gpu_refusal_does_not_ask_for_a_config_change(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError) as exc:
        check_gpu(run_config(**{"td3.device": "cuda"}), resuming=True)
    assert "resume it where there is one" in one_line(exc) and "td3.device: cpu" not in one_line(exc)


def test_out_inside_an_existing_run_is_refused(tmp_path):
    run = tmp_path / "oldrun"
    run.mkdir()
    (run / "config.yaml").write_text("env: Pendulum-v1\n")
    (run / "events.jsonl").write_text("")
    with pytest.raises(ConfigError) as exc:
        new_run_dir(run / "sub" / "deeper")
    assert "lies inside the run folder" in one_line(exc) and str(run) in one_line(exc)
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "events.jsonl"]
    assert new_run_dir(tmp_path / "beside").is_dir()  # beside a run is fine


# ----------------------------------------------------------------------- GPUs


@pytest.mark.parametrize("sets, field", [({"td3.device": "cuda"}, "td3.device"),
                                         ({"td3.device": "cuda:1"}, "td3.device"),
                                         ({"td3.device": "auto", "resources.gpus_per_individual": 0.2},
                                          "resources.gpus_per_individual")])
def test_a_gpu_asked_for_on_a_machine_without_one_is_refused(monkeypatch, sets, field):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError) as exc:
        check_gpu(run_config(**sets))
    assert one_line(exc).startswith(f"{field} = ")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    check_gpu(run_config(**sets))  # with a GPU: nothing to refuse
    check_gpu(run_config(**{"td3.device": "auto"}))  # 'auto' without GPUs asked: the CPU


def test_the_cli_checks_gpus_only_for_a_local_ray(monkeypatch, tmp_path):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(ConfigError, match="asks for a GPU"):
        prepare(["--set", "td3.device=cuda", "--out", str(tmp_path / "a")])
    assert not (tmp_path / "a").exists()
    # Joining a cluster: its workers may have the GPUs this driver lacks.
    _, prep = prepare(["--set", "td3.device=cuda", "--address", "auto", "--out", str(tmp_path / "b")])
    assert prep.cfg.td3.device == "cuda"


# ----------------------------------------------------------------------- one writer per run folder


HOLDER = """
import sys, time
from terl_ray.core.outputs import hold_run_dir
fd = hold_run_dir(sys.argv[1])
print("held", flush=True)
time.sleep(60)
"""


def test_a_run_folder_is_held_by_one_writer(tmp_path):
    fd = hold_run_dir(tmp_path)
    try:
        with pytest.raises(ConfigError) as exc:
            hold_run_dir(tmp_path)
        assert "being written by another process" in one_line(exc)
    finally:
        os.close(fd)
    os.close(hold_run_dir(tmp_path))  # released: free again


def test_resume_and_execute_refuse_a_folder_another_process_writes(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    log = run / "events.jsonl"
    log.write_text('{"kind": "start", "t": 0}\n{"kind": "test", "t": 1000}\n')
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])})
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match="being written by another process"):
            prepare_resume(run, {})
        cfg = run_config(env="Pendulum-v1", total_steps=2_000, **{"td3.learning_starts": 100})
        with pytest.raises(ConfigError, match="being written by another process"):
            execute(Prepared(cfg, run, run / "checkpoints" / "step_0000001000", 1), progress="off", local=True)
        assert log.read_text().count("\n") == 2  # not cut back to the checkpoint
        assert sorted(p.name for p in run.iterdir()) == ["events.jsonl"]
    finally:
        holder.kill()
        holder.wait()
    deadline = time.time() + 10
    while time.time() < deadline:  # the lock goes with the process
        try:
            os.close(hold_run_dir(run))
            break
        except ConfigError:
            time.sleep(0.1)
    else:
        pytest.fail("the folder stayed held after its holder died")
    # Free again: the resume now fails for what the folder lacks, not for the lock.
    with pytest.raises(ConfigError) as exc:
        prepare_resume(run, {})
    assert "being written" not in str(exc.value)


def test_the_run_folder_is_let_go_when_the_run_fails(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    cfg = run_config(env="Pendulum-v1", total_steps=2_000, **{"td3.learning_starts": 100})
    with pytest.raises(Exception) as exc:  # no such checkpoint to resume from
        execute(Prepared(cfg, run, run / "checkpoints" / "step_0000001000", 0), progress="off", local=True)
    assert not isinstance(exc.value, ConfigError) or "being written" not in str(exc.value)
    os.close(hold_run_dir(run))  # free again


def test_train_says_how_to_go_on_when_ray_does_not_start_and_leaves_no_run_folder(tmp_path, monkeypatch):
    import terl_ray.service.driver as driver
    from terl_ray import api

    def no_ray(*_a, **_k):
        raise RuntimeError("The current node timed out during startup.\nmore detail")

    monkeypatch.setattr(driver, "init_ray", no_ray)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(RuntimeError) as err:
        api.train("Pendulum-v1", total_steps=2000, out=tmp_path / "r")
    assert str(err.value) == ("Ray did not start (The current node timed out during startup.): retry, "
                              "pass address= of a running cluster, or train(..., local=True)")
    assert not (tmp_path / "r").exists()
