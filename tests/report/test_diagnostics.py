"""The event-log diagnostics of the report (terl_ray.analysis.diagnostics).

Two kinds of check: a hand-written event log whose counts are worked out by hand below, and
a real run (Coordinator + LocalPopulation, stage 2 included) whose diagnostics must agree
with the state the run itself ended in: the learners' own update counters, the controller's
b and B, and the stage record that results.stage2_start reads.
"""

from __future__ import annotations

import gzip
import json
import shutil
import time

import pytest
import yaml

from terl_ray.analysis.diagnostics import COLUMNS, diagnostics_table, markdown, run_diagnostics


def _ev(t, ind, fit, B, b, stage=1, trained=None, updates=0, copied=False, steps=100):
    return {"kind": "evaluation", "t": t, "stage": stage, "individual": ind, "fitness": fit, "steps": steps,
            "B": B, "b": b, "e": ind, "copied_to_best": copied, "trained": trained, "updates": updates}


def _hand_run(path, algo="terl", ratio=0.25, seed=3):
    path.mkdir(parents=True)
    (path / "config.yaml").write_text(yaml.safe_dump(
        {"algo": algo, "env": "Pendulum-v1", "seed": seed, "total_steps": 1000,
         "terl": {"pop_size": 2, "ratio": ratio}}))
    (path / "tests.csv").write_text("t,stage,individual,return_mean\n500,2,1,-300.0\n")
    recs = [
        {"kind": "iteration", "t": 0, "stage": 1, "b": 0},
        _ev(100, 0, -500.0, [-500.0, None], 0),
        _ev(200, 1, -400.0, [-500.0, -400.0], 1, trained=1, updates=100),  # b: 0 -> 1
        {"kind": "pso", "t": 200, "stage": 1, "gbest": 1},
        _ev(300, 0, -450.0, [-450.0, -400.0], 1, trained=0, updates=100),
        {"kind": "restore", "t": 300, "individual": 0, "lost_updates": 40},  # 0 keeps 60
        {"kind": "stage", "t": 300, "stage": 2},
        _ev(400, 0, -300.0, [-450.0, -300.0], 1, stage=2, trained=1, updates=100, copied=True),
        {"kind": "pso", "t": 400, "stage": 2, "gbest": 1},
        {"kind": "pso", "t": 450, "stage": 2, "gbest": 1},
        _ev(450, 1, -320.0, [-450.0, -300.0], 1, stage=2, trained=1, updates=50, steps=50),  # b's own episode
        _ev(500, 0, -350.0, [-450.0, -300.0], 1, stage=2, trained=1, updates=100),
        {"kind": "test", "t": 500, "stage": 2, "individual": 1, "return_mean": -300.0},
    ]
    (path / "events.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return path


def test_hand_counted_log(tmp_path):
    d = run_diagnostics(_hand_run(tmp_path / "run"))
    expected = {
        "algorithm": "terl", "seed": 3, "pop_size": 2, "last_t": 500, "stage2_t": 300,
        "pso_stage1": 1, "pso_stage2": 2, "copies": 1, "first_copy_t": 400,
        "b_changes": 1, "b_final": 1, "b_since_t": 200, "B_b_final": -300.0,
        # individual 1 trained 100 in stage 1 and 100 + 50 + 100 in stage 2; individual 0
        # trained 100 and lost 40 of them to a restore.
        "updates_b": 350, "updates_b_stage1": 100, "updates_b_stage2": 250, "updates_total": 410,
        # stage 2: explorer episodes of 100 and 100 steps, b's own of 50
        "stage2_steps": 250, "b_steps_stage2": 50, "b_share_stage2": 0.2,
        "updates_b_vs_td3": None,  # filled by diagnostics_table, from the TD3 runs beside
        "explorer_episodes_stage2": 2, "explorer_best_stage2": -300.0, "explorer_mean_stage2": -325.0,
    }
    assert {k: d[k] for k in expected} == expected
    assert set(d) == set(COLUMNS)


def test_gzipped_log_reads_the_same_and_other_folders_give_none(tmp_path):
    plain = _hand_run(tmp_path / "plain")
    gz = tmp_path / "gz"
    shutil.copytree(plain, gz)
    with open(gz / "events.jsonl", "rb") as src, gzip.open(gz / "events.jsonl.gz", "wb") as dst:
        dst.write(src.read())
    (gz / "events.jsonl").unlink()
    a, b = run_diagnostics(plain), run_diagnostics(gz)
    assert {k: v for k, v in a.items() if k != "run_dir"} == {k: v for k, v in b.items() if k != "run_dir"}
    # An ERL-family run logs generations, not Algorithm 1's records; a folder without a log.
    assert run_diagnostics(_hand_run(tmp_path / "erl", algo="erl")) is None
    (gz / "events.jsonl.gz").unlink()
    assert run_diagnostics(gz) is None
    df = diagnostics_table(tmp_path)  # plain only: erl is not TERL/TD3, gz has no log now
    assert list(df.columns) == COLUMNS and len(df) == 1 and df.iloc[0]["copies"] == 1
    md = markdown(df)
    assert "| 300 | 1 / 2 | 1 (400) | 1, 1 (200) | -300.0 | 350 (100) | 410 | 20% | – | 2: -300.0, -325.0 |" in md


def test_an_ablation_run_is_named_by_its_variant_and_listed_after_the_preset(tmp_path):
    # An exploration-only run of seed 0 sorts by seed before the preset's seed 3 and, labelled
    # by algorithm alone, read as "TERL" beside the paper preset's runs in the report.
    _hand_run(tmp_path / "a-ablation", ratio=1.0, seed=0)
    _hand_run(tmp_path / "b-preset", seed=3)
    df = diagnostics_table(tmp_path)
    assert list(df["variant"]) == ["terl", "exploration-only"]
    rows = [line.split(" | ")[1:3] for line in markdown(df).splitlines() if line.startswith("| Pendulum-v1")]
    assert rows == [["TERL", "3"], ["TERL (exploration-only)", "0"]]
    named = markdown(df, label=lambda v: v.upper())
    assert "| Pendulum-v1 | EXPLORATION-ONLY | 0 |" in named and "| Pendulum-v1 | TERL | 3 |" in named


def test_b_updates_against_td3_are_the_mean_over_the_td3_runs_of_the_task(tmp_path):
    _hand_run(tmp_path / "terl")
    # two finished TD3 runs of the same task and budget: mean 700 updates; one that stopped at
    # t = 500 and one of another budget do not count
    for k, (updates, t, budget) in enumerate(((600, 1000, 1000), (800, 1000, 1000), (100, 500, 1000),
                                               (5000, 5000, 5000))):
        d = tmp_path / f"td3-{k}"
        d.mkdir()
        (d / "config.yaml").write_text(yaml.safe_dump({"algo": "td3", "env": "Pendulum-v1", "seed": k,
                                                       "total_steps": budget}))
        (d / "tests.csv").write_text(f"t,stage,individual,return_mean\n{t},1,0,-200.0\n")
        recs = [_ev(t, 0, -200.0, [-200.0], 0, trained=0, updates=updates, steps=t)]
        (d / "events.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    df = diagnostics_table(tmp_path).set_index("algorithm")
    assert df.loc["terl", "updates_b_vs_td3"] == pytest.approx(350 / 700)
    assert df.loc["td3", "updates_b_vs_td3"].isna().all()  # TD3's own rows compare with nothing
    assert (df.loc["td3", "b_share_stage2"].isna()).all()  # no stage 2


def test_a_real_run_agrees_with_the_state_it_ended_in(tmp_path):
    from terl_ray.analysis.results import stage2_start
    from terl_ray.loops.coordinator import Coordinator, LocalPopulation
    from terl_ray.core.outputs import EventLog, summarise, write_config, write_summary, write_tests_csv
    from terl_ray.run import build_parser, resolve_config

    from .conftest import TINY_ARGS

    out = tmp_path / "run"
    # ratio 0.5: stage 2 starts half way, so copies into b and stage-2 explorers can occur.
    cfg = resolve_config(build_parser().parse_args([*TINY_ARGS, "--seed", "1", "--ratio", "0.5", "--out", str(out)]))
    out.mkdir()
    write_config(out, cfg)
    log = EventLog(out / "events.jsonl")
    pop = LocalPopulation(cfg)
    coord = Coordinator(cfg, pop, sinks=[log])
    t0 = time.perf_counter()
    try:
        events = coord.run()
    finally:
        log.close()
    write_tests_csv(out, events)
    write_summary(out, summarise(cfg, events, time.perf_counter() - t0))

    d = run_diagnostics(out)
    learner_updates = [ind.learner.total_it for ind in pop.individuals]
    assert d["updates_total"] == sum(learner_updates) == sum(coord.updates_by) > 0
    assert d["b_final"] == coord.ctrl.b
    assert d["updates_b"] == learner_updates[coord.ctrl.b]
    assert d["B_b_final"] == pytest.approx(coord.ctrl.B[coord.ctrl.b])
    assert d["stage2_t"] == stage2_start(out) is not None
    assert d["last_t"] == coord.ctrl.t
    assert d["pso_stage1"] + d["pso_stage2"] == sum(e["kind"] == "pso" for e in events) > 0
    stage2_evals = [e for e in events if e["kind"] == "evaluation" and e["stage"] == 2]
    assert d["copies"] == sum(bool(e.get("copied_to_best")) for e in events if e["kind"] == "evaluation")
    assert d["explorer_episodes_stage2"] == sum(e["individual"] != e["b"] for e in stage2_evals) > 0
    # Every environment step is in one evaluated episode: stage 1's and stage 2's add up to t.
    stage1_steps = sum(e["steps"] for e in events if e["kind"] == "evaluation" and e["stage"] == 1)
    assert stage1_steps + d["stage2_steps"] == coord.ctrl.t
    # b never changes in stage 2: its steps there are those of the final b's episodes
    assert d["b_steps_stage2"] == sum(e["steps"] for e in stage2_evals if e["individual"] == coord.ctrl.b)
    assert 0 <= d["b_steps_stage2"] < d["stage2_steps"]
    assert d["b_share_stage2"] == pytest.approx(d["b_steps_stage2"] / d["stage2_steps"])
    assert d["updates_b_stage1"] + d["updates_b_stage2"] == learner_updates[coord.ctrl.b]
