"""PDERL and ERL-Re2 in process (no Ray): generation logs replayed by the independent
checkers, determinism, checkpoint + resume equal to a straight run, config and CLI.

Budgets are tiny: Pendulum-v1 (200-step episodes), 32-wide networks, populations of 4."""

from __future__ import annotations

import json
from dataclasses import fields

import pytest

from terl_ray.algorithms.config import ERLRe2Config, PDERLConfig, erl_re2_settings, pderl_settings, run_config
from terl_ray.core.config import ConfigError, field_help
from terl_ray.loops.coordinator import LocalPopulation
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.loops.generations import GenerationLoop, population_config, population_size, run_generations_local

from .replay_erl_re2 import check_erl_re2_log
from .replay_pderl import check_pderl_log
from .replay_protocol import ReplayError

BASE = {
    "env": "Pendulum-v1",
    "seed": 0,
    "checkpoint_every": 1000,
    "keep_checkpoints": 5,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000},
    "terl": {"test_every": 700, "test_episodes": 2},
}
PDERL_OVER = {"pderl": {"pop_size": 4, "synch_period": 2, "genetic_memory": 600, "distil_epochs": 2}}
RE2_OVER = {"erl_re2": {"pop_size": 4, "encoder_sizes": [32, 24], "critic_sizes": [32, 32], "pevfa_sizes": [32, 32],
                        "pr": 8, "batch_size": 32, "train_min_buffer": 500, "time_steps": 50, "synch_period": 2}}


def cfg_of(algo, total_steps, **over):
    data = {**BASE, **PDERL_OVER, **RE2_OVER, "algo": algo, "total_steps": total_steps}
    return run_config(data, **over)


def strip(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events
            if e["kind"] not in ("checkpoint", "resumed")]


def replay(events, cfg, complete=True):
    if cfg.algo == "pderl":
        s = pderl_settings(cfg)
        return check_pderl_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                               s["tournament_size"], s["genetic_memory"], cfg.td3.learning_starts,
                               cfg.td3.buffer_capacity, cfg.total_steps, cfg.terl.test_every, complete=complete)
    s = erl_re2_settings(cfg)
    return check_erl_re2_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                             s["init_steps"], s["time_steps"], s["discount"], s["train_min_buffer"],
                             cfg.td3.buffer_capacity, cfg.total_steps, cfg.terl.test_every, complete=complete)


@pytest.fixture(scope="module")
def pderl_run(tmp_path_factory):
    cfg = cfg_of("pderl", 3000)
    d = tmp_path_factory.mktemp("pderl")
    loop, ev = run_generations_local(cfg, run_dir=d)
    return cfg, loop, ev, d


@pytest.fixture(scope="module")
def re2_run(tmp_path_factory):
    cfg = cfg_of("erl-re2", 3000)
    d = tmp_path_factory.mktemp("re2")
    loop, ev = run_generations_local(cfg, run_dir=d)
    return cfg, loop, ev, d


def test_pderl_log_replays(pderl_run):
    cfg, loop, ev, _ = pderl_run
    out = replay(ev, cfg)
    # 4 members x 200 + the RL episode = 1,000 steps a generation; 3 generations
    assert out["generations"] == 3 and out["t"] == 3000 == loop.t
    assert out["injections"] == 1 and out["updates"] == 3000  # learning from 1,000 > 400
    assert out["distillations"] > 0 and out["mutations"] > 0
    gens = [e for e in ev if e["kind"] == "generation"]
    g = gens[1]
    assert g["memory_after"][g["injected"]] == 400  # the RL agent's two episodes, with it
    for slot, st in g["operator_stats"].items():
        if "distillation" in st:
            assert st["distillation"]["steps"] > 0
        if int(slot) in g["mutated"]:
            assert st["mutation"]["scaling_min"] >= 0.01 - 1e-8  # the floor (float32)
    json.dumps(ev)


def test_erl_re2_log_replays(re2_run):
    cfg, loop, ev, _ = re2_run
    out = replay(ev, cfg)
    # two 200-step random RL episodes (init_steps 400), then the EA: every mode occurs
    assert out["modes"]["warm-up"] == 2 and out["modes"]["short"] + out["modes"]["episode"] >= 2
    assert out["injections"] >= 1 and out["updates"] > 0
    tests = [e for e in ev if e["kind"] == "test"]
    assert [e["actor"] for e in tests[:2]] == ["champion", "rl"] and tests[0]["t"] == tests[1]["t"]
    json.dumps(ev)


def test_replays_catch_tampered_logs(pderl_run, re2_run):
    cfg, _, ev, _ = pderl_run
    bad = [dict(e) for e in ev]
    g = [e for e in bad if e["kind"] == "generation"][1]
    g["distillations"] = [[s, b, a] for s, a, b in g["distillations"]] or [[0, 1, 2]]
    with pytest.raises(ReplayError, match="distillations"):
        replay(bad, cfg)
    bad = [dict(e) for e in ev]
    g = [e for e in bad if e["kind"] == "generation"][0]
    g["memory_epoch"] = [m + 1 for m in g["memory_epoch"]]
    with pytest.raises(ReplayError, match="memories"):
        replay(bad, cfg)
    rcfg, _, rev, _ = re2_run
    bad = [dict(e) for e in rev]
    g = next(e for e in bad if e["kind"] == "generation" and e["mode"] == "short")
    g["fitness"] = [x + 1.0 for x in g["fitness"]]
    with pytest.raises(ReplayError):
        replay(bad, rcfg)
    bad = [e for e in rev if not (e["kind"] == "test" and e["actor"] == "rl")]
    with pytest.raises(ReplayError, match="misses a deployed actor"):
        replay(bad, rcfg)


@pytest.mark.parametrize("fixture", ["pderl_run", "re2_run"])
def test_same_seed_same_log(fixture, request):
    cfg, _, ev, _ = request.getfixturevalue(fixture)
    _, again = run_generations_local(cfg, until_t=1)
    n = len(strip(again))
    assert strip(again) == strip(ev)[:n]


@pytest.mark.parametrize("fixture", ["pderl_run", "re2_run"])
def test_resume_from_checkpoint_equals_straight_run(fixture, request):
    cfg, _, ev, run_dir = request.getfixturevalue(fixture)
    ckpts = list_checkpoints(run_dir)
    assert len(ckpts) >= 2
    ckpt = ckpts[0]
    st = json.loads((ckpt / "coordinator.json").read_text())
    assert 0 < st["t"] < cfg.total_steps
    loop = GenerationLoop(cfg, LocalPopulation(population_config(cfg)))
    loop.load_checkpoint(ckpt)
    rest = loop.run()
    assert rest[0]["kind"] == "resumed" and rest[0]["t"] == st["t"]
    straight = strip(ev)
    assert strip(rest) == straight[len(straight) - len(strip(rest)):]


def test_population_sizes():
    assert population_size(cfg_of("pderl", 1000, **{"pderl.pop_size": 10})) == 11
    assert population_size(cfg_of("erl-re2", 1000, **{"erl_re2.pop_size": 5})) == 6


def test_authors_defaults():
    s = pderl_settings(run_config({"algo": "pderl", "env": "Hopper-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.2, 3, 1)
    s = pderl_settings(run_config({"algo": "pderl", "env": "Walker2d-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.2, 5, 1)
    s = pderl_settings(run_config({"algo": "pderl", "env": "Reacher-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.2, 3, 10)
    s = pderl_settings(run_config({"algo": "pderl", "env": "HalfCheetah-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.1, 1, 10)
    assert (s["pop_size"], s["mutation_mag"], s["genetic_memory"], s["distil_epochs"], s["distil_batch_size"],
            s["mutation_batch_size"], s["mutation_prob"]) == (10, 0.05, 8000, 12, 128, 256, 0.9)
    r = erl_re2_settings(run_config({"algo": "erl-re2", "env": "HalfCheetah-v5"}))
    assert r["synch_period"] == 1 and erl_re2_settings(run_config({"algo": "erl-re2", "env": "Swimmer-v5"}))["synch_period"] == 10
    assert (r["pop_size"], r["theta"], r["time_steps"], r["frac"], r["prob_reset_and_sup"], r["K"], r["pr"],
            r["encoder_sizes"], r["batch_size"], r["lr"], r["init_steps"], r["elite_fraction"]) == (
        5, 0.5, 200, 0.7, 0.05, 1, 64, [400, 300], 128, 1e-3, 10_000, 0.2)


def test_configs_document_every_field():
    for cls, src in ((PDERLConfig, "parameters.py"), (ERLRe2Config, "run.sh")):
        h = field_help(cls)
        assert set(h) == {f.name for f in fields(cls)} and all(v.strip() for v in h.values())
        assert src in cls.__doc__


@pytest.mark.parametrize("over,field", [
    ({"pderl.pop_size": 1}, "pderl.pop_size"),
    ({"pderl.crossover_prob": 0.5}, "pderl.crossover_prob"),
    ({"pderl.genetic_memory": 1}, "pderl.genetic_memory"),
    ({"erl_re2.theta": 1.5}, "erl_re2.theta"),
    ({"erl_re2.K": 9}, "erl_re2.K"),
    ({"erl_re2.encoder_sizes": []}, "erl_re2.encoder_sizes"),
    ({"algo": "erl-re2", "td3.random_steps": 100}, "td3.random_steps"),
])
def test_validation_names_the_field(over, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        run_config(over)


def test_cli_algo_and_pop_size():
    from terl_ray.run import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(["--algo", "pderl", "--pop-size", "4"]))
    assert cfg.algo == "pderl" and cfg.pderl.pop_size == 4
    cfg = resolve_config(build_parser().parse_args(["--algo", "erl-re2", "--pop-size", "3"]))
    assert cfg.algo == "erl-re2" and cfg.erl_re2.pop_size == 3


def test_tune_bundles_count_the_individuals():
    from terl_ray.core.config import to_dict
    from terl_ray.service.tune import trial_bundles

    assert len(trial_bundles(to_dict(cfg_of("pderl", 1000)))) == 1 + 5
    assert len(trial_bundles(to_dict(cfg_of("erl-re2", 1000)))) == 1 + 5


def test_report_table2_in_the_papers_layout(pderl_run, re2_run, tmp_path):
    from terl_ray.analysis.report import build, paper_layout_md, variant_order, write_report
    from terl_ray.core.outputs import finish_run, write_config, write_tests_csv

    runs = tmp_path / "runs"
    for cfg, _, ev, _ in (pderl_run, re2_run):
        d = runs / cfg.algo
        d.mkdir(parents=True)
        write_config(d, cfg)
        write_tests_csv(d, ev)
        finish_run(d, cfg, ev, 1.0)
    rep = build(runs)
    header = rep.table_md.splitlines()[0]
    assert "PDERL (TD3)" in header and "ERL-Re2 (champion)" in header and "ERL-Re2 (RL agent)" in header
    assert variant_order(["td3", "erl-re2", "terl", "pderl", "erl", "ppo", "cemrl"]) == [
        "terl", "erl", "pderl", "erl-re2", "cemrl", "td3", "ppo"]
    md = paper_layout_md(rep.table)
    table = [l for l in md.splitlines() if l.startswith("|")]
    assert md.splitlines()[0].startswith("Ours: mean ± sample std (n − 1)")
    assert table[0] == "| environment | TERL | ERL (TD3) | PDERL (TD3) | ERL-Re2 (champion) | TD3 | PPO |"
    row = table[2]
    assert "(paper -148 ± 18)" in row and "(paper -581 ± 178)" in row and "(paper -564 ± 103)" in row
    assert "(paper -201 ± 40)" in row and "(paper -153 ± 24)" in row and "(paper -937 ± 156)" in row
    assert row.count("– (paper") == 4  # TERL, ERL, TD3, PPO: no runs here
    # ERL-Re2's summary keeps the better of its champion and its RL agent at its last test (its
    # authors' number); the report shows the champion and the RL agent as two rows, and the
    # better of two only as its own, labelled row
    ev = re2_run[2]
    last_t = [e for e in ev if e["kind"] == "test"][-1]["t"]
    last = {e["actor"]: e["return_mean"] for e in ev if e["kind"] == "test" and e["t"] == last_t}
    assert json.loads((runs / "erl-re2" / "summary.json").read_text())["final_return"] == pytest.approx(max(last.values()))
    t = rep.table.set_index("variant")
    assert t.loc["erl-re2", "mean"] == pytest.approx(last["champion"])
    assert t.loc["erl-re2/rl", "mean"] == pytest.approx(last["rl"])
    assert t.loc["erl-re2/best-of-two", "mean"] == pytest.approx(max(last.values()))
    files = write_report(rep, tmp_path / "report")
    assert files["paper_md"].read_text() == md
    assert "In the paper's layout" in files["report"].read_text()


# --------------------------------------------------------------------------- learning checks


def _learn(algo, total_steps, **over):
    cfg = run_config({"env": "Pendulum-v1", "algo": algo, "total_steps": total_steps, "seed": 0,
                      "checkpoint_every": 0, "td3": {"learning_starts": 1000},
                      "terl": {"test_every": 1000, "test_episodes": 5}}, **over)
    _, ev = run_generations_local(cfg)
    replay(ev, cfg)
    tests = [e for e in ev if e["kind"] == "test"]
    final = max(e["return_mean"] for e in tests if e["t"] == tests[-1]["t"])
    print(f"\n{algo} Pendulum-v1, {total_steps} steps: tests "
          f"{[(e['t'], e['actor'], round(e['return_mean'], 1)) for e in tests]}")
    return final


@pytest.mark.slow
def test_pderl_learns_pendulum():
    # The authors' Pendulum settings inject the RL actor every 10 generations (22,000 steps
    # at k = 10): too late for a short check, so k = 4 and the injection every generation
    # (their Hopper/Ant/Walker2d value). Seed 0 here: -154 at 10,000 steps (about 1 minute).
    final = _learn("pderl", 10_000, **{"pderl.pop_size": 4, "pderl.synch_period": 1})
    assert final > -800, f"final test return {final:.1f} is not clearly above a random policy (~-1200)"


@pytest.mark.slow
def test_erl_re2_learns_pendulum():
    # The authors' settings (run.sh), but training from 1,000 transitions instead of 5,000
    # so that the RL agent trains within a short check. Seed 0 here: the RL agent -82 at
    # 4,600 steps; the run ends at 7,000 with champion -130, RL agent -75 (about 3 minutes).
    final = _learn("erl-re2", 6_000, **{"erl_re2.train_min_buffer": 1000})
    assert final > -800, f"final test return {final:.1f} is not clearly above a random policy (~-1200)"


@pytest.mark.parametrize("algo,section", [
    ("pderl", {"pderl": {"pop_size": 2, "genetic_memory": 400, "distil_epochs": 1}}),
    ("erl-re2", {"erl_re2": {"pop_size": 2, "encoder_sizes": [16, 12], "critic_sizes": [16, 16],
                             "pevfa_sizes": [16, 16], "pr": 4, "batch_size": 16, "train_min_buffer": 400}}),
])
def test_train_in_process_takes_the_methods_section(algo, section, tmp_path):
    import terl_ray

    r = terl_ray.train(env="Pendulum-v1", algo=algo, total_steps=1000, local=True, verbose=False,
                       out=str(tmp_path / "run"), td3={"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32},
                       terl={"test_every": 500, "test_episodes": 1}, **section)
    assert r.config.algo == algo and r.summary["pop_size"] == 2 and r.summary["steps_taken"] >= 1000
    assert r.policy is not None and r.policy.info["algo"] == algo and len(r.tests) >= 2
