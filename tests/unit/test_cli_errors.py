"""Bad input to the analysis and RLlib CLIs: one line on stderr naming the file or value and
the fix, exit 2, no traceback, before any expensive work, nothing written. No Ray, no
rollouts: the run folders are made by hand."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
import yaml

TESTS_HEADER = "t,stage,individual,return_mean,return_std,wall_time\n"


def hand_run(path: Path, algo: str = "td3", seed: int = 0, tests: str | None = None,
             events: list[dict] | None = None) -> Path:
    """A run folder as the writers of terl_ray.core.outputs leave it (two tests)."""
    path.mkdir(parents=True)
    cfg = {"algo": algo, "env": "Pendulum-v1", "seed": seed, "total_steps": 1000,
           "terl": {"pop_size": 1 if algo == "td3" else 2, "ratio": 0.25, "test_every": 500}}
    (path / "config.yaml").write_text(yaml.safe_dump(cfg), encoding="utf-8")
    body = tests if tests is not None else TESTS_HEADER + "500,1,0,-1200.5,10.0,1.0\n1000,1,0,-900.0,8.0,2.0\n"
    (path / "tests.csv").write_text(body, encoding="utf-8")
    if events is not None:
        with gzip.open(path / "events.jsonl.gz", "wt", encoding="utf-8") as fh:
            fh.writelines(json.dumps(e) + "\n" for e in events)
    return path


def one_line_error(capsys, rc: int, *names: str) -> str:
    """Assert exit 2 and one ``error:`` line on stderr naming each of ``names``; returns it."""
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


@pytest.fixture
def no_loading(monkeypatch):
    """Fail the test if the report starts loading runs (the checks must come first)."""
    import terl_ray.analysis.report as report

    def boom(*a, **k):
        raise AssertionError("the report loaded runs before refusing its --out")

    monkeypatch.setattr(report, "load_runs", boom)
    monkeypatch.setattr(report, "list_runs", boom)


# --------------------------------------------------------------------------- report


def test_report_names_a_tests_csv_without_its_columns(tmp_path, capsys):
    from terl_ray.report import main

    hand_run(tmp_path / "runs" / "good")
    bad = hand_run(tmp_path / "runs" / "bad", seed=1, tests="a,b\n1,2\n")
    rc = main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    line = one_line_error(capsys, rc, str(bad / "tests.csv"), "lacks column(s) return_mean, t")
    assert "restore" in line  # the fix
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("body, words", [
    ("", "is empty"),
    (TESTS_HEADER + "500,1,0,-1200.5,10.0,1.0\nlots,1,0,-900.0,8.0,2.0\n", "line 3: t = 'lots' is not a whole number"),
    (TESTS_HEADER + "500,1,0,high,10.0,1.0\n", "line 2: return_mean = 'high' is not a number"),
])
def test_report_names_a_tests_csv_it_cannot_read(tmp_path, capsys, body, words):
    from terl_ray.report import main

    bad = hand_run(tmp_path / "runs" / "bad", tests=body)
    rc = main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    one_line_error(capsys, rc, str(bad / "tests.csv"), words)


def test_report_names_a_config_yaml_it_cannot_parse(tmp_path, capsys):
    from terl_ray.report import main

    bad = hand_run(tmp_path / "runs" / "bad")
    (bad / "config.yaml").write_text("algo: td3\n  env: [Pendulum-v1\n", encoding="utf-8")
    rc = main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    one_line_error(capsys, rc, str(bad / "config.yaml"), "not a readable YAML config", "line 2")
    assert not (tmp_path / "out").exists()


def test_report_names_a_config_field_that_is_not_a_number(tmp_path, capsys):
    from terl_ray.report import main

    bad = hand_run(tmp_path / "runs" / "bad")
    (bad / "config.yaml").write_text("algo: td3\nenv: Pendulum-v1\nseed: zero\n", encoding="utf-8")
    rc = main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    one_line_error(capsys, rc, str(bad / "config.yaml"), "seed = 'zero'")


def test_report_names_a_damaged_event_log(tmp_path, capsys):
    from terl_ray.report import main

    bad = hand_run(tmp_path / "runs" / "bad", events=[{"kind": "stage", "t": 0, "stage": 1}] * 200)
    blob = (bad / "events.jsonl.gz").read_bytes()
    (bad / "events.jsonl.gz").write_bytes(blob[: len(blob) // 2])  # cut off mid-stream
    rc = main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    one_line_error(capsys, rc, str(bad / "events.jsonl.gz"), "event log cannot be read")


def test_report_refuses_an_out_that_is_a_file_before_loading(tmp_path, capsys, no_loading):
    from terl_ray.report import main

    hand_run(tmp_path / "runs" / "good")
    out = tmp_path / "earlier.md"
    out.write_text("an earlier result\n")
    rc = main([str(tmp_path / "runs"), "--out", str(out)])
    one_line_error(capsys, rc, f"--out {str(out)!r} is a file")
    rc = main([str(tmp_path / "runs"), "--out", str(out / "report")])
    one_line_error(capsys, rc, f"{str(out)!r} is a file")
    assert out.read_text() == "an earlier result\n"


def test_report_refuses_a_run_folder_as_out(tmp_path, capsys, no_loading):
    from terl_ray.report import main

    run = hand_run(tmp_path / "runs" / "good")
    before = sorted(p.name for p in run.iterdir())
    rc = main([str(tmp_path / "runs"), "--out", str(run)])
    one_line_error(capsys, rc, f"--out {str(run)!r} is a run folder")
    assert sorted(p.name for p in run.iterdir()) == before


def test_load_runs_raises_the_run_folder_error(tmp_path):
    from terl_ray.analysis.results import RunFolderError, list_runs, load_runs

    bad = hand_run(tmp_path / "bad", tests="a,b\n")
    for read in (load_runs, list_runs):
        with pytest.raises(RunFolderError, match="lacks column"):
            read(bad)
    (bad / "tests.csv").write_text(TESTS_HEADER)
    (bad / "config.yaml").write_text("- a list\n- not a config\n")
    with pytest.raises(RunFolderError, match="holds a YAML list"):
        load_runs(bad)


# --------------------------------------------------------------------------- diagnostics


def test_diagnostics_refuses_a_missing_or_empty_folder(tmp_path, capsys):
    from terl_ray.analysis.diagnostics import main

    rc = main([str(tmp_path / "nonexistent")])
    one_line_error(capsys, rc, "does not exist")
    (tmp_path / "empty").mkdir()
    rc = main(["--copies", str(tmp_path / "empty")])
    one_line_error(capsys, rc, "no runs under", str(tmp_path / "empty"))


def test_diagnostics_copies_names_a_terl_run_it_cannot_read(tmp_path, capsys):
    from terl_ray.analysis.diagnostics import main

    run = hand_run(tmp_path / "runs" / "terl-s0", algo="terl")  # no event log
    rc = main(["--copies", str(tmp_path / "runs")])
    one_line_error(capsys, rc, str(run), "without its event log")
    assert capsys.readouterr().out == ""
    (run / "events.jsonl.gz").write_bytes(b"not gzip")
    rc = main(["--copies", str(tmp_path / "runs")])
    one_line_error(capsys, rc, str(run / "events.jsonl.gz"), "event log cannot be read")
    rc = main([str(tmp_path / "runs")])  # the diagnostics table: the same refusal
    one_line_error(capsys, rc, str(run / "events.jsonl.gz"))


def test_diagnostics_copies_says_when_there_is_no_terl_run(tmp_path, capsys):
    from terl_ray.analysis.diagnostics import main

    hand_run(tmp_path / "runs" / "td3-s0", algo="td3")
    rc = main(["--copies", str(tmp_path / "runs")])
    one_line_error(capsys, rc, "no TERL run under")


def test_diagnostics_names_the_terl_runs_it_leaves_out(tmp_path, capsys):
    from terl_ray.analysis.diagnostics import main

    run = hand_run(tmp_path / "runs" / "terl-s0", algo="terl")  # no event log
    assert main([str(tmp_path / "runs")]) == 0
    got = capsys.readouterr()
    assert "no TERL or TD3 run with an event log" in got.out
    assert got.err.strip() == (f"note: {run}: a TERL/TD3 run without an event log (events.jsonl or "
                               "events.jsonl.gz), left out of the table")


# --------------------------------------------------------------------------- stats


def test_stats_measure_random_checks_every_env_first(capsys, monkeypatch):
    import terl_ray.analysis.stats as stats

    def boom(*a, **k):
        raise AssertionError("an episode ran before the ids were checked")

    monkeypatch.setattr(stats, "random_policy_score", boom)
    rc = stats.main(["--measure-random", "Pendulum-v1", "Foo-v0"])
    one_line_error(capsys, rc, "unknown environment 'Foo-v0'")
    rc = stats.main(["--measure-random", "Pendulum-v1", "--episodes", "0"])
    one_line_error(capsys, rc, "--episodes must be at least 1")


# --------------------------------------------------------------------------- RLlib baselines


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rllib_refuses_a_discrete_env_in_its_own_words(tmp_path, capsys, algo):
    from terl_ray.baselines.rllib import main

    rc = main(["--algo", algo, "--env", "CartPole-v1", "--out", str(tmp_path / "x"), "--no-progress"])
    line = one_line_error(capsys, rc, "'CartPole-v1' has a Discrete action space", f"RLlib {algo.upper()}")
    assert "TERL (TD3)" not in line
    assert not (tmp_path / "x").exists()


def test_rllib_says_in_one_line_when_ray_does_not_start(tmp_path, capsys, monkeypatch):
    """As the run CLI: a Ray that fails to start is exit 3 and one line, not a traceback; no run folder is left."""
    import terl_ray.baselines.rllib as rllib

    def no_ray(*_a, **_k):
        raise RuntimeError("The current node timed out during startup.\nmore detail")

    monkeypatch.setattr(rllib, "init_ray", no_ray)
    rc = rllib.main(["--algo", "sac", "--env", "Pendulum-v1", "--out", str(tmp_path / "x"), "--no-progress"])
    assert rc == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: Ray did not start (The current node timed out during startup.): "
                   "retry, or pass --address of a running cluster"]
    assert not (tmp_path / "x").exists()


def test_rllib_resume_checks_the_folder_before_asking_for_trust(tmp_path, capsys):
    from terl_ray.baselines.rllib import main

    rc = main(["--resume", str(tmp_path / "nonexistent")])
    line = one_line_error(capsys, rc, "no such run folder", str(tmp_path / "nonexistent"))
    assert "--trust-checkpoint" not in line
    (tmp_path / "empty").mkdir()
    rc = main(["--resume", str(tmp_path / "empty")])
    line = one_line_error(capsys, rc, "no checkpoint in")
    assert "--trust-checkpoint" not in line
    done = hand_run(tmp_path / "done", algo="ppo")
    (done / "summary.json").write_text("{}")
    rc = main(["--resume", str(done)])
    one_line_error(capsys, rc, "already complete")


def test_rllib_resume_and_run_refuse_a_folder_another_process_holds(tmp_path, capsys):
    import os

    from terl_ray.algorithms.config import run_config
    from terl_ray.baselines.rllib import main, run_rllib
    from terl_ray.core.config import ConfigError
    from terl_ray.core.outputs import hold_run_dir

    run = hand_run(tmp_path / "run", algo="sac")
    (run / "events.jsonl").write_text('{"kind": "start", "t": 0}\n{"kind": "test", "t": 500}\n')
    fd = hold_run_dir(run)  # a second open file description conflicts as another process would
    try:
        rc = main(["--resume", str(run)])
        one_line_error(capsys, rc, "being written by another process", str(run))
        with pytest.raises(ConfigError, match="being written by another process"):
            run_rllib(run_config(algo="sac", env="Pendulum-v1"), run, resume_from=run / "checkpoints" / "x",
                      kept_events=1, trust_checkpoint=True)
        assert (run / "events.jsonl").read_text().count("\n") == 2  # not cut back
    finally:
        os.close(fd)
