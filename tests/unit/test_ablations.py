"""The paper's ablations: the two copy rules (``terl.copy_rule``), the ratio ends 0.0 and
1.0, the copy counts on committed logs, and the 30-trial grid file (no Ray here).

Expected values are worked out by hand from TERL-SPEC.md ("Ablations"); logs are
cross-checked against the independent replay in ``replay.py``.
"""

from __future__ import annotations

import copy
import math
import random
from pathlib import Path

import pytest

from terl_ray.algorithms.terl import TwoStageController
from terl_ray.algorithms.config import run_config
from terl_ray.core.config import ConfigError

from .replay import ReplayError, check_event_log, check_run_log
from .test_controller import drive_log, make, run_iteration

ROOT = Path(__file__).resolve().parents[2]
INF = math.inf


# --------------------------------------------------------------------------- the controller


def _stage2(rule):
    """Stage 1 (t < 600) leaves B = [5, 8, 2], b = 1, e = 2; then stage 2 begins."""
    c = TwoStageController(3, 100_000, ratio=0.006, learning_starts=0, copy_rule=rule)
    run_iteration(c, [5.0, 1.0, 1.0, 1.0, 8.0, 2.0])
    assert (c.b, c.e, c.B) == (1, 2, [5.0, 8.0, 2.0])
    rec = c.begin_iteration()
    assert rec["stage"] == 2 and rec["index_list"] == [2, 2, 2, 0, 1, 2]
    return c


def test_own_best_copies_an_explorer_that_beats_its_own_best_only():
    pop, own = _stage2("population_best"), _stage2("own_best")
    # 2 beats its own best (2) but not B[b] = 8: a copy under own_best only; B[b] stays 8.
    o_pop, o_own = pop.record(3.0, 100), own.record(3.0, 100)
    assert not o_pop.copied_to_best and o_own.copied_to_best
    assert o_pop.B == o_own.B == [5.0, 8.0, 3.0] and o_own.b == 1 and o_own.e == 2
    assert o_own.trained == 1  # stage 2 trains b, whoever was copied
    # No improvement of 2 (2.5 < 3): no copy under either rule.
    o_pop, o_own = pop.record(2.5, 100), own.record(2.5, 100)
    assert not o_pop.copied_to_best and not o_own.copied_to_best
    # 2 beats B[b]: both copy, and B[b] = B[i] (= max(B[b], B[i])).
    o_pop, o_own = pop.record(9.0, 100), own.record(9.0, 100)
    assert o_pop.copied_to_best and o_own.copied_to_best
    assert o_pop.B == o_own.B == [5.0, 9.0, 9.0]
    # Individual 0 below its own best (5): nothing; b (1) itself improves: nothing to copy.
    assert not own.record(4.0, 100).copied_to_best
    o = own.record(9.5, 100)
    assert o.individual == 1 and o.improved and not o.copied_to_best and o.B == [5.0, 9.5, 9.0]
    own.end_iteration()
    assert own.e == 1 and own.b == 1


def test_own_best_leaves_stage1_unchanged():
    fits = [-5.0, -6.0, -1.0, -7.0, -3.0, -0.5]
    outs = {r: run_iteration(TwoStageController(3, 10_000, ratio=1.0, learning_starts=0, copy_rule=r), fits)[1]
            for r in ("population_best", "own_best")}
    assert outs["population_best"] == outs["own_best"]
    assert [o.b for o in outs["own_best"]] == [0, 0, 0, 0, 0, 2] and not any(o.copied_to_best for o in outs["own_best"])


def test_copy_rule_is_validated():
    with pytest.raises(ValueError, match="copy_rule must be one of population_best, own_best"):
        TwoStageController(2, 100, copy_rule="best")
    with pytest.raises(ConfigError) as exc:
        run_config(**{"terl.copy_rule": "prose"})
    msg = str(exc.value)
    assert "\n" not in msg and "terl.copy_rule = 'prose' is invalid" in msg
    assert "population_best" in msg and "own_best" in msg
    assert run_config().terl.copy_rule == "population_best"
    assert run_config(**{"terl.copy_rule": "own_best"}).terl.copy_rule == "own_best"


def test_copy_rule_survives_a_checkpoint():
    c = _stage2("own_best")
    d = TwoStageController.from_state(copy.deepcopy(c.state()))
    assert d.copy_rule == "own_best"
    assert d.record(3.0, 100).copied_to_best == c.record(3.0, 100).copied_to_best is True


# --------------------------------------------------------------------------- the replay checker


def _ev(individual, fitness, B, b, e, copied, t, slot, it=1, stage=2, steps=100, trained=None, L=None):
    return {"kind": "evaluation", "iteration": it, "slot": slot, "stage": stage, "individual": individual,
            "fitness": fitness, "steps": steps, "t": t, "B": B, "L": L, "e": e, "b": b,
            "copied_to_best": copied, "trained": trained, "updates": 0 if trained is None else steps}


def _hand_log(copied):
    """Two individuals, 800 steps, ratio 0.5 (stage 2 from t = 400), learning from 1000
    (nobody trains), no PSO, one final test. Worked by hand from the spec:
    iteration 0 (stage 1, index_list [0, 0, 0, 1]): 0 scores -10, -12, -11, then 1 scores
    -20: B = [-10, -20], b = 0, e = 1 (L[e] = 0 is not > L[b] = 200, so e stays 1).
    Iteration 1 (stage 2, index_list [1, 1, 0, 1]): 1 scores -15, which beats its own
    best (-20) but not B[b] = -10: own_best copies it into b (B[b] stays max(-10, -15)),
    population_best does not. Then -16 (no improvement), 0 = b improves to -9, 1 scores -30.
    ``copied`` is the flag the log gives that slot.
    """
    ev = [
        {"kind": "iteration", "iteration": 0, "stage": 1, "t": 0, "e": 0, "b": 0, "index_list": [0, 0, 0, 1]},
        _ev(0, -10.0, [-10.0, None], 0, 0, False, 100, 0, it=0, stage=1, L=[0, 0]),
        _ev(0, -12.0, [-10.0, None], 0, 0, False, 200, 1, it=0, stage=1, L=[100, 0]),
        _ev(0, -11.0, [-10.0, None], 0, 0, False, 300, 2, it=0, stage=1, L=[200, 0]),
        _ev(1, -20.0, [-10.0, -20.0], 0, 1, False, 400, 3, it=0, stage=1, L=[200, 0]),
        {"kind": "stage", "t": 400, "stage": 2},
        {"kind": "iteration", "iteration": 1, "stage": 2, "t": 400, "e": 1, "b": 0, "index_list": [1, 1, 0, 1]},
        # The slot where the rules part: -15 > B[1] = -20, -15 < B[b] = -10.
        _ev(1, -15.0, [-10.0, -15.0], 0, 1, copied, 500, 0, L=[200, 0]),
        _ev(1, -16.0, [-10.0, -15.0], 0, 1, False, 600, 1, L=[200, 100]),
        _ev(0, -9.0, [-9.0, -15.0], 0, 0, False, 700, 2, L=[0, 100]),
        _ev(1, -30.0, [-9.0, -15.0], 0, 0, False, 800, 3, L=[0, 200]),
        {"kind": "test", "t": 800, "stage": 2, "individual": 0, "returns": [-9.5], "return_mean": -9.5, "final": True},
    ]
    return ev


HAND_ARGS = dict(pop_size=2, total_steps=800, ratio=0.5, learning_starts=1000, pso_intervals=(10_000, 10_000),
                 test_every=1000)


def test_hand_built_log_where_the_rules_decide_differently():
    with_copy, without = _hand_log(True), _hand_log(False)
    s = check_event_log(with_copy, **HAND_ARGS, copy_rule="own_best")
    assert s["copies"] == 1 and s["B"] == [-9.0, -15.0] and s["b"] == 0 and s["stage2_t"] == 400
    s = check_event_log(without, **HAND_ARGS, copy_rule="population_best")
    assert s["copies"] == 0 and s["B"] == [-9.0, -15.0]
    check_event_log(without, **HAND_ARGS)  # population_best is the default
    with pytest.raises(ReplayError, match="copied_to_best = False, replay says True"):
        check_event_log(without, **HAND_ARGS, copy_rule="own_best")
    with pytest.raises(ReplayError, match="copied_to_best = True, replay says False"):
        check_event_log(with_copy, **HAND_ARGS, copy_rule="population_best")
    with pytest.raises(ValueError, match="copy_rule"):
        check_event_log(without, **HAND_ARGS, copy_rule="prose")


def test_hand_built_log_own_best_keeps_the_larger_fitness_in_b():
    bad = _hand_log(True)
    bad[7]["B"] = [-15.0, -15.0]  # B[b] = B[i] (population_best's assignment) instead of max(B[b], B[i])
    with pytest.raises(ReplayError, match="B = "):
        check_event_log(bad, **HAND_ARGS, copy_rule="own_best")


def test_check_run_log_reads_the_rule_from_the_config():
    cfg = run_config(**{"total_steps": 800, "schedule": "sequential", "terl.pop_size": 2, "terl.ratio": 0.5,
                        "td3.learning_starts": 1000, "pso.interval_stage1": 10_000, "pso.interval_stage2": 10_000,
                        "terl.test_every": 1000, "terl.copy_rule": "own_best"})
    assert check_run_log(_hand_log(True), cfg)["copies"] == 1
    with pytest.raises(ReplayError):
        check_run_log(_hand_log(False), cfg)
    from terl_ray.core.config import to_dict

    d = to_dict(cfg)
    del d["terl"]["copy_rule"]  # a config.yaml written before the field: population_best
    assert check_run_log(_hand_log(False), d)["copies"] == 0


@pytest.mark.parametrize("seed", range(12))
def test_random_own_best_sequences_match_the_independent_replay(seed):
    rng = random.Random(100 + seed)
    n = rng.randint(2, 4)
    total = rng.randint(500, 4000)
    ratio = rng.choice([0.0, rng.random() * 0.5])
    ls = rng.choice([0, rng.randint(0, total)])
    pso = (rng.randint(50, 1500), rng.randint(20, 500))
    test_every = rng.randint(80, 1200)
    c = TwoStageController(n, total, ratio=ratio, learning_starts=ls, pso_interval_stage1=pso[0],
                           pso_interval_stage2=pso[1], test_every=test_every, copy_rule="own_best")
    ev = drive_log(c, lambda k, i: float(rng.choice([-50, -20, -10, -5, -1, 0, rng.uniform(-60, 5)])),
                   lambda k, i: rng.randint(5, 120))
    s = check_event_log(ev, n, total, ratio, ls, pso, test_every, copy_rule="own_best")
    assert s["t"] == c.t and s["B"] == c.B and s["L"] == c.L and s["b"] == c.b and s["e"] == c.e
    assert c.B[c.b] == max(c.B)


# --------------------------------------------------------------------------- the ratio ends


def _whole_run(ratio, rule="population_best", n=3, total=3000):
    c = TwoStageController(n, total, ratio=ratio, learning_starts=400, pso_interval_stage1=900,
                           pso_interval_stage2=300, test_every=1000, copy_rule=rule)
    rng = random.Random(5)
    recs, outs = [], []
    while not c.done:
        rec, o = run_iteration(c, [rng.uniform(-100, 0) + 5 * k for k in range(2 * n)], steps=100)
        recs.append(rec)
        outs += o
    return c, recs, outs


@pytest.mark.parametrize("rule", ["population_best", "own_best"])
def test_ratio_zero_b_is_zero_before_any_evaluation_and_only_b_trains(rule):
    c = TwoStageController(3, 3000, ratio=0.0, learning_starts=400, copy_rule=rule)
    assert c.b == 0 and c.e == 0 and c.stage_for(0) == 2  # spec: b = 0, stage 2 at t = 0
    c, recs, outs = _whole_run(0.0, rule)
    assert recs[0]["t"] == 0 and recs[0]["entered_stage2"] and recs[0]["b"] == 0
    assert recs[0]["index_list"] == [0, 0, 0, 0, 1, 2]
    assert not any(r["entered_stage2"] for r in recs[1:])  # the switch happens once, at t = 0
    assert {o.stage for o in outs} == {2} and {o.b for o in outs} == {0}
    assert {o.trained for o in outs} == {None, 0}  # nobody but b ever trains
    assert all((o.trained is None) == (o.t < 400) for o in outs)
    assert any(o.copied_to_best for o in outs)  # explorers' actors do reach b
    assert [o.t for o in outs if o.pso_due][:2] == [300, 600]  # the stage-2 interval from the start
    assert all(r["index_list"][:3] == [0, 0, 0] for r in recs)  # e = b = 0 after every iteration


def test_ratio_one_never_switches_and_every_individual_trains_itself():
    c, recs, outs = _whole_run(1.0)
    assert not any(r["entered_stage2"] for r in recs) and {o.stage for o in outs} == {1}
    assert all(o.trained == (o.individual if o.t >= 400 else None) for o in outs)
    assert {o.trained for o in outs} - {None} == {0, 1, 2}
    assert not any(o.copied_to_best for o in outs)
    assert len({o.b for o in outs}) > 1  # b follows the best individual
    assert [o.t for o in outs if o.pso_due][:2] == [900, 1800]  # the stage-1 interval throughout
    # own_best changes nothing without a stage 2.
    _, _, outs_own = _whole_run(1.0, "own_best")
    assert outs_own == outs


# --------------------------------------------------------------------------- a real run


def test_real_own_best_run_replays():
    """A tiny sequential in-process run (Pendulum-v1, n = 2, 1,600 steps, exploitation
    only, so b = 0 from t = 0) with own_best: the checker replays its log under own_best,
    and the run copied an explorer episode that did not beat B[b], which population_best
    would not have copied (so the same log fails the default rule's replay)."""
    from terl_ray.analysis.diagnostics import copy_counts
    from terl_ray.loops.coordinator import run_local

    from .test_core_run import cfg_of, strip

    cfg = cfg_of(total_steps=1600, checkpoint_every=0, seed=0, **{"terl.ratio": 0.0, "terl.copy_rule": "own_best"})
    coord, ev = run_local(cfg)
    ev = strip(ev)
    s = check_run_log(ev, cfg)
    assert s["t"] == coord.ctrl.t and s["B"] == coord.ctrl.B and s["b"] == coord.ctrl.b == 0
    counts = copy_counts(ev, "own_best")
    assert counts["own_best"] == counts["logged"] == s["copies"] >= 1
    assert counts["population_best"] < counts["own_best"]
    k = next(k for k, e in enumerate(ev) if e.get("copied_to_best"))
    before = next(e for e in reversed(ev[:k]) if e["kind"] == "evaluation")
    b_before = before["B"][0]
    assert ev[k]["individual"] != 0 and ev[k]["fitness"] <= b_before  # below B[b]: own_best only
    assert ev[k]["B"][0] == b_before  # B[b] = max(B[b], B[i]) keeps the larger
    with pytest.raises(ReplayError, match="copied_to_best = True, replay says False"):
        check_event_log(ev, cfg.terl.pop_size, cfg.total_steps, cfg.terl.ratio, cfg.td3.learning_starts,
                        (cfg.pso.interval_stage1, cfg.pso.interval_stage2), cfg.terl.test_every)
    assert {e["trained"] for e in ev if e["kind"] == "evaluation"} == {None, 0}


# --------------------------------------------------------------------------- committed logs


def test_copy_counts_on_the_committed_300k_logs():
    """The issue's numbers: on the 300k study's Hopper and Walker2d seed 0 (population_best,
    no copy logged), own_best would have copied 75 and 18 times."""
    from terl_ray.analysis.diagnostics import copy_counts, copy_rule_table
    from terl_ray.core.outputs import read_events

    root = ROOT / "results" / "mujoco-300k"
    got = {}
    for env in ("Hopper-v5", "Walker2d-v5"):
        c = copy_counts(read_events(root / env / "terl-s0" / "events.jsonl.gz"))
        got[env] = (c["logged"], c["population_best"], c["own_best"])
    assert got == {"Hopper-v5": (0, 0, 75), "Walker2d-v5": (0, 0, 18)}
    df = copy_rule_table(root / "HalfCheetah-v5")
    assert list(df["seed"]) == [0, 1, 2] and (df["logged"] == df["population_best"]).all()
    assert (df["own_best"] > df["population_best"]).all()
    ev = read_events(root / "Hopper-v5" / "terl-s1" / "events.jsonl.gz")
    with pytest.raises(ValueError, match="not a own_best TERL log"):
        copy_counts(ev, "own_best")  # its logged copies are population_best's


# --------------------------------------------------------------------------- the grid file


def test_ablations_grid_expands_to_the_30_trials():
    from terl_ray.service.experiment import load_experiment
    from terl_ray.analysis.results import variant_name

    exp = load_experiment(ROOT / "tune_configs" / "ablations_300k.yaml")
    assert exp.name == "ablations_300k" and len(exp.trials) == 30
    got = {(c.env, c.seed, v) for c, v in zip(exp.trials, exp.variants)}
    assert got == {(e, s, v) for e in ("Hopper-v5", "Walker2d-v5") for s in range(5)
                   for v in ("exploration-only", "exploitation-only", "own-best")}
    want = {"exploration-only": (1.0, "population_best"), "exploitation-only": (0.0, "population_best"),
            "own-best": (0.25, "own_best")}
    paper = run_config()  # the paper preset: every spec default
    from terl_ray.core.config import to_dict

    for c, v in zip(exp.trials, exp.variants):
        assert (c.terl.ratio, c.terl.copy_rule) == want[v]
        assert c.total_steps == 300_000 and c.algo == "terl" and c.schedule == "parallel"
        d, p = to_dict(c), to_dict(paper)
        for sec in ("td3", "pso"):
            assert d[sec] == p[sec], sec
        assert {k: x for k, x in d["terl"].items() if k not in ("ratio", "copy_rule")} == \
               {k: x for k, x in p["terl"].items() if k not in ("ratio", "copy_rule")}
        assert variant_name(c.algo, c.terl.ratio, c.terl.copy_rule) == v  # the results tables' label
    assert exp.result_names()[:3] == ["exploration-only-s0", "exploitation-only-s0", "own-best-s0"]
    assert len(set(exp.trial_names())) == 30
    assert exp.tune["max_concurrent_trials"] == 2
    # Two at a time on 2 CPUs: each trial's bundles add up to 1 CPU.
    from terl_ray.service.tune import prepare
    from terl_ray.service.trials import trial_bundles

    _, exp2, _ = prepare([str(ROOT / "tune_configs" / "ablations_300k.yaml"), "--dry-run", "--storage",
                          str(ROOT / "runs" / "nonexistent-for-test")])
    for c in exp2.trials:
        assert math.isclose(sum(b["CPU"] for b in trial_bundles(to_dict(c))), 1.0)


# --------------------------------------------------------------------------- the export step

TINY_GRID = """name: tiny_ablation
base:
  env: Pendulum-v1
  total_steps: 800
  checkpoint_every: 400
  schedule: sequential
  td3: {learning_starts: 200, hidden_sizes: [16, 16], batch_size: 16, buffer_capacity: 10000}
  terl: {pop_size: 2, test_every: 400, test_episodes: 1}
grid:
  seed: [0]
variants:
  exploitation-only: {terl.ratio: 0.0}
  own-best: {terl.copy_rule: own_best}
"""


def _fake_trial(folder, cfg, finished=True):
    """A trial folder as Tune leaves it (our run files only), from hand-written files."""
    import json

    import yaml

    from terl_ray.core.config import to_dict

    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg)))
    (folder / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n800,2,0,-1.0,0.0,1.0\n")
    (folder / "events.jsonl").write_text(json.dumps({"kind": "test", "t": 800}) + "\n")
    (folder / "commit.txt").write_text("abc123\nstarted 2026-12-18T10:00:00Z, load 1 1 1\n")
    if finished:
        (folder / "summary.json").write_text(json.dumps({"env": cfg.env, "seed": cfg.seed}))


def test_export_writes_the_study_layout_and_refuses_conflicts(tmp_path):
    import gzip
    import json

    from terl_ray.service.experiment import load_experiment, trial_name
    from terl_ray.service.tune import export_results, main

    grid = tmp_path / "tiny.yaml"
    grid.write_text(TINY_GRID)
    exp = load_experiment(grid)
    assert [trial_name(c) for c in exp.trials] == ["terl-r0-Pendulum-v1-s0", "terl-own-Pendulum-v1-s0"]
    exp_dir = tmp_path / "storage" / exp.name
    _fake_trial(exp_dir / "terl-r0-Pendulum-v1-s0", exp.trials[0])
    _fake_trial(exp_dir / "terl-own-Pendulum-v1-s0", exp.trials[1], finished=False)
    dest = tmp_path / "results"
    done = export_results(exp, exp_dir, dest)
    assert done == {"exported": ["Pendulum-v1/exploitation-only-s0"], "unchanged": [],
                    "unfinished": ["terl-own-Pendulum-v1-s0"]}
    out = dest / "Pendulum-v1" / "exploitation-only-s0"
    assert sorted(p.name for p in out.iterdir()) == ["commit.txt", "config.yaml", "events.jsonl.gz", "summary.json",
                                                     "tests.csv"]
    with gzip.open(out / "events.jsonl.gz", "rt") as fh:
        assert json.loads(fh.readline()) == {"kind": "test", "t": 800}
    assert not list(dest.rglob(".*tmp*"))  # no staging folder left
    # Again: nothing to do; a stopped run is not a result.
    (exp_dir / "terl-own-Pendulum-v1-s0" / "summary.json").write_text(json.dumps({"stopped": "non-finite"}))
    assert export_results(exp, exp_dir, dest)["unchanged"] == ["Pendulum-v1/exploitation-only-s0"]
    assert not (dest / "Pendulum-v1" / "own-best-s0").exists()
    # A result folder that holds another run is refused, before anything is copied.
    (out / "summary.json").write_text("{}")
    with pytest.raises(ConfigError, match="already holds another run"):
        export_results(exp, exp_dir, dest)
    (out / "summary.json").write_bytes((exp_dir / "terl-r0-Pendulum-v1-s0" / "summary.json").read_bytes())
    # A trial folder whose config is not the grid's (the file was edited) is refused.
    grid.write_text(TINY_GRID.replace("total_steps: 800", "total_steps: 900"))
    with pytest.raises(ConfigError, match="not the grid's config"):
        export_results(load_experiment(grid), exp_dir, dest)
    grid.write_text(TINY_GRID)
    # The CLI: one line on stderr and rc 2 for a missing experiment; rc 0 and a listing otherwise.
    assert main([str(grid), "--storage", str(tmp_path / "nowhere"), "--export", str(dest)]) == 2
    assert main([str(grid), "--storage", str(tmp_path / "storage"), "--export", str(dest)]) == 0
    assert main([str(grid), "--storage", str(tmp_path / "storage"), "--export", str(dest), "--resume"]) == 2


def _export_one(tmp_path, grid_text=TINY_GRID):
    """The tiny grid with its exploitation-only trial finished and exported to results/."""
    from terl_ray.service.experiment import load_experiment
    from terl_ray.service.tune import export_results

    grid = tmp_path / "tiny.yaml"
    grid.write_text(grid_text)
    exp = load_experiment(grid)
    old = tmp_path / "old-machine" / exp.name
    _fake_trial(old / "terl-r0-Pendulum-v1-s0", exp.trials[0])
    dest = tmp_path / "results"
    assert export_results(exp, old, dest)["exported"] == ["Pendulum-v1/exploitation-only-s0"]
    return grid, dest


def test_exported_trials_finds_finished_runs_of_the_grid_config_and_refuses_others(tmp_path):
    import json

    from terl_ray.service.experiment import load_experiment
    from terl_ray.service.tune import exported_trials

    grid, dest = _export_one(tmp_path)
    exp = load_experiment(grid)
    assert exported_trials(exp, dest) == [("terl-r0-Pendulum-v1-s0", "Pendulum-v1/exploitation-only-s0")]
    # A wrong folder (here Tune's, not the results) would rerun the whole grid: refused.
    with pytest.raises(ConfigError, match="old-machine holds no result of this grid"):
        exported_trials(exp, tmp_path / "old-machine")
    with pytest.raises(ConfigError, match="no folder .*nowhere: pass the folder that --export wrote to"):
        exported_trials(exp, tmp_path / "nowhere")
    # A config the current code cannot read names the folder it is in.
    result = dest / "Pendulum-v1" / "exploitation-only-s0"
    good = (result / "config.yaml").read_text()
    (result / "config.yaml").write_text(good + "no_such_field: 1\n")
    with pytest.raises(ConfigError, match="exploitation-only-s0: .*no_such_field"):
        exported_trials(exp, dest)
    (result / "config.yaml").write_text(good)
    # The grid file changed since the run: skipping would leave the new trial unrun.
    grid.write_text(TINY_GRID.replace("total_steps: 800", "total_steps: 900"))
    with pytest.raises(ConfigError, match="exploitation-only-s0/config.yaml is not the grid's config"):
        exported_trials(load_experiment(grid), dest)
    # A result folder holding a stopped run is not a result to skip.
    summary = result / "summary.json"
    summary.write_text(json.dumps({"stopped": "non-finite loss"}))
    with pytest.raises(ConfigError, match="stopped before its end"):
        exported_trials(exp, dest)
    summary.write_text("{cut off")
    with pytest.raises(ConfigError, match="summary.json is unreadable"):
        exported_trials(exp, dest)


def test_skip_exported_on_a_grid_without_variants(tmp_path, capsys):
    from terl_ray.service import tune as tune_cli
    from terl_ray.service.tune import export_results

    smoke = str(ROOT / "tune_configs" / "smoke.yaml")
    _, exp, _ = tune_cli.prepare([smoke, "--dry-run"])
    first, second = exp.trial_names()
    old = tmp_path / "old" / exp.name
    _fake_trial(old / first, exp.trials[0])
    dest = tmp_path / "results"
    assert len(export_results(exp, old, dest)["exported"]) == 1
    assert tune_cli.main([smoke, "--storage", str(tmp_path / "s"), "--skip-exported", str(dest), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "smoke: 1 trials" in out and f"  {second}  total_steps" in out and f"skipped: {first} " in out


def test_skip_exported_runs_the_rest_and_the_experiment_remembers_it(tmp_path, monkeypatch, capsys):
    import json

    from terl_ray.service import tune as tune_cli
    from terl_ray.service.experiment import load_experiment, trial_name

    grid, dest = _export_one(tmp_path)
    storage = tmp_path / "storage"
    exp_dir = storage / "tiny_ablation"
    seen = []

    def stopped(args, exp, storage_):  # Tune ran nothing yet (a Ctrl-C at once)
        seen.append([trial_name(c) for c in exp.trials])
        assert exp.result_names() == ["own-best-s0"]  # the variants are dropped with their trials
        return []

    monkeypatch.setattr(tune_cli, "run_experiment", stopped)
    # A dry run lists the trial it would skip, and writes nothing.
    assert tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "tiny_ablation: 1 trials" in out and "terl-own-Pendulum-v1-s0" in out
    assert "skipped: terl-r0-Pendulum-v1-s0 (its results are in Pendulum-v1/exploitation-only-s0)" in out
    assert not storage.exists()
    assert tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest)]) == 130
    assert seen == [["terl-own-Pendulum-v1-s0"]]
    assert "1 trials already in" in capsys.readouterr().out
    record = json.loads((exp_dir / tune_cli.SKIPPED_FILE).read_text())
    assert record == {"from": str(dest), "skipped": [{"trial": "terl-r0-Pendulum-v1-s0",
                                                      "result": "Pendulum-v1/exploitation-only-s0"}]}
    (exp_dir / "experiment_state.json").write_text("{}")  # what Tune leaves once it has started
    # A second --skip-exported start into the same experiment is refused (it would overwrite it).
    assert tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest)]) == 2
    assert "already exists: --skip-exported starts a new one; pass --resume" in capsys.readouterr().err
    # --resume (without the flag) keeps the skipped trial out: of what is left, nothing finished.
    assert tune_cli.main([str(grid), "--storage", str(storage), "--resume"]) == 130
    assert seen[-1] == ["terl-own-Pendulum-v1-s0"]
    args, exp, _ = tune_cli.prepare([str(grid), "--storage", str(storage), "--resume"])
    assert tune_cli.resume_hint(args, exp, exp_dir).startswith("1 of 1 trials not finished")
    # The rest finishes: exit 0, and --export copies it without counting the skipped one.
    _fake_trial(exp_dir / "terl-own-Pendulum-v1-s0", load_experiment(grid).trials[1])
    assert tune_cli.main([str(grid), "--storage", str(storage), "--resume"]) == 0
    _, exp, _ = tune_cli.prepare([str(grid), "--storage", str(storage), "--export", str(dest)])
    done = tune_cli.export_results(exp, exp_dir, dest)
    assert done == {"exported": ["Pendulum-v1/own-best-s0"], "unchanged": [], "unfinished": []}
    assert tune_cli.main([str(grid), "--storage", str(storage), "--export", str(dest)]) == 0
    assert "0 exported, 1 already there, 0 not finished, 1 skipped (exported before it started)" in (
        capsys.readouterr().out)
    # Now everything is exported: a fresh start elsewhere has nothing to run and starts nothing.
    calls = len(seen)
    assert tune_cli.main([str(grid), "--storage", str(tmp_path / "s2"), "--skip-exported", str(dest)]) == 0
    assert len(seen) == calls and not (tmp_path / "s2").exists()
    assert "2 trials already in" in capsys.readouterr().out


def test_skip_exported_notes_results_made_at_another_commit(tmp_path, capsys):
    """The note names a skipped result's commit and the terl_ray/ files that differ from this
    tree, and stays silent where terl_ray/ is the same (a docs-only commit between them)."""
    import subprocess

    from terl_ray.service import tune as tune_cli
    from terl_ray.service.tune import skipped_commit_note

    repo = tmp_path / "repo"
    (repo / "terl_ray").mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True, capture_output=True)

    def commit(files: dict[str, str]) -> str:
        for name, text in files.items():
            (repo / name).write_text(text)
        git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
        subprocess.run(git + ["add", "-A"], check=True, capture_output=True)
        subprocess.run(git + ["commit", "-qm", "c"], check=True, capture_output=True)
        return subprocess.run(git + ["rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()

    a = commit({"terl_ray/learner.py": "lr = 1\n", "terl_ray/tune.py": "x = 1\n"})
    b = commit({"terl_ray/learner.py": "lr = 2\n", "README.md": "v1\n"})
    c = commit({"README.md": "v2\n"})  # docs only: terl_ray/ as at b
    dest = tmp_path / "results"

    def result(name: str, first_line: str | None) -> tuple[str, str]:
        (dest / "Task" / name).mkdir(parents=True)
        if first_line is not None:
            (dest / "Task" / name / "commit.txt").write_text(first_line + "\nstarted 2026-12-18T10:00:00Z\n")
        return (f"trial-{name}", f"Task/{name}")

    same, docs_only = result("here-s0", c), result("docs-s0", b)
    assert skipped_commit_note(dest, [same, docs_only], here=c, root=repo) is None
    old, lost, foreign = result("old-s0", a), result("lost-s0", None), result("far-s0", "f" * 40)
    note = skipped_commit_note(dest, [same, docs_only, old, lost, foreign], here=c, root=repo)
    assert note.startswith(f"note: skipped results made at another commit than this tree's ({c[:7]}): ")
    assert f"1 at {a[:7]}, terl_ray/ differing in 1 files (learner.py; git diff {a[:7]} {c[:7]} -- terl_ray/)" in note
    assert "1 without a commit.txt naming their commit" in note
    assert "1 at fffffff, a commit this repository does not have" in note
    assert b[:7] not in note and "\n" not in note
    # Uncommitted terl_ray/ changes in this tree: even a run from its own commit is noted.
    assert f"1 at {b[:7]}" in skipped_commit_note(dest, [docs_only], here=c + "+dirty", root=repo)
    # Through the CLI: the fake results carry commit "abc123", which this checkout has not.
    (tmp_path / "cli").mkdir()
    grid, dest = _export_one(tmp_path / "cli")
    assert tune_cli.main([str(grid), "--storage", str(tmp_path / "s"), "--skip-exported", str(dest), "--dry-run"]) == 0
    assert "1 at abc123, a commit this repository does not have" in capsys.readouterr().out


def test_skip_exported_bad_uses_fail_with_one_line(tmp_path, capsys):
    from terl_ray.service import tune as tune_cli

    grid, dest = _export_one(tmp_path)
    storage = tmp_path / "storage"
    for extra in (["--resume"], ["--export", str(dest)]):
        (storage / "tiny_ablation").mkdir(parents=True, exist_ok=True)
        assert tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest), *extra]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --skip-exported chooses the trials of a new experiment") and err.count("\n") == 1
    # An experiment whose skip record is damaged says so instead of counting the skipped trial as lost.
    from terl_ray.service.tune import SKIPPED_FILE

    (storage / "tiny_ablation" / SKIPPED_FILE).write_text("{not json")
    (storage / "tiny_ablation" / "experiment_state.json").write_text("{}")
    assert tune_cli.main([str(grid), "--storage", str(storage), "--resume"]) == 2
    assert f"{SKIPPED_FILE} is unreadable" in capsys.readouterr().err


def test_a_start_that_failed_before_tune_leaves_nothing_in_the_way(tmp_path, monkeypatch, capsys):
    """The skip record is written before Ray starts; if Ray never starts, the folder holds
    only the record: --resume says there is no experiment, and a new start goes ahead."""
    from terl_ray.service import tune as tune_cli

    grid, dest = _export_one(tmp_path)
    storage = tmp_path / "storage"

    def ray_fails(args, exp, storage_):
        raise ConnectionError("could not reach the cluster")

    monkeypatch.setattr(tune_cli, "run_experiment", ray_fails)
    with pytest.raises(ConnectionError):
        tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest)])
    assert [p.name for p in (storage / "tiny_ablation").iterdir()] == [tune_cli.SKIPPED_FILE]
    assert tune_cli.main([str(grid), "--storage", str(storage), "--resume"]) == 2
    assert "--resume: no experiment at" in capsys.readouterr().err
    ran = []
    monkeypatch.setattr(tune_cli, "run_experiment", lambda a, e, s: ran.append(e.trial_names()) or [])
    assert tune_cli.main([str(grid), "--storage", str(storage), "--skip-exported", str(dest)]) == 130
    assert ran == [["terl-own-Pendulum-v1-s0"]]
    # A plain start there runs every trial and drops the stale record.
    assert tune_cli.main([str(grid), "--storage", str(storage)]) == 130
    assert ran[-1] == ["terl-r0-Pendulum-v1-s0", "terl-own-Pendulum-v1-s0"]
    assert not (storage / "tiny_ablation" / tune_cli.SKIPPED_FILE).exists()


def test_bad_variants_fail_before_any_trial(tmp_path):
    from terl_ray.service.experiment import load_experiment

    bad = tmp_path / "bad.yaml"
    bad.write_text(TINY_GRID.replace("own-best: {terl.copy_rule: own_best}", "own-best: {terl.copy_rule: prose}"))
    with pytest.raises(ConfigError, match="variant own-best.*terl.copy_rule = 'prose' is invalid"):
        load_experiment(bad)
    bad.write_text(TINY_GRID.replace("  seed: [0]", "  seed: [0]\n  terl.ratio: [0.5]"))
    with pytest.raises(ConfigError, match="sets terl.ratio, which grid also sets"):
        load_experiment(bad)
    bad.write_text(TINY_GRID.replace("exploitation-only: {terl.ratio: 0.0}", "own-best-too: {terl.copy_rule: own_best}"))
    with pytest.raises(ConfigError, match="appear twice"):
        load_experiment(bad)
    bad.write_text(TINY_GRID.split("variants:")[0] + "variants: [1, 2]\n")
    with pytest.raises(ConfigError, match="variants must map names to mappings"):
        load_experiment(bad)


def test_export_of_real_in_process_trials_replays(tmp_path):
    """The tiny grid's two trials run in this process (no Ray) into the folders Tune would
    give them, then exported: the study layout, and each exported log replays under the
    rule and ratio of its own config.yaml."""
    import gzip
    import json

    import yaml

    from terl_ray.run import Prepared, execute
    from terl_ray.service.experiment import load_experiment, trial_name
    from terl_ray.service.tune import export_results, note_commit

    grid = tmp_path / "tiny.yaml"
    grid.write_text(TINY_GRID)
    exp = load_experiment(grid)
    exp_dir = tmp_path / "storage" / exp.name
    for cfg in exp.trials:
        run_dir = exp_dir / trial_name(cfg)
        run_dir.mkdir(parents=True)
        note_commit(run_dir, "started")
        assert execute(Prepared(cfg, run_dir, None, 0), progress=None, local=True, quiet=True) is not None
        note_commit(run_dir, "finished")
    dest = tmp_path / "results"
    assert sorted(export_results(exp, exp_dir, dest)["exported"]) == ["Pendulum-v1/exploitation-only-s0",
                                                                       "Pendulum-v1/own-best-s0"]
    for variant, (ratio, rule) in {"exploitation-only": (0.0, "population_best"),
                                   "own-best": (0.25, "own_best")}.items():
        out = dest / "Pendulum-v1" / f"{variant}-s0"
        assert {"config.yaml", "tests.csv", "summary.json", "events.jsonl.gz", "commit.txt"} <= {
            p.name for p in out.iterdir()}
        cfg = yaml.safe_load((out / "config.yaml").read_text())
        assert (cfg["terl"]["ratio"], cfg["terl"]["copy_rule"]) == (ratio, rule)
        with gzip.open(out / "events.jsonl.gz", "rt") as fh:
            events = [json.loads(line) for line in fh if line.strip()]
        s = check_run_log(events, cfg)
        assert s["t"] >= 800 and (s["stage2_t"] == 0) == (ratio == 0.0)
        commit = (out / "commit.txt").read_text().splitlines()
        assert len(commit[0]) >= 7 and commit[1].startswith("started ") and commit[-1].startswith("finished ")
