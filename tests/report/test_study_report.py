"""What the 10-seed study and the ablations read in the report: the learning curves' 95% CI
bands and published-TD3 line, the event-log counts against the outcome (Spearman's rho per
task and pooled, the runs with and without stage-2 copies), the ablation section's
statistics, and the report's --seeds / --envs selection.

Every number is checked against a hand computation or a bootstrap written here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.stats import spearmanr

from terl_ray.analysis import report, stats
from terl_ray.analysis.diagnostics import COLUMNS, OUTCOME_DIAGNOSTICS, copy_split_table, outcome_table

from .test_stats import bootstrap_by_hand, p_by_hand


# --------------------------------------------------------------------------- curve bands


def test_mean_band_is_the_student_t_interval_by_hand():
    m = np.array([[1.0, 10.0], [2.0, 14.0], [6.0, 12.0]])
    mean, lo, hi = stats.mean_band(m)
    # column 0: mean 3, sample std sqrt(7), t(0.975, 2) = 4.302652729911275
    half = 4.302652729911275 * 7 ** 0.5 / 3 ** 0.5
    assert mean[0] == pytest.approx(3.0) and (lo[0], hi[0]) == (pytest.approx(3.0 - half), pytest.approx(3.0 + half))
    half = 4.302652729911275 * 2.0 / 3 ** 0.5  # column 1: mean 12, sample std 2
    assert (lo[1], hi[1]) == (pytest.approx(12.0 - half), pytest.approx(12.0 + half))


def test_mean_band_covers_the_mean_95_percent_of_the_time_at_3_runs():
    # the reason it is not a percentile bootstrap: at 3 runs that covers ~73%
    rng = np.random.default_rng(0)
    m = rng.normal(5.0, 2.0, size=(3, 20_000))
    _, lo, hi = stats.mean_band(m)
    cover = float(np.mean((lo <= 5.0) & (5.0 <= hi)))
    assert 0.94 < cover < 0.96


def test_mean_band_of_equal_runs_is_the_curve_and_of_one_run_is_none():
    curve = np.array([1.0, 5.0, 2.0])
    mean, lo, hi = stats.mean_band(np.stack([curve] * 4))
    assert mean == pytest.approx(curve) and lo == pytest.approx(curve) and hi == pytest.approx(curve)
    mean, lo, hi = stats.mean_band(curve[None, :])
    assert mean == pytest.approx(curve) and np.isnan(lo).all() and np.isnan(hi).all()


def test_a_non_finite_step_leaves_a_gap_not_an_error():
    m = np.array([[1.0, 2.0, np.nan, 4.0], [3.0, 2.0, 5.0, 6.0], [2.0, 5.0, 1.0, 8.0]])
    mean, lo, hi = stats.mean_band(m)
    assert np.isnan(mean[2]) and np.isnan(lo[2]) and np.isnan(hi[2])
    ok = [0, 1, 3]
    mean_ok, lo_ok, hi_ok = stats.mean_band(m[:, ok])
    assert mean[ok] == pytest.approx(mean_ok) and lo[ok] == pytest.approx(lo_ok) and hi[ok] == pytest.approx(hi_ok)


# --------------------------------------------------------------------------- rank correlation


def test_stratified_spearman_by_hand():
    # task a: ranks of y are 1 3 2 4 against 1 2 3 4, sum d^2 = 2, rho = 1 - 6 * 2 / (4 * 15) = 0.8;
    # task b: x constant, no rank order, left out; task c: y falls as x rises, rho = -1.
    x = [1, 2, 3, 4, 5, 5, 5, 1, 2, 3]
    y = [10, 30, 20, 40, 1, 2, 3, 3, 2, 1]
    s = ["a"] * 4 + ["b"] * 3 + ["c"] * 3
    rho, n = stats.stratified_spearman(x, y, s)
    assert n == 7 and rho == pytest.approx((4 * 0.8 + 3 * -1.0) / 7)
    # one stratum: plain Spearman, ties as average ranks
    xt, yt = [1, 2, 2, 3, 5, 4], [2.0, 1.0, 4.0, 4.0, 9.0, 3.0]
    assert stats.stratified_spearman(xt, yt, [0] * 6)[0] == pytest.approx(spearmanr(xt, yt).statistic)
    assert np.isnan(stats.stratified_spearman([1, 1, 1], [1, 2, 3], [0, 0, 0])[0])


def test_spearman_test_against_scipys_permutation_test():
    from scipy.stats import permutation_test

    rng = np.random.default_rng(3)
    x = rng.normal(size=7)
    y = x + rng.normal(scale=1.2, size=7)
    rho, p, n = stats.spearman_test(x, y, permutations=20_000, seed=1)
    ref = permutation_test((x,), lambda a: spearmanr(a, y).statistic, permutation_type="pairings",
                           n_resamples=np.inf, alternative="two-sided")  # exact: all 7! pairings
    assert n == 7 and rho == pytest.approx(spearmanr(x, y).statistic)
    assert p == pytest.approx(ref.pvalue, abs=0.01)


def test_stratified_permutation_test_against_a_loop_written_here():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(size=6), rng.integers(0, 4, size=5).astype(float), np.ones(4)])
    y = np.concatenate([x[:6] + rng.normal(size=6), rng.normal(size=5) * 100, rng.normal(size=4)])
    s = ["a"] * 6 + ["b"] * 5 + ["c"] * 4  # task c: x constant, never counted
    rho, p, n = stats.spearman_test(x, y, s, permutations=4000, seed=2)

    def pooled(yy):
        tot = 0.0
        for k, size in (("a", 6), ("b", 5)):
            sel = np.array(s) == k
            tot += spearmanr(x[sel], yy[sel]).statistic * size
        return tot / 11

    assert n == 11 and rho == pytest.approx(pooled(y))
    r = np.random.default_rng(8)
    hits = 0
    for _ in range(4000):
        yy = y.copy()
        for k in ("a", "b", "c"):
            idx = np.flatnonzero(np.array(s) == k)
            yy[idx] = yy[r.permutation(idx)]
        hits += abs(pooled(yy)) >= abs(rho) - 1e-12
    assert p == pytest.approx((1 + hits) / 4001, abs=0.025)


def test_spearman_test_refuses_bad_input_and_says_nan_when_nothing_varies():
    with pytest.raises(ValueError, match="one value per run"):
        stats.spearman_test([1, 2, 3], [1, 2])
    with pytest.raises(ValueError, match="NaN"):
        stats.spearman_test([1, 2, float("nan")], [1, 2, 3])
    rho, p, n = stats.spearman_test([0, 0, 0], [1, 2, 3])
    assert np.isnan(rho) and np.isnan(p) and n == 0


def test_holm_against_statsmodels():
    multipletests = pytest.importorskip("statsmodels.stats.multitest").multipletests
    ps = np.array([0.01, 0.04, 0.03, 0.2, 0.004])
    assert stats.holm(ps) == pytest.approx(multipletests(ps, method="holm")[1])
    with_nan = stats.holm([0.02, np.nan, 0.01])
    assert np.isnan(with_nan[1]) and with_nan[[0, 2]] == pytest.approx(multipletests([0.02, 0.01], method="holm")[1])


# --------------------------------------------------------------------------- outcome tables


def _diag_rows(rows: list[dict]) -> pd.DataFrame:
    full = [{**{c: None for c in COLUMNS}, "algorithm": "terl", "variant": "terl", "stage2_t": 75_000,
             **r} for r in rows]
    return pd.DataFrame(full, columns=COLUMNS)


def test_outcome_table_is_spearman_per_task_and_the_weighted_mean_pooled():
    rng = np.random.default_rng(0)
    rows, scores = [], []
    for env, n in (("Hopper-v5", 6), ("Walker2d-v5", 5)):
        for k in range(n):
            rd = f"/runs/{env}/terl-s{k}"
            rows.append({"env": env, "seed": k, "run_dir": rd, "copies": int(rng.integers(0, 20)),
                         "b_share_stage2": float(rng.uniform(0.1, 0.3)), "updates_b_vs_td3": float(rng.uniform(0.7, 0.9)),
                         "stage2_t": int(rng.integers(70_000, 80_000)), "b_changes": int(rng.integers(0, 6))})
            scores.append({"run_dir": rd, "score": float(rng.normal(1000, 500))})
    # a TD3 row and a TERL run with no score are not counted
    rows.append({"env": "Hopper-v5", "seed": 0, "run_dir": "/runs/td3", "algorithm": "td3", "copies": 0})
    rows.append({"env": "Hopper-v5", "seed": 9, "run_dir": "/runs/unscored", "copies": 3, "b_share_stage2": 0.2})
    diag, sc = _diag_rows(rows), pd.DataFrame(scores)
    out = outcome_table(diag, sc, permutations=500, seed=0)
    assert set(out["diagnostic"]) == set(OUTCOME_DIAGNOSTICS)
    joined = diag.merge(sc, on="run_dir")
    for col in OUTCOME_DIAGNOSTICS:
        per = {}
        for env, g in joined[joined["algorithm"] == "terl"].groupby("env"):
            per[env] = (spearmanr(g[col].astype(float), g["score"]).statistic, len(g))
            r = out[(out["diagnostic"] == col) & (out["task"] == env)].iloc[0]
            assert r["rho"] == pytest.approx(per[env][0]) and r["n_runs"] == len(g)
            assert 0 < r["p"] <= 1 and np.isnan(r["p_holm"])  # Holm only over the pooled column
        pooled = out[(out["diagnostic"] == col) & (out["task"] == stats.ALL_TASKS)].iloc[0]
        assert pooled["rho"] == pytest.approx(sum(r * n for r, n in per.values()) / 11) and pooled["n_counted"] == 11
    head = out[out["task"] == stats.ALL_TASKS]
    assert head["p_holm"].to_numpy() == pytest.approx(stats.holm(head["p"].to_numpy()))
    assert (head["p_holm"] >= head["p"]).all()


def test_copy_split_by_hand():
    rows, scores = [], []
    hop = [(0, 100.0), (0, 200.0), (0, 300.0), (0, 150.0), (0, 50.0),
           (2, 250.0), (5, 400.0), (1, 500.0), (3, 120.0), (1, 600.0)]
    for k, (copies, score) in enumerate(hop):
        rows.append({"env": "Hopper-v5", "seed": k, "run_dir": f"/h{k}", "copies": copies})
        scores.append({"run_dir": f"/h{k}", "score": score})
    rows.append({"env": "Hopper-v5", "seed": 99, "run_dir": "/never", "copies": 0, "stage2_t": None})  # no stage 2
    scores.append({"run_dir": "/never", "score": 9999.0})
    rows.append({"env": "Hopper-v5", "seed": 98, "run_dir": "/short", "copies": 0})  # ended short: left out
    scores.append({"run_dir": "/short", "score": -9999.0, "short": True})
    for k, (copies, score) in enumerate([(0, 10.0), (0, 20.0), (1, 30.0), (4, 15.0), (2, 40.0)]):
        rows.append({"env": "Walker2d-v5", "seed": k, "run_dir": f"/w{k}", "copies": copies})
        scores.append({"run_dir": f"/w{k}", "score": score})
    rows.append({"env": "HalfCheetah-v5", "seed": 0, "run_dir": "/c0", "copies": 3})  # one group only
    scores.append({"run_dir": "/c0", "score": 10.0})
    sc = pd.DataFrame(scores).assign(short=lambda f: f["short"].fillna(False).astype(bool))
    t = copy_split_table(_diag_rows(rows), sc, reps=300).set_index("task")
    h = t.loc["Hopper-v5"]
    zero, some = [100.0, 200.0, 300.0, 150.0, 50.0], [250.0, 400.0, 500.0, 120.0, 600.0]
    assert (h["n_zero"], h["n_some"]) == (5, 5)
    assert (h["mean_zero"], h["mean_some"]) == (pytest.approx(np.mean(zero)), pytest.approx(np.mean(some)))
    assert h["p_some"] == pytest.approx(p_by_hand(some, zero)) == pytest.approx(21 / 25)
    assert h["ci_low"] <= h["p_some"] <= h["ci_high"]
    w = t.loc["Walker2d-v5"]  # 2 against 3 runs: the probability, but no interval
    assert w["p_some"] == pytest.approx(p_by_hand([30.0, 15.0, 40.0], [10.0, 20.0])) and np.isnan(w["ci_low"])
    c = t.loc["HalfCheetah-v5"]
    assert (c["n_zero"], c["n_some"]) == (0, 1) and np.isnan(c["p_some"])


def test_runs_short_of_their_budget_are_left_out_of_the_correlations(tmp_path):
    rows = [{"env": "Hopper-v5", "seed": k, "run_dir": f"/h{k}", "copies": k, "b_changes": k % 3,
             "b_share_stage2": 0.1 * k, "updates_b_vs_td3": 0.8, "stage2_t": 75_000 + k} for k in range(6)]
    scores = pd.DataFrame({"run_dir": [f"/h{k}" for k in range(6)], "score": [5.0, 4.0, 3.0, 2.0, 1.0, 100.0],
                           "short": [False] * 5 + [True]})
    out = outcome_table(_diag_rows(rows), scores, permutations=200).set_index("diagnostic")
    assert out.loc["copies", "n_runs"] == 5 and out.loc["copies", "rho"] == pytest.approx(-1.0)


# --------------------------------------------------------------------------- runs on disk


def _run(root: Path, env: str, name: str, seed: int, finals: float, budget: int = 300_000,
         terl: dict | None = None, algo: str = "terl") -> Path:
    d = root / env / f"{name}-s{seed}"
    d.mkdir(parents=True)
    cfg = {"env": env, "algo": algo, "seed": seed, "total_steps": budget}
    if terl:
        cfg["terl"] = terl
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    rows = "".join(f"{t},1,0,{finals * t / budget},1.0,{t / 100}\n" for t in (budget // 3, 2 * budget // 3, budget))
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n" + rows)
    return d


@pytest.fixture(scope="module")
def ablation_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("abl")
    finals = {"terl": [1000.0, 2000.0, 3000.0], "own-best": [1500.0, 900.0, 800.0],
              "exploration-only": [500.0, 2500.0, 700.0], "td3": [1200.0, 1800.0, 2100.0]}
    extra = {"own-best": {"copy_rule": "own_best"}, "exploration-only": {"ratio": 1.0}}
    for env in ("Hopper-v5", "Walker2d-v5"):
        for name, fs in finals.items():
            for seed, f in enumerate(fs):
                _run(root, env, name, seed, f + (100.0 if env == "Walker2d-v5" else 0.0), terl=extra.get(name),
                     algo="td3" if name == "td3" else "terl")
    _run(root, "HalfCheetah-v5", "terl", 0, 5000.0)  # a task without ablation runs
    _run(root, "HalfCheetah-v5", "td3", 0, 6000.0, algo="td3")
    return root, finals


def test_ablation_section_has_its_own_statistics_with_td3_beside(ablation_runs, tmp_path):
    root, finals = ablation_runs
    files = report.make_report([root], tmp_path / "rep", reps=200)
    iqm = pd.read_csv(files["abl_iqm_csv"])
    poi = pd.read_csv(files["abl_poi_csv"])
    # only the ablation tasks: the aggregate of every variant is over the same two tasks
    assert set(iqm["task"]) == {"Hopper-v5", "Walker2d-v5", stats.ALL_TASKS}
    assert set(iqm["variant"]) == {"terl", "own-best", "exploration-only", "td3"}
    for y in ("own-best", "exploration-only", "td3"):
        r = poi[(poi["statistic"] == "final") & (poi["task"] == "Hopper-v5") & (poi["y"] == y)].iloc[0]
        assert r["x"] == "terl" and r["p"] == pytest.approx(p_by_hand(finals["terl"], finals[y]))
    abl = pd.read_csv(files["ablation_csv"])
    assert "td3" in set(abl["variant"])  # TD3 as the reference of Figure 5's table
    assert "fig5" in files
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "P(TERL > variant)" in md


def _curve_run(root: Path, env: str, name: str, seed: int, returns: list[float], every: int = 5_000,
               terl: dict | None = None, algo: str = "terl") -> Path:
    """A run with a test at every multiple of ``every`` (landing 37 steps late), returns as given."""
    d = root / env / f"{name}-s{seed}"
    d.mkdir(parents=True)
    budget = every * len(returns)
    cfg = {"env": env, "algo": algo, "seed": seed, "total_steps": budget, "terl": {"test_every": every, **(terl or {})}}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    rows = "".join(f"{every * (k + 1) + 37},1,0,{r},1.0,{k}\n" for k, r in enumerate(returns))
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n" + rows)
    return d


def test_ablation_section_reads_the_early_training_average(tmp_path):
    # 20 tests of 5,000 steps (budget 100,000): the first 25% is the first 5 tests. Exploitation
    # only is ahead over those and behind at the end, the paper's Figure 5 claim; TERL ahead of
    # exploration only throughout.
    root = tmp_path / "runs"
    rng = np.random.default_rng(3)
    curves = {"terl": lambda k: 100.0 * k, "exploitation-only": lambda k: 400.0 + 40.0 * k,
              "exploration-only": lambda k: 50.0 * k, "td3": lambda k: 80.0 * k}
    extra = {"exploitation-only": {"ratio": 0.0}, "exploration-only": {"ratio": 1.0}}
    early, final = {}, {}
    for env in ("Hopper-v5", "Walker2d-v5"):
        for name, f in curves.items():
            for seed in range(4):
                returns = [f(k) + float(rng.normal(0.0, 30.0)) for k in range(20)]
                _curve_run(root, env, name, seed, returns, terl=extra.get(name), algo="td3" if name == "td3" else "terl")
                early.setdefault((env, name), []).append(float(np.mean(returns[:5])))
                final.setdefault((env, name), []).append(returns[-1])
    files = report.make_report([root], tmp_path / "rep", reps=200)
    poi = pd.read_csv(files["abl_poi_csv"])
    iqm = pd.read_csv(files["abl_iqm_csv"])
    assert {"final", "late", "early"} <= set(poi["statistic"]) and "early" in set(iqm["statistic"])
    for env in ("Hopper-v5", "Walker2d-v5"):
        for y in ("exploitation-only", "exploration-only"):
            for stat, want in (("early", early), ("final", final)):
                r = poi[(poi["statistic"] == stat) & (poi["task"] == env) & (poi["y"] == y)].iloc[0]
                assert r["p"] == pytest.approx(p_by_hand(want[(env, "terl")], want[(env, y)]))
        e = poi[(poi["statistic"] == "early") & (poi["task"] == env) & (poi["y"] == "exploitation-only")].iloc[0]
        f = poi[(poi["statistic"] == "final") & (poi["task"] == env) & (poi["y"] == "exploitation-only")].iloc[0]
        assert e["p"] == 0.0 and f["p"] == 1.0  # ahead early, overtaken later: what the curves were made to say
        r = iqm[(iqm["statistic"] == "early") & (iqm["task"] == env) & (iqm["variant"] == "terl")].iloc[0]
        assert r["mean"] == pytest.approx(np.mean(early[(env, "terl")]))  # raw: no anchor at 100,000 steps
    # the main statistics (TERL against TD3 here) keep the final return and the late average only
    assert set(pd.read_csv(files["iqm_csv"])["statistic"]) == {"final", "late"}
    assert set(pd.read_csv(files["poi_csv"])["statistic"]) == {"final", "late"}
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "IQM of the early-training average (the mean of each run's tests over the first 25%" in md
    assert "| early-training average | X = exploitation only |" in md
    assert "### IQM of the early-training average" not in md


def test_curves_have_ci_bands_and_the_published_td3_line(ablation_runs):
    root, _ = ablation_runs
    rep = report.build(root, reps=200)
    c = rep.figures["fig3"]
    assert rep.figures["fig5"] is not None
    hop = report.learning_curves(rep.df[rep.df["env"] == "Hopper-v5"], ["terl"])
    assert (hop["ci_low"] <= hop["mean"] + 1e-9).all() and (hop["mean"] <= hop["ci_high"] + 1e-9).all()
    assert report.published_anchor(rep.df, "Hopper-v5") == (300_000.0, stats.PUBLISHED_TD3[300_000]["Hopper"])
    lines = {ax.get_title(): [ln for ln in ax.get_lines() if str(ln.get_label()).startswith("published TD3")]
             for ax in c.axes}
    for env, base in (("Hopper-v5", "Hopper"), ("Walker2d-v5", "Walker2d"), ("HalfCheetah-v5", "HalfCheetah")):
        (ln,) = lines[env]
        assert set(np.asarray(ln.get_ydata(), float)) == {stats.PUBLISHED_TD3[300_000][base]}


def test_no_published_line_at_a_budget_without_one(tmp_path):
    for seed in (0, 1):
        _run(tmp_path / "r", "Hopper-v5", "terl", seed, 800.0 + seed, budget=100_000)
    rep = report.build(tmp_path / "r", reps=100)
    assert report.published_anchor(rep.df, "Hopper-v5") is None
    assert not [ln for ax in rep.figures["fig3"].axes for ln in ax.get_lines()
                if str(ln.get_label()).startswith("published TD3")]


# --------------------------------------------------------------------------- --seeds / --envs


@pytest.mark.parametrize("text, want", [("0-4", [0, 1, 2, 3, 4]), ("3", [3]), ("0,2,5-6", [0, 2, 5, 6]),
                                        ("4-4,1", [1, 4])])
def test_parse_seeds(text, want):
    assert report.parse_seeds(text) == want


@pytest.mark.parametrize("text", ["", "a", "1-", "-1", "4-2", "1.5", "\u00b2"])
def test_parse_seeds_refuses(text):
    with pytest.raises(ValueError):
        report.parse_seeds(text)


def test_seed_and_env_selection(ablation_runs, tmp_path, capsys):
    root, _ = ablation_runs
    out = tmp_path / "sel"
    assert report.main([str(root), "--out", str(out), "--seeds", "0-1", "--envs", "Hopper-v5",
                        "--bootstrap-reps", "50"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert set(runs["seed"]) == {0, 1} and set(runs["env"]) == {"Hopper-v5"} and len(runs) == 8
    assert set(pd.read_parquet(out / "results.parquet")["seed"]) == {0, 1}
    assert "only seeds 0, 1" in (out / "report.md").read_text()
    before = sorted(p.name for p in out.iterdir())
    # an environment without runs, or a bad seed list: one line, exit 2, nothing written
    assert report.main([str(root), "--out", str(out), "--envs", "Ant-v5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Ant-v5" in err and "Hopper-v5" in err
    assert report.main([str(root), "--out", str(out), "--seeds", "5-2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seeds" in err and "2-5" in err
    # one seed of the list missing is an error too, naming the seeds there are
    assert report.main([str(root), "--out", str(out), "--seeds", "0,7"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "seed(s) 7" in err and "0, 1, 2" in err
    assert report.main([str(root), "--out", str(out), "--envs", " , "]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == before
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_selection_that_drops_the_copies_is_not_refused(tmp_path, capsys):
    # the 3-seed study (seeds 0-1 here) and the 10-seed study holding copies of them: read
    # together they are refused, unless --seeds / --envs keep each run once
    old, new = tmp_path / "old", tmp_path / "new"
    for seed in (0, 1):
        for root in (old, new):
            _run(root, "Hopper-v5", "terl", seed, 1000.0 + seed)
    _run(new, "Hopper-v5", "terl", 2, 1500.0)
    _run(new, "Walker2d-v5", "terl", 0, 800.0)
    _run(old, "Walker2d-v5", "terl", 1, 900.0)
    out = tmp_path / "rep"
    assert report.main([str(old), str(new), "--out", str(out), "--bootstrap-reps", "20"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the same run twice" in err and not out.exists()
    assert report.main([str(old), str(new), "--out", str(out), "--seeds", "1-2"]) == 2  # seed 1: twice
    assert "the same run twice" in capsys.readouterr().err and not out.exists()
    assert report.main([str(old), str(new), "--out", str(out), "--seeds", "2", "--bootstrap-reps", "20"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs["seed"]) == [2] and Path(runs["run_dir"][0]).parent.parent.name == "new"
    out2 = tmp_path / "rep2"
    assert report.main([str(old), str(new), "--out", str(out2), "--envs", "Walker2d-v5", "--bootstrap-reps", "20"]) == 0
    assert sorted(pd.read_csv(out2 / "runs.csv")["seed"]) == [0, 1]



def test_the_published_line_follows_the_drawn_runs_budget(tmp_path):
    root = tmp_path / "mixed"
    for seed in (0, 1):
        _run(root, "Hopper-v5", "terl", seed, 1000.0 + seed)
        _run(root, "Hopper-v5", "td3", seed, 1100.0 + seed, algo="td3")
        _run(root, "Hopper-v5", "explore", seed, 900.0 + seed, budget=500_000, terl={"ratio": 1.0})
    rep = report.build(root, reps=100)
    assert report.published_anchor(rep.df, "Hopper-v5") is None  # 300k and 500k runs: no one line

    def published(fig):
        return [ln for ax in fig.axes for ln in ax.get_lines() if str(ln.get_label()).startswith("published TD3")]

    # Figure 3 draws TERL and TD3 (both 300k): the line; Figure 5 adds the 500k variant: none
    assert len(published(rep.figures["fig3"])) == 1 and not published(rep.figures["fig5"])


def _logged_run(root: Path, seed: int, copies: int, final: float, last_t: int = 300_000) -> Path:
    """A TERL run folder with an event log: the stage switch, then `copies` stage-2 copies."""
    import json

    d = _run(root, "Hopper-v5", "terl", seed, final)
    if last_t != 300_000:  # cut its tests back: it ended short
        rows = [r for r in (d / "tests.csv").read_text().splitlines()[1:] if int(r.split(",")[0]) <= last_t]
        (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n"
                                     + "".join(r + "\n" for r in rows))
    recs = [{"kind": "evaluation", "t": 1000, "stage": 1, "individual": 1, "fitness": 10.0, "steps": 1000,
             "B": [None, 10.0], "b": 1, "e": 1, "copied_to_best": False, "trained": 1, "updates": 1000},
            {"kind": "stage", "t": 75_000, "stage": 2}]
    for k in range(copies):
        recs.append({"kind": "evaluation", "t": 80_000 + k, "stage": 2, "individual": 0, "fitness": 20.0 + k,
                     "steps": 1, "B": [20.0 + k, 20.0 + k], "b": 1, "e": 0, "copied_to_best": True,
                     "trained": 1, "updates": 1})
    (d / "events.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return d


def test_the_report_leaves_short_runs_out_of_the_correlations_and_says_so(tmp_path):
    root = tmp_path / "logged"
    for seed, (copies, final) in enumerate([(0, 100.0), (1, 300.0), (2, 200.0), (3, 500.0), (4, 400.0)]):
        _logged_run(root, seed, copies, final)
    short = _logged_run(root, 5, 9, -50.0, last_t=200_000)
    files = report.make_report([root], tmp_path / "rep", reps=100)
    out = pd.read_csv(files["outcome_csv"]).set_index("diagnostic")
    # copies 0..4 against finals 100, 300, 200, 500, 400: rho = 0.8 on the five full runs
    assert out.loc["copies", "n_runs"] == 5 and out.loc["copies", "rho"] == pytest.approx(0.8)
    md = (tmp_path / "rep" / "report.md").read_text()
    section = md.split("### The event logs against the outcome")[1]
    assert "ended short of their budget" in section and str(short.resolve()) in section


def test_report_files_name_the_runs_under_the_current_folder_relatively(ablation_runs, tmp_path, monkeypatch):
    # A report committed beside its runs must not carry this machine's absolute paths.
    root, _ = ablation_runs
    monkeypatch.chdir(root.parent)
    out = tmp_path / "rel"
    assert report.main([str(root), "--out", str(out), "--envs", "Hopper-v5", "--bootstrap-reps", "50"]) == 0
    # (these runs have no event logs, so no diagnostics.csv: write_report passes it through
    # the same shareable_run_dirs, checked on its own below)
    assert not (out / "diagnostics.csv").exists()
    for df in (pd.read_csv(out / "runs.csv"), pd.read_parquet(out / "results.parquet")):
        dirs = set(df["run_dir"])
        assert dirs and all(not Path(d).is_absolute() and d.startswith(root.name + "/") for d in dirs)
        assert all((root.parent / d / "tests.csv").is_file() for d in dirs)
    # from a folder the runs are not under, the paths stay absolute (and still name the runs)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out2 = tmp_path / "abs"
    assert report.main([str(root), "--out", str(out2), "--envs", "Hopper-v5", "--bootstrap-reps", "50"]) == 0
    dirs = set(pd.read_csv(out2 / "runs.csv")["run_dir"])
    assert dirs and all(Path(d).is_absolute() and (Path(d) / "tests.csv").is_file() for d in dirs)


def test_shareable_run_dirs_leaves_other_columns_and_non_paths_alone(tmp_path):
    df = pd.DataFrame({"run_dir": [str(tmp_path / "a" / "r1"), "/elsewhere/r2", None], "x": [1, 2, 3]})
    got = report.shareable_run_dirs(df, base=tmp_path)
    assert list(got["run_dir"][:2]) == ["a/r1", "/elsewhere/r2"] and pd.isna(got["run_dir"][2])
    assert list(got["x"]) == [1, 2, 3] and list(df["run_dir"])[0] == str(tmp_path / "a" / "r1")  # input unchanged
