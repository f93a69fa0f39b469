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


def _ev(t, ind, fit, B, b, stage=1, trained=None, updates=0, copied=False):
    return {"kind": "evaluation", "t": t, "stage": stage, "individual": ind, "fitness": fit, "steps": 100,
            "B": B, "b": b, "e": ind, "copied_to_best": copied, "trained": trained, "updates": updates}


def _hand_run(path, algo="terl"):
    path.mkdir(parents=True)
    (path / "config.yaml").write_text(yaml.safe_dump(
        {"algo": algo, "env": "Pendulum-v1", "seed": 3, "total_steps": 1000,
         "terl": {"pop_size": 2, "ratio": 0.25}}))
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
        # individual 1 trained 100 in stage 1 and 2 x 100 in stage 2; individual 0 trained
        # 100 and lost 40 of them to a restore.
        "updates_b": 300, "updates_b_stage1": 100, "updates_total": 360,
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
    assert "| 300 | 1 / 2 | 1 (400) | 1, 1 (200) | -300.0 | 300 (100) | 360 | 2: -300.0, -325.0 |" in md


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
