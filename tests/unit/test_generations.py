"""ERL and CEM-RL in process (no Ray): generation logs replayed by the independent
checkers, determinism, checkpoint + resume equal to a straight run, config and CLI.

Budgets are tiny: Pendulum-v1 (200-step episodes), 32-32 networks, populations of 4."""

from __future__ import annotations

import json

import numpy as np
import pytest

from terl_ray.algorithms.config import cemrl_settings, erl_settings, run_config
from terl_ray.core.config import ConfigError
from terl_ray.loops.coordinator import LocalPopulation
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.loops.generations import GenerationLoop, population_config, population_size, run_generations_local

from .replay_cemrl import check_cemrl_log
from .replay_erl import check_erl_log
from .replay_protocol import ReplayError

BASE = {
    "env": "Pendulum-v1",
    "total_steps": 3000,
    "seed": 0,
    "checkpoint_every": 1000,
    "keep_checkpoints": 5,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000},
    "terl": {"test_every": 700, "test_episodes": 2},
}


def cfg_of(algo, **over):
    return run_config({**BASE, "algo": algo}, **over)


def strip(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events
            if e["kind"] not in ("checkpoint", "resumed")]


def replay_erl(events, cfg, complete=True):
    s = erl_settings(cfg)
    return check_erl_log(events, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                         s["tournament_size"], cfg.td3.learning_starts, cfg.td3.buffer_capacity, cfg.total_steps,
                         cfg.terl.test_every, complete=complete)


def replay_cemrl(events, cfg, complete=True):
    s = cemrl_settings(cfg)
    return check_cemrl_log(events, s["pop_size"], s["n_grad"], s["parents"], s["damp"], s["damp_limit"],
                           s["damp_tau"], s["antithetic"], s["elitism"], cfg.td3.learning_starts, cfg.total_steps,
                           cfg.terl.test_every, s["n_episodes"], complete=complete)


ERL_OVER = {"erl.pop_size": 4, "erl.synch_period": 2}
CEM_OVER = {"cemrl.pop_size": 4}


@pytest.fixture(scope="module")
def erl_run(tmp_path_factory):
    cfg = cfg_of("erl", **ERL_OVER)
    d = tmp_path_factory.mktemp("erl")
    loop, ev = run_generations_local(cfg, run_dir=d)
    return cfg, loop, ev, d


@pytest.fixture(scope="module")
def cem_run(tmp_path_factory):
    cfg = cfg_of("cemrl", **CEM_OVER)
    d = tmp_path_factory.mktemp("cem")
    loop, ev = run_generations_local(cfg, run_dir=d)
    return cfg, loop, ev, d


# --------------------------------------------------------------------------- replays


def test_erl_log_replays(erl_run):
    cfg, loop, ev, _ = erl_run
    out = replay_erl(ev, cfg)
    # 4 members x 1 episode + the RL episode = 1,000 steps a generation; 3 generations.
    assert out["generations"] == 3 and out["t"] == 3000 == loop.t
    assert out["injections"] == 1  # num_games 5, 10, 15: a multiple of 2 at generation 1
    assert out["updates"] == 3000  # learning from t > 400: every step of every generation
    gens = [e for e in ev if e["kind"] == "generation"]
    assert [g["injected"] is not None for g in gens] == [False, True, False]
    tests = [e for e in ev if e["kind"] == "test"]
    assert [(e["t"], e.get("due_t")) for e in tests] == [(1000, [700]), (2000, [1400]), (3000, [2100, 2800])]
    json.dumps(ev)  # plain JSON


@pytest.mark.parametrize("k,num_evals,synch", [(10, 1, 10), (10, 5, 1), (10, 3, 10), (4, 1, 2), (3, 1, 10),
                                               (7, 1, 4), (1, 4, 10), (5, 3, 8)])
def test_erl_injection_period_against_the_episode_count(k, num_evals, synch):
    """config.erl_injection_period against run_erl.py's rule itself: inject after the
    generations whose cumulative episode count is a multiple of synch_period."""
    from terl_ray.algorithms.config import erl_injection_period

    games, hits = 0, []
    for g in range(1, 201):
        games += k * num_evals + 1
        if games % synch == 0:
            hits.append(g)
    period = erl_injection_period(k, num_evals, synch)
    assert hits == list(range(period, 201, period))
    # e.g. 10 / gcd(10, 11) = 10 (the authors' Pendulum), 2 / gcd(2, 5) = 2, 4 / gcd(4, 8) = 1
    assert {(10, 1, 10): 10, (4, 1, 2): 2, (3, 1, 10): 5, (7, 1, 4): 1}.get((k, num_evals, synch), period) == period


def test_the_start_record_logs_the_injection_period(erl_run):
    cfg, _, ev, _ = erl_run
    start = next(e for e in ev if e["kind"] == "algorithm")
    assert start["injection_period"] == 2  # k = 4, 1 episode: 5 episodes a generation, synch_period 2
    gens = [e for e in ev if e["kind"] == "generation" and e.get("trained")]
    assert [g["generation"] for g in gens if g["injected"] is not None] == [1]


def test_erl_tests_its_rl_agent_beside_the_champion(erl_run, tmp_path):
    """Every test round also tests the RL agent's own actor (individual k, its own test env):
    recorded as rl_return in the log and tests.csv, never as the method's score."""
    import csv

    from terl_ray.core.outputs import RL_TEST_COLUMNS, TEST_COLUMNS, summarise, write_tests_csv

    cfg, _, ev, _ = erl_run
    tests = [e for e in ev if e["kind"] == "test"]
    assert all(e["actor"] == "champion" and e["rl_individual"] == 4 and len(e["rl_returns"]) == 2
               and e["rl_return"] == pytest.approx(np.mean(e["rl_returns"])) for e in tests)
    assert len({e["t"] for e in tests}) == len(tests)  # one record per test point, as before
    rows = list(csv.DictReader(open(write_tests_csv(tmp_path, ev))))
    assert list(rows[0]) == TEST_COLUMNS + RL_TEST_COLUMNS and len(rows) == len(tests)
    assert [float(r["rl_return"]) for r in rows] == pytest.approx([e["rl_return"] for e in tests])
    assert [float(r["return_mean"]) for r in rows] == pytest.approx([e["return_mean"] for e in tests])
    assert summarise(cfg, ev, 1.0)["final_return"] == pytest.approx(tests[-1]["return_mean"])
    bad = [dict(e) for e in ev]
    next(e for e in bad if e["kind"] == "test").pop("rl_return")
    with pytest.raises(ReplayError, match="test of rl"):
        replay_erl(bad, cfg)


def test_cemrl_tests_csv_keeps_its_columns(cem_run, tmp_path):
    import csv

    from terl_ray.core.outputs import TEST_COLUMNS, write_tests_csv

    _, _, ev, _ = cem_run
    assert not any("rl_return" in e for e in ev if e["kind"] == "test")
    assert list(next(csv.DictReader(open(write_tests_csv(tmp_path, ev))))) == TEST_COLUMNS


def test_erl_per_task_settings_replay():
    cfg = cfg_of("erl", **{"env": "Pendulum-v1", "erl.pop_size": 4, "erl.num_evals": 2, "erl.elite_fraction": 0.5,
                           "erl.synch_period": 1, "total_steps": 2000, "checkpoint_every": 0})
    loop, ev = run_generations_local(cfg)
    out = replay_erl(ev, cfg)
    # 4 x 2 x 200 + 200 = 1,800 steps a generation: the second stops at 2,000, after one episode
    assert out["generations"] == 2 and out["injections"] == 1 and out["t"] == 2000
    g = [e for e in ev if e["kind"] == "generation"][0]
    assert len(g["elites"]) == 2 and all(len(r) == 2 for r in g["member_returns"])


def test_cemrl_log_replays(cem_run):
    cfg, loop, ev, _ = cem_run
    out = replay_cemrl(ev, cfg)
    # 4 members x 200 steps = 800 a generation: generations end at 800, 1600, 2400; the
    # fourth stops at the budget, 3,000, after its third member (before this rule: 3,200).
    assert out["generations"] == 4 and loop.t == 3000 and out["mid_generation"]
    assert out["trained_generations"] == 3  # from t_start = 800 > 400
    gens = [e for e in ev if e["kind"] == "generation"]
    assert gens[1]["actor_steps_each"] == 800 and gens[1]["critic_steps_each"] == 400
    assert gens[-1]["cut_by_budget"] and gens[-1]["member_steps"] == [200, 200, 200, 0]
    assert gens[-1]["fitness"][3] is None and gens[-1]["mu_digest"] == gens[-2]["mu_digest"]
    tests = [e for e in ev if e["kind"] == "test"]
    assert all(e["actor"] == "mu" and e["individual"] == -1 for e in tests)
    assert [(e["t"], e.get("due_t")) for e in tests] == [(800, [700]), (1600, [1400]), (2400, [2100]),
                                                         (3000, [2800])]


def test_cemrl_elitism_odd_population_replays():
    cfg = cfg_of("cemrl", **{"cemrl.pop_size": 3, "cemrl.elitism": True, "cemrl.n_grad": 1, "total_steps": 1800,
                             "checkpoint_every": 0})
    loop, ev = run_generations_local(cfg)
    replay_cemrl(ev, cfg)
    assert cemrl_settings(cfg)["antithetic"] is False


def test_replay_catches_a_tampered_log(erl_run, cem_run):
    cfg, _, ev, _ = erl_run
    bad = [dict(e) for e in ev]
    g = next(e for e in bad if e["kind"] == "generation")
    g["elites"] = list(reversed(g["rank"]))[:1]
    with pytest.raises(ReplayError, match="elites"):
        replay_erl(bad, cfg)
    bad = [dict(e) for e in ev]
    g = [e for e in bad if e["kind"] == "generation"][1]
    g["digests_epoch"] = list(g["digests_epoch"])
    g["digests_epoch"][g["new_elites"][0]] = "0" * 16
    with pytest.raises(ReplayError):
        replay_erl(bad, cfg)
    bad = [dict(e) for e in ev]
    g = [e for e in bad if e["kind"] == "generation"][1]
    g["t"] += 1
    with pytest.raises(ReplayError, match="t_start"):
        replay_erl(bad, cfg)
    ccfg, _, cev, _ = cem_run
    bad = [dict(e) for e in cev]
    g = [e for e in bad if e["kind"] == "generation"][2]
    g["critic_steps_each"] += 1
    with pytest.raises(ReplayError, match="critic steps"):
        replay_cemrl(bad, ccfg)


# --------------------------------------------------------------------------- the budget

# Rollouts only (no training: learning_starts above the budget; ERL-Re2 never reaches its
# training threshold), so each run takes a few seconds. Pendulum's episodes are 200 steps.
BUDGET_BASE = {**BASE, "schedule": "sequential", "checkpoint_every": 0,
               "td3": {**BASE["td3"], "learning_starts": 5000},
               "terl": {"test_every": 500, "test_episodes": 1}}
BUDGET_CASES = {
    # ERL, 2 members x 1 episode + RL = 600 a generation. 700: the second generation stops after
    # its first member (champion: the first generation's); 1,000: after both members, before the
    # RL episode (champion: the fittest of them); num_evals 2, budget 300: inside the first
    # generation, before a champion exists (the best mean so far).
    "erl-previous": ("erl", 700, {"erl": {"pop_size": 2, "synch_period": 1}}, "previous"),
    "erl-generation": ("erl", 1000, {"erl": {"pop_size": 2, "synch_period": 1}}, "generation"),
    "erl-partial": ("erl", 300, {"erl": {"pop_size": 2, "num_evals": 2}}, "partial"),
    "cemrl": ("cemrl", 500, {"cemrl": {"pop_size": 2}}, None),
    "pderl": ("pderl", 700, {"pderl": {"pop_size": 2, "synch_period": 1, "genetic_memory": 400,
                                       "distil_epochs": 1}}, "previous"),
    # ERL-Re2: the RL agent's 200 random steps (a warm-up generation, whose champion is head 0
    # at fitness 0, as the code has it), then the EA evaluates (theta 1: full episodes); the
    # budget stops it after its first head.
    "erl-re2": ("erl-re2", 300, {"td3": {**BASE["td3"], "learning_starts": 200},
                                  "erl_re2": {"pop_size": 2, "theta": 1.0, "encoder_sizes": [16, 8],
                                              "critic_sizes": [16, 16], "pevfa_sizes": [16, 16], "pr": 4,
                                              "train_min_buffer": 100_000}}, "previous"),
}


def replay_any(events, cfg, complete=True):
    if cfg.algo == "erl":
        return replay_erl(events, cfg, complete)
    if cfg.algo == "cemrl":
        return replay_cemrl(events, cfg, complete)
    from .test_pderl_erl_re2 import replay  # PDERL's and ERL-Re2's checkers with the run's settings

    return replay(events, cfg, complete)


@pytest.mark.parametrize("case", sorted(BUDGET_CASES))
def test_every_method_stops_within_one_episode_of_its_budget(case, tmp_path):
    """The last test runs at the first episode end at or after the budget, inside the
    generation if need be (before this rule, ERL's run at 700 ended at 1,200)."""
    algo, total, over, source = BUDGET_CASES[case]
    cfg = run_config({**BUDGET_BASE, **over, "algo": algo, "total_steps": total})
    loop, ev = run_generations_local(cfg, run_dir=tmp_path)
    out = replay_any(ev, cfg)
    tests = [e for e in ev if e["kind"] == "test"]
    assert total <= tests[-1]["t"] < total + 200 and loop.t == tests[-1]["t"]
    budget = [e for e in ev if e["kind"] == "budget"]
    assert len(budget) == 1 and budget[0]["mid_generation"] and out["mid_generation"]
    assert budget[0]["t"] - budget[0]["last_episode_steps"] < total
    cut = [e for e in ev if e["kind"] == "generation"][-1]
    assert cut["cut_by_budget"] and cut["episodes_skipped"] > 0
    if source is not None:
        assert cut["champion_from"] == source
        assert all(e["individual"] == cut["champion"] for e in tests if e["t"] == loop.t and e["actor"] == "champion")
    # a resume from the checkpoint written at the end does nothing more
    again = GenerationLoop(cfg, LocalPopulation(population_config(cfg)))
    again.load_checkpoint(list_checkpoints(tmp_path)[-1])
    assert again.done and [e["kind"] for e in again.run()] == ["resumed"]


def test_a_tampered_budget_ending_is_caught():
    algo, total, over, _ = BUDGET_CASES["erl-previous"]
    cfg = run_config({**BUDGET_BASE, **over, "algo": algo, "total_steps": total})
    _, ev = run_generations_local(cfg)
    bad = [dict(e) for e in ev if e["kind"] != "budget"]
    with pytest.raises(ReplayError, match="budget"):
        replay_erl(bad, cfg)
    bad = [dict(e) for e in ev]
    cut = next(e for e in bad if e.get("cut_by_budget"))
    cut["champion"] = 1 - cut["champion"]
    with pytest.raises(ReplayError, match="champion"):
        replay_erl(bad, cfg)
    bad = [dict(e) for e in ev]
    b = next(e for e in bad if e["kind"] == "budget")
    b["last_episode_steps"] = 1  # the run would have gone past the episode that reached the budget
    with pytest.raises(ReplayError, match="ran past"):
        replay_erl(bad, cfg)


# --------------------------------------------------------------------------- determinism, resume


@pytest.mark.parametrize("algo,over,fixture", [("erl", ERL_OVER, "erl_run"), ("cemrl", CEM_OVER, "cem_run")])
def test_same_seed_same_log(algo, over, fixture, request):
    cfg, _, ev, _ = request.getfixturevalue(fixture)
    _, again = run_generations_local(cfg, until_t=1)
    n = len(strip(again))
    assert strip(again) == strip(ev)[:n]
    _, other = run_generations_local(cfg_of(algo, **{**over, "seed": 1}), until_t=1)
    f0 = next(e for e in ev if e["kind"] == "generation")["fitness"]
    f1 = next(e for e in other if e["kind"] == "generation")["fitness"]
    assert f0 != f1


@pytest.mark.parametrize("fixture", ["erl_run", "cem_run"])
def test_resume_from_checkpoint_equals_straight_run(fixture, request, tmp_path):
    cfg, _, ev, run_dir = request.getfixturevalue(fixture)
    ckpts = list_checkpoints(run_dir)
    assert len(ckpts) >= 3
    ckpt = ckpts[0]  # the first one, mid-run
    st = json.loads((ckpt / "coordinator.json").read_text())
    assert 0 < st["t"] < cfg.total_steps and (ckpt / "method.npz").is_file() and (ckpt / "buffer.npz").is_file()
    loop = GenerationLoop(cfg, LocalPopulation(population_config(cfg)))
    loop.load_checkpoint(ckpt)
    rest = loop.run()
    assert rest[0]["kind"] == "resumed" and rest[0]["t"] == st["t"]
    straight = strip(ev)
    assert strip(rest) == straight[len(straight) - len(strip(rest)):]
    assert ev[st["num_events"] - 1]["kind"] == "checkpoint"  # the checkpoint counts the events up to its own


# --------------------------------------------------------------------------- config, CLI, sizes


def test_population_sizes_and_roles():
    assert population_size(cfg_of("erl")) == 11 and population_size(cfg_of("cemrl")) == 10
    assert population_size(cfg_of("terl")) == 5
    assert population_config(cfg_of("erl", **ERL_OVER)).terl.pop_size == 5
    assert population_config(cfg_of("terl")) == cfg_of("terl")


def test_authors_per_task_defaults():
    s = erl_settings(run_config({"algo": "erl", "env": "Hopper-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.3, 5, 1)
    s = erl_settings(run_config({"algo": "erl", "env": "Walker2d-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.2, 3, 10)
    s = erl_settings(run_config({"algo": "erl", "env": "Ant-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.3, 1, 1)
    s = erl_settings(run_config({"algo": "erl", "env": "Reacher-v5"}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.2, 5, 10)
    s = erl_settings(run_config({"algo": "erl", "env": "HalfCheetah-v5", "erl": {"num_evals": 2}}))
    assert (s["elite_fraction"], s["num_evals"], s["synch_period"]) == (0.1, 2, 10)
    assert (s["pop_size"], s["tournament_size"], s["crossover_prob"], s["mutation_prob"]) == (10, 3, 0.0, 0.9)
    assert (s["mut_strength"], s["mut_fraction"], s["super_mut_strength"], s["super_mut_prob"], s["reset_prob"],
            s["weight_clamp"]) == (0.05, 0.1, 10.0, 0.05, 0.05, 1e6)
    c = cemrl_settings(run_config({"algo": "cemrl"}))
    assert (c["pop_size"], c["n_grad"], c["parents"], c["sigma_init"], c["damp"], c["damp_limit"], c["damp_tau"],
            c["elitism"], c["antithetic"], c["n_episodes"]) == (10, 5, 5, 1e-3, 1e-3, 1e-5, 0.95, False, True, 1)


@pytest.mark.parametrize("over,field", [
    ({"erl.pop_size": 1}, "erl.pop_size"),
    ({"erl.elite_fraction": 0.0}, "erl.elite_fraction"),
    ({"erl.num_evals": 0}, "erl.num_evals"),
    ({"erl.mutation_prob": 1.5}, "erl.mutation_prob"),
    ({"erl.super_mut_prob": 0.6, "erl.reset_prob": 0.6}, "erl.reset_prob"),
    ({"cemrl.pop_size": 5, "cemrl.antithetic": True}, "cemrl.antithetic"),
    ({"cemrl.n_grad": 11}, "cemrl.n_grad"),
    ({"cemrl.sigma_init": 0.0}, "cemrl.sigma_init"),
    ({"cemrl.damp_tau": 2.0}, "cemrl.damp_tau"),
    ({"algo": "erl", "td3.random_steps": 100}, "td3.random_steps"),
])
def test_validation_names_the_field(over, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        run_config(over)


def test_cli_pop_size_goes_to_the_method(tmp_path):
    from terl_ray.run import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(["--algo", "erl", "--pop-size", "4"]))
    assert cfg.erl.pop_size == 4 and cfg.terl.pop_size == 5
    cfg = resolve_config(build_parser().parse_args(["--algo", "cemrl", "--pop-size", "6"]))
    assert cfg.cemrl.pop_size == 6
    cfg = resolve_config(build_parser().parse_args(["--pop-size", "3"]))
    assert cfg.terl.pop_size == 3 and cfg.algo == "terl"


def test_tune_bundles_count_the_methods_individuals():
    from terl_ray.core.config import to_dict
    from terl_ray.service.tune import trial_bundles

    assert len(trial_bundles(to_dict(cfg_of("erl", **ERL_OVER)))) == 1 + 5
    assert len(trial_bundles(to_dict(cfg_of("cemrl", **CEM_OVER)))) == 1 + 4


def test_report_shows_erl_and_cemrl_columns(erl_run, cem_run, tmp_path):
    from terl_ray.core.outputs import finish_run, write_config, write_tests_csv
    from terl_ray.analysis.report import build, label, variant_order

    for cfg, _, ev, _ in (erl_run, cem_run):
        d = tmp_path / cfg.algo
        d.mkdir()
        write_config(d, cfg)
        write_tests_csv(d, ev)
        finish_run(d, cfg, ev, 1.0)
    rep = build(tmp_path)
    header = rep.table_md.splitlines()[0]
    assert "ERL (TD3)" in header and "CEM-RL" in header
    assert variant_order(["td3", "cemrl", "terl", "erl", "ppo"]) == ["terl", "erl", "cemrl", "td3", "ppo"]
    assert label("erl") == "ERL (TD3)" and label("cemrl") == "CEM-RL"
    assert rep.figures["fig3"] is not None
    assert set(rep.runs["pop_size"]) == {4.0}


def test_method_configs_document_every_field():
    from dataclasses import fields

    from terl_ray.algorithms.config import CEMRLConfig, ERLConfig
    from terl_ray.core.config import field_help

    for cls, src in ((ERLConfig, "run_erl.py"), (CEMRLConfig, "es_grad.py")):
        h = field_help(cls)
        assert set(h) == {f.name for f in fields(cls)} and all(v.strip() for v in h.values())
        assert src in cls.__doc__


def test_erl_grids():
    from pathlib import Path

    from terl_ray.service.experiment import load_experiment

    root = Path(__file__).resolve().parents[2] / "tune_configs"
    paper = load_experiment(root / "paper_erl.yaml").trials
    assert len(paper) == 4 * 9 * 5 and {c.algo for c in paper} == {"erl", "cemrl", "pderl", "erl-re2"}
    assert {c.env for c in paper} == {"HalfCheetah-v5", "Swimmer-v5", "Reacher-v5", "Hopper-v5", "Ant-v5",
                                      "Walker2d-v5", "BipedalWalker-v3", "LunarLanderContinuous-v3", "Pendulum-v1"}
    assert all(c.total_steps == 1_000_000 and c.erl.pop_size == 10 and c.cemrl.pop_size == 10
               and c.pderl.pop_size == 10 and c.erl_re2.pop_size == 5 for c in paper)
    smoke = load_experiment(root / "erl_family_smoke.yaml").trials
    assert sorted((c.algo, c.seed) for c in smoke) == [(a, s) for a in ("cemrl", "erl", "erl-re2", "pderl")
                                                       for s in (0, 1)]


def test_rollout_is_idempotent_per_key():
    from terl_ray.core.buffer import ReplayBuffer
    from terl_ray.loops.individual import Individual

    cfg = cfg_of("erl", **ERL_OVER)
    buf = ReplayBuffer(3, 1, 10_000)
    ind = Individual(0, cfg, buf)
    first = ind.rollout(2, 0.0, None, ("gen", 0, 0, 0))
    assert first["steps"] == 400 and len(buf) == 400 and len(first["returns"]) == 2
    again = ind.rollout(2, 0.0, None, ("gen", 0, 0, 0))  # a retried call: nothing added twice
    assert again["retried"] and again["steps"] == 400 and again["fitness"] == first["fitness"] and len(buf) == 400


def test_a_non_finite_member_stops_the_run_without_a_checkpoint(tmp_path):
    cfg = cfg_of("erl", **ERL_OVER)
    loop = GenerationLoop(cfg, LocalPopulation(population_config(cfg)))
    ev = loop.run(until_t=1000, run_dir=tmp_path)
    n_ckpt = len(list_checkpoints(tmp_path))
    loop.method.pop[2] = np.full_like(loop.method.pop[2], np.nan)
    ev = loop.run(run_dir=tmp_path)
    stop = [e for e in ev if e["kind"] == "stopped"]
    assert len(stop) == 1 and stop[0]["individual"] == 2 and "actor weights" in stop[0]["quantity"]
    assert loop.done and loop.progress()["stopped"] and loop.t == 1000
    assert not [e for e in ev if e["kind"] in ("generation", "test", "checkpoint")]
    assert len(list_checkpoints(tmp_path)) == n_ckpt
