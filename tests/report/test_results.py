"""terl_ray.analysis.results on real runs: discovery, the tidy frame, stage 2, final returns, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import yaml

from terl_ray.analysis import results
from terl_ray.analysis.results import NoRunsError, RepeatedRunError, final_returns, list_runs, load_runs, stage2_start, to_parquet

from . import independent as ind


def test_cli_and_in_process_folders_have_the_same_layout(runset):
    """The in-process runs stand in for CLI runs only if their folders look the same."""
    other = runset.terl[1]
    for name in ("config.yaml", "events.jsonl", "tests.csv", "summary.json"):
        assert (runset.cli_run / name).is_file() and (other / name).is_file(), name
    assert (runset.cli_run / "tests.csv").read_text().splitlines()[0] == (other / "tests.csv").read_text().splitlines()[0]
    a, b = ind.config(runset.cli_run), ind.config(other)
    assert a.keys() == b.keys() and a["terl"].keys() == b["terl"].keys()
    assert {k: v for k, v in a.items() if k != "seed"} == {k: v for k, v in b.items() if k != "seed"}
    td3 = ind.config(runset.td3[0])
    assert td3["algo"] == "td3" and td3["terl"]["pop_size"] == 1


def test_load_runs_mixes_run_and_experiment_folders(runset):
    df = load_runs(runset.cli_run, runset.single / "td3-s0", runset.exp)
    for col in ("algorithm", "variant", "env", "seed", "t", "stage", "return_mean", "return_std", "individual",
                "run_dir", "pop_size", "ratio", "stage2_t"):
        assert col in df.columns, col
    want = {str(p.resolve()) for p in (runset.cli_run, runset.single / "td3-s0", runset.exploration_only,
                                       runset.exploitation_only)}
    assert set(df["run_dir"]) == want
    # one row per test of each run, with that run's numbers
    for rd in want:
        rows = ind.tests(rd)
        got = df[df["run_dir"] == rd].sort_values("t")
        assert len(got) == len(rows)
        assert got["t"].tolist() == sorted(r["t"] for r in rows)
        by_t = {r["t"]: r for r in rows}
        for _, r in got.iterrows():
            assert r["return_mean"] == pytest.approx(by_t[r["t"]]["return_mean"])
            assert r["stage"] == by_t[r["t"]]["stage"]
        cfg = ind.config(rd)
        assert set(got["env"]) == {cfg["env"]} and set(got["seed"]) == {cfg["seed"]}
        assert set(got["variant"]) == {ind.variant(cfg)}
        assert set(got["pop_size"]) == {cfg["terl"]["pop_size"]}


def test_whole_folder_once_and_no_duplicates(runset):
    df = load_runs(runset.root)
    assert set(df["run_dir"]) == {str(p) for p in ind.run_dirs(runset.root)}
    assert len(ind.run_dirs(runset.root)) == 6
    again = load_runs(runset.root, runset.cli_run, runset.exp)  # overlapping paths count once
    assert len(again) == len(df)
    assert sorted(df["variant"].unique()) == ["exploitation-only", "exploration-only", "td3", "terl"]
    assert set(df[df["algorithm"] == "td3"]["variant"]) == {"td3"}


def test_stage2_start_matches_the_event_log(runset):
    for rd in ind.run_dirs(runset.root):
        assert stage2_start(rd) == ind.stage2_t(rd)
    assert stage2_start(runset.exploration_only) is None  # ratio 1.0: stage 2 never begins
    assert stage2_start(runset.exploitation_only) == 0  # ratio 0.0: it begins at once
    df = load_runs(runset.root)
    for rd, g in df.groupby("run_dir"):
        s2 = ind.stage2_t(rd)
        assert g["stage2_t"].isna().all() if s2 is None else (g["stage2_t"] == s2).all()
        # the tests' own stage agrees: tests before stage 2 began are stage 1
        if s2 is not None:
            assert (g[g["t"] < s2]["stage"] == 1).all()


def test_final_returns_is_each_runs_last_test(runset):
    df = load_runs(runset.root)
    fin = final_returns(df)
    assert len(fin) == df["run_dir"].nunique() == len(set(fin["run_dir"]))
    for _, r in fin.iterrows():
        t, ret = ind.final_return(r["run_dir"])
        assert r["t"] == t and r["return_mean"] == pytest.approx(ret)
        assert r["t"] >= ind.config(r["run_dir"])["total_steps"]  # a final test at the last step


def test_parquet_round_trip(runset, tmp_path):
    df = load_runs(runset.root)
    p = to_parquet(df, tmp_path / "deep" / "results.parquet")
    back = pd.read_parquet(p)
    assert list(back.columns) == list(df.columns) and len(back) == len(df)
    pd.testing.assert_series_equal(back["return_mean"], df["return_mean"], check_names=False)
    assert back["run_dir"].astype(str).tolist() == df["run_dir"].astype(str).tolist()


def test_list_runs_counts_tests(runset):
    runs = list_runs(runset.root)
    assert len(runs) == 6
    for _, r in runs.iterrows():
        rows = ind.tests(r["run_dir"])
        assert r["num_tests"] == len(rows) and r["last_t"] == max(x["t"] for x in rows)
        assert bool(r["complete"]) == (Path(r["run_dir"]) / "summary.json").is_file()


@pytest.mark.parametrize("algo,ratio,want", [
    ("terl", 0.25, "terl"), ("terl", 1.0, "exploration-only"), ("terl", 0.0, "exploitation-only"),
    ("terl", 0.5, "ratio=0.5"), ("terl", None, "terl"), ("td3", 1.0, "td3"), ("ppo", None, "ppo"),
    ("sac", 0.0, "sac"),
])
def test_variant_names(algo, ratio, want):
    assert results.variant_name(algo, ratio) == want


def test_the_same_run_in_two_folders_is_refused(runset, tmp_path, capsys):
    # a results folder and a copy of it (e.g. the 3-seed study and the 10-seed study that holds
    # its seeds 0-2): counted twice, one run would be two seeds and narrow every interval
    copy = tmp_path / "copy" / "run"
    shutil.copytree(runset.cli_run, copy)
    with pytest.raises(RepeatedRunError, match="the same run twice") as exc:
        load_runs(runset.cli_run, tmp_path / "copy")
    assert str(runset.cli_run.resolve()) in str(exc.value) and str(copy.resolve()) in str(exc.value)
    assert "pass the folders so that each run is in one" in str(exc.value)
    # how it was hosted does not make it another run; another setting under the same label does
    cfg = yaml.safe_load((copy / "config.yaml").read_text())
    (copy / "config.yaml").write_text(yaml.safe_dump({**cfg, "checkpoint_every": 123, "resources": {"x": 1}}))
    with pytest.raises(RepeatedRunError):
        load_runs(runset.cli_run, tmp_path / "copy")
    (copy / "config.yaml").write_text(yaml.safe_dump({**cfg, "terl": {**cfg["terl"], "sigma": 0.05}}))
    assert len(load_runs(runset.cli_run, tmp_path / "copy")) == 2 * len(load_runs(runset.cli_run))
    # runs with no seed on record are not compared
    (copy / "config.yaml").write_text(yaml.safe_dump({k: v for k, v in cfg.items() if k != "seed"}))
    if (copy / "summary.json").exists():
        summary = json.loads((copy / "summary.json").read_text())
        (copy / "summary.json").write_text(json.dumps({k: v for k, v in summary.items() if k != "seed"}))
    shutil.copytree(copy, tmp_path / "copy" / "run2")
    assert load_runs(tmp_path / "copy")["seed"].isna().all()
    assert len(load_runs(tmp_path / "copy")) == 2 * len(load_runs(runset.cli_run))
    shutil.rmtree(tmp_path / "copy" / "run2")
    # another seed of the same method is another run
    cfg["seed"] = int(cfg["seed"]) + 100
    (copy / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert len(load_runs(runset.cli_run, tmp_path / "copy")) == 2 * len(load_runs(runset.cli_run))
    # the report's command says so in one line and writes nothing
    from terl_ray.analysis import report

    shutil.copytree(runset.cli_run, tmp_path / "copy2" / "run")
    out = tmp_path / "report"
    assert report.main([str(runset.cli_run), str(tmp_path / "copy2"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: the same run twice") and "\n" not in err and not out.exists()


def test_baseline_layout_without_terl_sections(runset, tmp_path):
    """An RLlib-style run: config.yaml with no terl/td3 sections and no event log."""
    base = tmp_path / "exp" / "PPO_trial_0" / "driver_artifacts" / "run"
    base.mkdir(parents=True)
    shutil.copy(runset.td3[0] / "tests.csv", base / "tests.csv")
    (base / "config.yaml").write_text(yaml.safe_dump({"env": "Pendulum-v1", "algo": "ppo", "seed": 7,
                                                      "total_steps": 1200}))
    df = load_runs(tmp_path / "exp")
    assert set(df["algorithm"]) == {"ppo"} and set(df["variant"]) == {"ppo"}
    assert df["pop_size"].isna().all() and df["ratio"].isna().all()
    assert set(df["seed"]) == {7}
    rows = ind.tests(base)
    stage2_tests = [r["t"] for r in rows if r["stage"] == 2]
    # no event log: stage 2 falls back to the first test taken in stage 2
    assert stage2_start(base) == (min(stage2_tests) if stage2_tests else None)


def test_clear_errors(tmp_path, runset):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_runs(tmp_path / "nope")
    (tmp_path / "empty" / "a" / "b").mkdir(parents=True)
    with pytest.raises(NoRunsError, match="no runs under") as exc:
        load_runs(tmp_path / "empty")
    assert str(tmp_path / "empty") in str(exc.value)
    with pytest.raises(NoRunsError):
        load_runs()
    with pytest.raises(NoRunsError):  # one good path does not hide a bad one
        load_runs(runset.cli_run, tmp_path / "empty")
    # a run that has not reached its first test yet
    young = tmp_path / "young"
    young.mkdir()
    shutil.copy(runset.cli_run / "config.yaml", young / "config.yaml")
    (young / "tests.csv").write_text((runset.cli_run / "tests.csv").read_text().splitlines()[0] + "\n")
    with pytest.raises(NoRunsError, match="none has a test yet"):
        load_runs(young)
    mixed = load_runs(young, runset.cli_run)
    assert set(mixed["run_dir"]) == {str(runset.cli_run.resolve())}
    runs = list_runs(young, runset.cli_run)
    assert sorted(runs["num_tests"].tolist())[0] == 0


def test_checkpoints_are_not_runs(runset):
    """The CLI keeps checkpoints inside the run folder; discovery does not descend there."""
    assert (runset.cli_run / "checkpoints").is_dir()
    found = results.find_run_dirs(runset.single)
    assert all("checkpoints" not in p.parts for p in found) and len(found) == 4


def test_tune_checkpoint_copies_are_not_runs(runset, tmp_path):
    """A Tune trial folder keeps checkpoint_NNNNNN/ copies of config.yaml and tests.csv;
    only the trial's own run counts, even while the trial has not written tests.csv yet."""
    trial = tmp_path / "exp" / "terl-Pendulum-v1-s0_00000"
    snap = trial / "checkpoint_000000"
    snap.mkdir(parents=True)
    for name in ("config.yaml", "tests.csv", "events.jsonl"):
        shutil.copy(runset.cli_run / name, snap / name)
    with pytest.raises(NoRunsError):
        load_runs(tmp_path / "exp")
    for name in ("config.yaml", "tests.csv", "events.jsonl"):
        shutil.copy(runset.cli_run / name, trial / name)
    assert results.find_run_dirs(tmp_path / "exp") == [trial.resolve()]


def test_a_nan_test_return_breaks_no_reader(runset, tmp_path):
    """A test whose return was non-finite (logged as null): tests.csv, the summary (strict
    JSON), the learning curve, the results table, the report and the driver's best-test
    count all read it; the finite tests around it are what they report."""
    import json
    import shutil

    from terl_ray.core.outputs import EventLog, plot_learning_curve, read_events, summarise, write_summary, write_tests_csv
    from terl_ray.analysis.report import build
    from terl_ray.run import best_test_return
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.config import load_yaml

    run = tmp_path / "nan-run"
    shutil.copytree(runset.td3[0], run)
    events = read_events(run / "events.jsonl")
    k = max(i for i, e in enumerate(events) if e["kind"] == "test" and not e.get("final"))
    events[k] = dict(events[k], return_mean=float("nan"), returns=[float("nan"), 1.0])
    (run / "events.jsonl").unlink()
    log = EventLog(run / "events.jsonl")
    for e in events:
        log(e)
    log.close()
    back = read_events(run / "events.jsonl")
    assert back[k]["return_mean"] is None  # plain JSON: NaN written as null
    write_tests_csv(run, back)
    tests = pd.read_csv(run / "tests.csv")
    assert tests["return_mean"].isna().sum() == 1
    cfg = run_config(load_yaml(run / "config.yaml"))
    summary = summarise(cfg, back, 10.0)
    write_summary(run, summary)
    json.loads((run / "summary.json").read_text())  # strict JSON
    finite = [e["return_mean"] for e in back if e["kind"] == "test" and e["return_mean"] is not None]
    assert summary["best_return"] == max(finite) == best_test_return(back)
    assert plot_learning_curve(run, back, "nan").is_file()
    rep = build(run)
    assert len(rep.table) == 1 and rep.figures.get("fig3") is not None
    assert rep.df["return_mean"].isna().sum() == 1


def test_result_folders_with_a_gzipped_log_read_like_run_folders(runset, tmp_path):
    """Committed results keep config.yaml, tests.csv, summary.json and events.jsonl.gz
    (no checkpoints): the loader and the report read them like the original run."""
    import gzip

    from terl_ray.analysis.report import build

    rd = runset.terl[0]
    kept = tmp_path / "results" / "Pendulum-v1" / "terl-s0"
    kept.mkdir(parents=True)
    for name in ("config.yaml", "tests.csv", "summary.json"):
        shutil.copy(rd / name, kept / name)
    with open(rd / "events.jsonl", "rb") as src, gzip.open(kept / "events.jsonl.gz", "wb") as dst:
        dst.write(src.read())
    assert stage2_start(kept) == stage2_start(rd) is not None
    a, b = load_runs(rd), load_runs(kept)
    cols = ["t", "stage", "return_mean", "stage2_t"]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True))
    assert len(build(tmp_path / "results").table) == 1


def test_erl_rl_agent_tests_are_their_own_series(tmp_path):
    # ERL / PDERL record a test of their RL agent beside the champion's (tests.csv columns
    # rl_return, rl_return_std): a series 'erl/rl' with those numbers, the champion's as 'erl'.
    d = tmp_path / "erl-s0"
    d.mkdir()
    (d / "config.yaml").write_text(yaml.safe_dump({"env": "Pendulum-v1", "algo": "erl", "seed": 0,
                                                   "total_steps": 3000}))
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time,rl_return,rl_return_std\n"
                                 "1000,1,0,-1200.0,5.0,1.0,-1300.0,6.0\n"
                                 "2000,1,1,-900.0,4.0,2.0,-700.0,3.0\n"
                                 "3000,1,1,-800.0,2.0,3.0,,\n")
    df = results.load_run(d)
    champ, rl = df[df["variant"] == "erl"], df[df["variant"] == "erl/rl"]
    assert champ["return_mean"].tolist() == [-1200.0, -900.0, -800.0]
    assert rl["t"].tolist() == [1000, 2000] and rl["return_mean"].tolist() == [-1300.0, -700.0]
    assert rl["return_std"].tolist() == [6.0, 3.0] and set(rl["algorithm"]) == {"erl"}
    assert results.load_run(d).equals(df)
