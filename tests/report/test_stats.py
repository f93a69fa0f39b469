"""The report's statistics against independent computations on small hand-made sets of runs.

IQM by sorting and trimming by hand, the bootstrap by our own resampling loop (a tolerance,
not the same random numbers), P(X > Y) by counting pairs, power by the normal
approximation and by simulating t-tests. Nothing here reads a number from the code under
test to compare it with itself. No training: runs are folders of tests.csv + config.yaml.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from terl_ray.analysis import report, stats
from terl_ray.algorithms.config import run_config
from terl_ray.analysis.results import load_runs, pooled_settings
from terl_ray.core.config import to_dict

# --------------------------------------------------------------------------- by hand


def iqm_by_hand(xs) -> float:
    """Sort, drop floor(n/4) at each end, average the rest."""
    xs = sorted(float(x) for x in np.ravel(xs))
    k = len(xs) // 4
    mid = xs[k:len(xs) - k]
    return sum(mid) / len(mid)


def p_by_hand(xs, ys) -> float:
    """P(X > Y) counting every pair, a tie as 1/2."""
    wins = sum(1.0 if x > y else 0.5 if x == y else 0.0 for x in xs for y in ys)
    return wins / (len(xs) * len(ys))


def bootstrap_by_hand(columns: list[np.ndarray], stat, reps: int, seed: int) -> tuple[float, float]:
    """A stratified percentile bootstrap written here: runs resampled within each column."""
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(reps):
        vals.append(stat([c[rng.integers(0, len(c), len(c))] for c in columns]))
    return float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))


def n_normal_approx(d: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """n per arm by the normal approximation with Guenther's t-correction."""
    from scipy.stats import norm

    za, zb = norm.ppf(1 - alpha / 2), norm.ppf(power)
    return 2 * (za + zb) ** 2 / d ** 2 + za ** 2 / 4


# --------------------------------------------------------------------------- IQM


def test_trim_mean_convention_is_integer_trimming():
    from scipy.stats import trim_mean

    # floor(0.25 n) from each end, never a fraction: n = 3 and n = 5 keep everything but
    # 0 and 1 scores at each end; n = 9 keeps the middle 5.
    for xs in ([1.0, 2.0, 30.0], [5.0, 1.0, 2.0, 3.0, 100.0], [float(x) ** 2 for x in range(9)],
               [3.0, -1.0, 7.0, 7.0, 2.0, 0.5, 11.0]):
        assert trim_mean(xs, 0.25) == pytest.approx(iqm_by_hand(xs))
        assert stats.iqm(np.array(xs)) == pytest.approx(iqm_by_hand(xs))
    assert stats.iqm(np.array([1.0, 2.0, 30.0])) == pytest.approx(11.0)  # 3 runs: the plain mean
    # a (runs x tasks) matrix is trimmed over all its cells together
    m = np.array([[0.0, 10.0, 1.0], [2.0, 3.0, 4.0], [5.0, 6.0, 100.0]])
    assert stats.iqm(m) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0, 6.0]))


def test_iqm_ci_matches_an_independent_bootstrap():
    rng = np.random.default_rng(7)
    m = rng.normal(0.0, 1.0, size=(8, 3)) + np.array([0.0, 1.0, 3.0])
    point, lo, hi = stats.iqm_ci(m, reps=2000, seed=3)
    assert point == pytest.approx(iqm_by_hand(m))
    want_lo, want_hi = bootstrap_by_hand([m[:, j] for j in range(3)],
                                         lambda cols: iqm_by_hand(np.stack(cols, 1)), 2000, 11)
    width = want_hi - want_lo
    assert lo == pytest.approx(want_lo, abs=0.08 * width) and hi == pytest.approx(want_hi, abs=0.08 * width)
    assert lo < point < hi


def test_bootstrap_is_reproducible_and_leaves_numpy_alone():
    m = np.array([1.0, 4.0, 2.0, 8.0, 5.0, 7.0])
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    a = stats.iqm_ci(m, reps=300, seed=5)
    stats._MEMO.clear()
    b = stats.iqm_ci(m, reps=300, seed=5)
    assert a == b
    assert np.random.random() == before  # the global generator's state was put back
    stats._MEMO.clear()
    c = stats.iqm_ci(m, reps=300, seed=6)
    assert c[0] == a[0] and c[1:] != a[1:]  # another seed, other resamples


def test_per_task_ci_of_three_runs_lies_on_the_resample_values():
    xs = np.array([10.0, 20.0, 60.0])
    _, lo, hi = stats.iqm_ci(xs, reps=2000, seed=0)
    # every resample of 3 from 3 has an IQM (= mean) in this finite set
    means = {sum(c) / 3 for c in itertools.combinations_with_replacement(xs, 3)}
    assert min(means) <= lo < hi <= max(means)
    assert any(math.isclose(lo, v) for v in means) and any(math.isclose(hi, v) for v in means)


# --------------------------------------------------------------------------- P(X > Y)


def test_probability_of_improvement_counts_pairs_with_ties_as_half():
    x, y = np.array([3.0, 5.0, 7.0]), np.array([5.0, 1.0, 9.0, 2.0])
    p, lo, hi = stats.improvement_ci(x, y, reps=500)
    assert p == pytest.approx(p_by_hand(x, y)) == pytest.approx((2 + 2.5 + 3) / 12)  # 3 > 1, 2; 5 > 1, 2 and = 5; 7 > 5, 1, 2
    assert 0.0 <= lo <= p <= hi <= 1.0
    # two tasks: the mean of the per-task probabilities
    mx = np.array([[3.0, 0.0], [5.0, 1.0], [7.0, 2.0]])
    my = np.array([[5.0, 10.0], [1.0, 11.0], [9.0, 12.0]])
    p2, _, _ = stats.improvement_ci(mx, my, reps=200)
    assert p2 == pytest.approx((p_by_hand(mx[:, 0], my[:, 0]) + 0.0) / 2)


def test_probability_of_improvement_ci_matches_an_independent_bootstrap():
    # 8 runs each, no outlier: the bootstrap distribution is fine-grained (steps of 1/64), so two
    # independent resamplings agree on its 2.5% and 97.5% points within a few steps
    rng = np.random.default_rng(4)
    x, y = rng.normal(0.8, 1.0, 8), rng.normal(0.0, 1.0, 8)
    _, lo, hi = stats.improvement_ci(x, y, reps=1500, seed=2)
    want_lo, want_hi = bootstrap_by_hand([x, y], lambda c: p_by_hand(c[0], c[1]), 1500, 9)
    assert lo == pytest.approx(want_lo, abs=0.07) and hi == pytest.approx(want_hi, abs=0.07)
    assert hi - lo > 0.3  # a real interval, not a point


def test_scores_must_be_finite_and_tasks_must_match():
    with pytest.raises(ValueError, match="NaN or inf"):
        stats.iqm_ci(np.array([1.0, np.nan, 2.0]))
    with pytest.raises(ValueError, match="same tasks"):
        stats.improvement_ci(np.ones((3, 2)), np.ones((3, 1)))
    with pytest.raises(ValueError, match="non-empty"):
        stats.iqm_ci(np.array([]))


# --------------------------------------------------------------------------- the permutation test of P(X > Y)


def permutation_p_by_hand(xs_by_task, ys_by_task) -> float:
    """Every joint relabelling of every task's runs (the observed one included), counted."""
    def stat(pairs):
        return abs(sum(p_by_hand(a, b) for a, b in pairs) / len(pairs) - 0.5)

    observed = stat(list(zip(xs_by_task, ys_by_task)))
    per_task = []
    for a, b in zip(xs_by_task, ys_by_task):
        z = list(a) + list(b)
        splits = []
        for chosen in itertools.combinations(range(len(z)), len(a)):
            splits.append(([z[i] for i in chosen], [z[i] for i in range(len(z)) if i not in chosen]))
        per_task.append(splits)
    hits = total = 0
    for combo in itertools.product(*per_task):
        total += 1
        hits += stat(list(combo)) >= observed - 1e-12
    return hits / total


@pytest.mark.parametrize("x,y", [([970.0, 2776.0, 857.0], [3364.0, 1054.0, 3611.0]),
                                 ([1.0, 5.0, 7.0, 9.0], [2.0, 3.0, 4.0, 6.0, 8.0]),
                                 ([10.0, 11.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])])
def test_permutation_p_of_one_task_is_the_exact_mann_whitney_p(x, y):
    from scipy.stats import mannwhitneyu

    want = mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
    assert stats.improvement_test([x], [y]) == pytest.approx(want, abs=1e-12)
    assert stats.improvement_test([x], [y]) == pytest.approx(permutation_p_by_hand([x], [y]), abs=1e-12)


def test_permutation_p_over_tasks_relabels_within_each_task_only():
    # two tasks, ties across arms; 20 x 10 = 200 joint splits: exact, against brute force
    xs = [[1.0, 2.0, 2.0], [5.0, 7.0]]
    ys = [[2.0, 3.0, 4.0], [6.0, 6.0, 8.0]]
    assert stats.improvement_test(xs, ys) == pytest.approx(permutation_p_by_hand(xs, ys), abs=1e-12)
    # pooling the tasks into one would be another test: a task whose runs all beat the other
    # task's must not count as evidence (each task keeps its own scores)
    lo, hi = [[1.0, 2.0, 3.0], [101.0, 102.0, 103.0]], [[1.5, 2.5, 3.5], [100.5, 101.5, 102.5]]
    assert stats.improvement_test(lo, hi) == pytest.approx(permutation_p_by_hand(lo, hi), abs=1e-12)
    assert stats.improvement_test(lo, hi) > 0.5


def test_permutation_p_by_monte_carlo_beyond_the_exact_limit():
    from scipy.stats import mannwhitneyu

    rng = np.random.default_rng(3)
    x, y = rng.normal(0.8, 1.0, 8), rng.normal(0.0, 1.0, 8)  # C(16, 8) = 12,870 splits > 10,000
    want = mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
    got = stats.improvement_test([x], [y])
    assert got == pytest.approx(want, abs=0.015)  # 10,000 permutations: sd about 0.005
    assert got == stats.improvement_test([x], [y])  # seeded
    assert got * (1 + stats.PERMUTATIONS) == pytest.approx(round(got * (1 + stats.PERMUTATIONS)))  # (1 + hits) / (1 + N)


def test_permutation_p_over_tasks_by_monte_carlo_against_brute_force():
    # two tasks of 4 against 4: 70 x 70 = 4,900 joint splits; with 4,000 permutations the
    # Monte Carlo path runs, and must combine the tasks as the exact one does
    xs = [[3.0, 5.0, 6.0, 9.0], [1.0, 2.5, 4.0, 8.0]]
    ys = [[1.0, 2.0, 4.0, 4.5], [0.5, 1.5, 2.0, 3.0]]
    want = permutation_p_by_hand(xs, ys)
    got = stats.improvement_test(xs, ys, permutations=4000)
    assert got == pytest.approx(want, abs=0.02)  # sd of 4,000 draws about 0.004 here
    assert got * 4001 == pytest.approx(round(got * 4001))  # (1 + hits) / (1 + N): the Monte Carlo path ran
    assert stats.improvement_test(xs, ys) == pytest.approx(want, abs=1e-12)  # 4,900 <= 10,000: exact


def test_permutation_p_of_equal_arms_is_one_and_of_no_runs_nan():
    assert stats.improvement_test([[1.0, 1.0, 1.0]], [[1.0, 1.0, 1.0]]) == 1.0
    assert stats.improvement_test([[1.0, 2.0]], [[1.0, 2.0]]) == 1.0
    assert np.isnan(stats.improvement_test([[]], [[1.0]]))
    with pytest.raises(ValueError, match="NaN or inf"):
        stats.improvement_test([[1.0, np.nan]], [[1.0]])


# --------------------------------------------------------------------------- power


@pytest.mark.parametrize("d", [0.6047, 0.77, 1.24, 2.0])
def test_seeds_needed_against_the_normal_approximation_and_statsmodels(d):
    n = stats.seeds_needed(d)
    assert abs(n - math.ceil(n_normal_approx(d))) <= 1
    sm = pytest.importorskip("statsmodels.stats.power")  # arch brings statsmodels with rliable
    assert n == math.ceil(sm.TTestIndPower().solve_power(effect_size=d, alpha=0.05, power=0.8))


def test_power_by_simulating_t_tests():
    from scipy.stats import ttest_ind

    d, n = 1.0, stats.seeds_needed(1.0)
    rng = np.random.default_rng(0)
    sims = 20000
    a = rng.normal(d, 1.0, size=(sims, n))
    b = rng.normal(0.0, 1.0, size=(sims, n))
    hit = float(np.mean(ttest_ind(a, b, axis=1).pvalue < 0.05))
    assert hit == pytest.approx(stats.t_test_power(d, n), abs=0.015)
    assert stats.t_test_power(d, n) >= 0.8 > stats.t_test_power(d, n - 1)


def test_power_with_unequal_arms_by_simulating_t_tests():
    from scipy.stats import ttest_ind

    d, n, m = 1.2, 7, 12
    rng = np.random.default_rng(1)
    sims = 20000
    a = rng.normal(d, 1.0, size=(sims, n))
    b = rng.normal(0.0, 1.0, size=(sims, m))
    hit = float(np.mean(ttest_ind(a, b, axis=1).pvalue < 0.05))
    assert hit == pytest.approx(stats.t_test_power(d, n, n_y=m), abs=0.015)
    assert stats.t_test_power(d, n) < stats.t_test_power(d, n, n_y=m) < stats.t_test_power(d, m)


def test_seeds_needed_past_the_last_doubling_below_the_limit():
    # the doubling search passes 65,536 -> 131,072 > n_max: the answer (about 69,770 by the
    # normal approximation) lies between, below n_max, and must be found, not given up on
    n = stats.seeds_needed(0.015)
    assert n is not None and abs(n - math.ceil(n_normal_approx(0.015))) <= 1
    assert stats.t_test_power(0.015, n) >= 0.8 > stats.t_test_power(0.015, n - 1)
    assert stats.seeds_needed(0.015, n_max=60_000) is None


def test_pooled_sd_by_hand():
    a, b = [1.0, 2.0, 6.0], [10.0, 14.0, 9.0, 11.0]
    va = sum((x - 3.0) ** 2 for x in a) / 2
    vb = sum((x - 11.0) ** 2 for x in b) / 3
    assert stats.pooled_sd(a, b) == pytest.approx(math.sqrt((2 * va + 3 * vb) / 5))


# --------------------------------------------------------------------------- normalisation


def test_anchors_only_at_their_budget():
    a = stats.anchor("Hopper-v5", 300_000)
    assert a is not None and a.reference == 2410.0 and a.random == stats.RANDOM_SCORES["Hopper"]
    assert float(a.normalise(a.random)) == 0.0 and float(a.normalise(2410.0)) == pytest.approx(1.0)
    assert stats.anchor("Hopper-v5", 1_000_000) is None  # no published TD3 number at 1M here
    assert stats.anchor("Pendulum-v1", 300_000) is None


def test_a_task_with_runs_of_two_budgets_stays_raw_for_every_run():
    # normalising the 300k runs and keeping the 1M run raw would put two scales in one IQM
    scores = pd.DataFrame({"env": ["Hopper-v5"] * 3 + ["Walker2d-v5"] * 2, "variant": "terl",
                           "score": [2410.0, 17.0, 3500.0, 3335.0, 4.3],
                           "total_steps": [300_000.0, 300_000.0, 1_000_000.0, 300_000.0, 300_000.0]})
    fr = stats.normalised_frame(scores)
    hop, walk = fr[fr["env"] == "Hopper-v5"], fr[fr["env"] == "Walker2d-v5"]
    assert not hop["normalised"].any() and hop["norm"].tolist() == [2410.0, 17.0, 3500.0]
    assert walk["normalised"].all() and walk["norm"].tolist() == pytest.approx([1.0, 0.0])
    assert stats.task_anchor("Hopper-v5", [300_000.0, np.nan]) is None


# --------------------------------------------------------------------------- through the report


def _run(root: Path, env: str, algo: str, seed: int, tests: list[tuple[int, float]], budget: int,
         extra_cfg: dict | None = None, individuals: list[int] | None = None) -> Path:
    d = root / env / f"{algo}-s{seed}"
    d.mkdir(parents=True)
    cfg = {"env": env, "algo": algo, "seed": seed, "total_steps": budget, **(extra_cfg or {})}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    ind = individuals or [0] * len(tests)
    rows = "".join(f"{t},1,{i},{r},1.0,{t / 100}\n" for (t, r), i in zip(tests, ind))
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n" + rows)
    return d


FINALS = {  # env -> algo -> final returns of seeds 0, 1, 2 (last test at 300,000)
    "Hopper-v5": {"terl": [300.0, 1500.0, 3000.0], "td3": [2900.0, 350.0, 2600.0]},
    "Walker2d-v5": {"terl": [1000.0, 2800.0, 850.0], "td3": [3400.0, 1050.0, 3600.0]},
}


@pytest.fixture(scope="module")
def handmade(tmp_path_factory):
    root = tmp_path_factory.mktemp("handmade")
    for env, by_algo in FINALS.items():
        for algo, finals in by_algo.items():
            for seed, f in enumerate(finals):
                # tests at 100k, 200k, 280k, 300k: the late window (last 30k) holds 280k and 300k
                _run(root, env, algo, seed, [(100_000, 10.0), (200_000, f / 2), (280_000, f - 100.0), (300_000, f)],
                     300_000)
    rep = report.build(root, reps=400)
    files = report.write_report(rep, tmp_path_factory.mktemp("out"))
    return root, rep, files


def _norm(env: str, x: float) -> float:
    ref = {"Hopper": 2410.0, "Walker2d": 3335.0}[env.split("-")[0]]
    rnd = stats.RANDOM_SCORES[env.split("-")[0]]
    return (x - rnd) / (ref - rnd)


def test_report_iqm_and_poi_on_handmade_runs(handmade):
    _, rep, files = handmade
    iqm = pd.read_csv(files["iqm_csv"])
    for env, by_algo in FINALS.items():
        for algo, finals in by_algo.items():
            r = iqm[(iqm["statistic"] == "final") & (iqm["task"] == env) & (iqm["variant"] == algo)].iloc[0]
            assert r["iqm"] == pytest.approx(iqm_by_hand([_norm(env, f) for f in finals]))
            assert r["normalised"] and r["n_runs"] == 3 and r["ci_low"] <= r["iqm"] <= r["ci_high"]
            late = [((f - 100.0) + f) / 2 for f in finals]
            r = iqm[(iqm["statistic"] == "late") & (iqm["task"] == env) & (iqm["variant"] == algo)].iloc[0]
            assert r["iqm"] == pytest.approx(iqm_by_hand([_norm(env, x) for x in late]))
    for algo in ("terl", "td3"):
        allv = [_norm(e, f) for e in FINALS for f in FINALS[e][algo]]
        r = iqm[(iqm["statistic"] == "final") & (iqm["task"] == stats.ALL_TASKS) & (iqm["variant"] == algo)].iloc[0]
        assert r["n_runs"] == 6 and r["iqm"] == pytest.approx(iqm_by_hand(allv))
    poi = pd.read_csv(files["poi_csv"])
    per_task = []
    for env in FINALS:
        want = p_by_hand(FINALS[env]["terl"], FINALS[env]["td3"])
        per_task.append(want)
        r = poi[(poi["statistic"] == "final") & (poi["task"] == env) & (poi["y"] == "td3")].iloc[0]
        assert r["x"] == "terl" and r["p"] == pytest.approx(want)
    r = poi[(poi["statistic"] == "final") & (poi["task"] == stats.ALL_TASKS)].iloc[0]
    assert r["p"] == pytest.approx(np.mean(per_task)) and r["ci_low"] <= r["p"] <= r["ci_high"]
    # the permutation p-values, per task and over both, by brute force; and in the markdown cells
    md = report.render_markdown(rep, report.FILES)
    for env in FINALS:
        want = permutation_p_by_hand([FINALS[env]["terl"]], [FINALS[env]["td3"]])
        r = poi[(poi["statistic"] == "final") & (poi["task"] == env)].iloc[0]
        assert r["p_value"] == pytest.approx(want)
    both = permutation_p_by_hand([FINALS[e]["terl"] for e in FINALS], [FINALS[e]["td3"] for e in FINALS])
    r = poi[(poi["statistic"] == "final") & (poi["task"] == stats.ALL_TASKS)].iloc[0]
    assert r["p_value"] == pytest.approx(both)
    assert f"{r['p']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]; p = {both:.2f} |" in md
    # 3 runs against 3: no task can reach p < 0.1, and the report says so
    assert "cannot fall below 2/C(6, 3) = 0.1" in md and "no single task can show a difference" in md
    # the late window of these runs (no test_every on record: tests at 280k and 300k)
    assert "Each run's average holds its last 2 tests." in rep.late_md


def test_unequal_run_counts_leave_out_the_all_tasks_p_and_say_why(tmp_path):
    # TD3 has 3 runs on Hopper and 2 on Walker2d: the all-tasks P(TERL > TD3) needs a runs x
    # tasks matrix of each arm, so it is not computed, and the report's notes name the counts
    for env, by_algo in FINALS.items():
        for algo, finals in by_algo.items():
            keep = finals[:2] if (env, algo) == ("Walker2d-v5", "td3") else finals
            for seed, f in enumerate(keep):
                _run(tmp_path, env, algo, seed, [(100_000, 10.0), (300_000, f)], 300_000)
    st = report.statistics(load_runs(tmp_path), reps=200)
    poi = st.improvement
    assert set(poi["task"]) == {"Hopper-v5", "Walker2d-v5"}  # no all-tasks row
    r = poi[(poi["statistic"] == "final") & (poi["task"] == "Walker2d-v5")].iloc[0]
    assert (r["n_x"], r["n_y"]) == (3, 2)
    assert r["p"] == pytest.approx(p_by_hand(FINALS["Walker2d-v5"]["terl"], FINALS["Walker2d-v5"]["td3"][:2]))
    said = [n for n in st.notes if n.startswith("P(TERL > TD3) over all tasks: not computed")]
    assert len(said) == 1  # once, not once per statistic
    assert "TERL: Hopper-v5 3, Walker2d-v5 3; TD3: Hopper-v5 3, Walker2d-v5 2" in said[0]  # the labels
    # with the counts equal again the row is there and the note is not
    _run(tmp_path, "Walker2d-v5", "td3", 2, [(100_000, 10.0), (300_000, 3600.0)], 300_000)
    st = report.statistics(load_runs(tmp_path), reps=200)
    assert (st.improvement["task"] == stats.ALL_TASKS).sum() == 2  # final and late
    assert not [n for n in st.notes if "over all tasks: not computed" in n]
    # a non-finite test in one run's late window: its late average leaves the statistics, its
    # final return stays, so only the late-training rows over all tasks are missing, and said so
    d = tmp_path / "Walker2d-v5" / "td3-s2"
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n"
                                 "100000,1,0,10.0,1.0,1.0\n290000,1,0,nan,1.0,2.0\n300000,1,0,3600.0,1.0,3.0\n")
    st = report.statistics(load_runs(tmp_path), reps=200)
    alltasks = st.improvement[st.improvement["task"] == stats.ALL_TASKS]
    assert alltasks["statistic"].tolist() == ["final"]
    assert [n for n in st.notes if "over all tasks" in n] == [
        "P(TERL > TD3) over all tasks of the late-training average: not computed, the runs per task differ "
        "(TERL: Hopper-v5 3, Walker2d-v5 3; TD3: Hopper-v5 3, Walker2d-v5 2); it needs the same number of runs of "
        "each on every task"]
    assert [n for n in st.notes if "not in the aggregate" in n] == [
        "TD3: not in the aggregate of the late-training average (it needs the same number of runs on every "
        "normalised task: Hopper-v5, Walker2d-v5)"]


def test_the_coverage_remark_at_one_and_two_runs():
    assert "with 1 run a per-task interval is that run's score" in report._coverage_remark([1])
    assert "probability 1/4" in report._coverage_remark([2])
    assert "probability 1/27" in report._coverage_remark([3])
    assert "range of the runs" not in report._coverage_remark([5]) and report._coverage_remark([11]) == ""


def test_report_power_on_handmade_runs(handmade):
    _, _, files = handmade
    power = pd.read_csv(files["power_csv"])
    for env, margin in (("Hopper-v5", 836.0), ("Walker2d-v5", 763.0)):
        a, b = FINALS[env]["terl"], FINALS[env]["td3"]
        sp = math.sqrt((np.var(a, ddof=1) + np.var(b, ddof=1)) / 2)  # equal n: the mean of the variances
        r = power[(power["statistic"] == "final") & (power["task"] == env)].iloc[0]
        assert r["pooled_sd"] == pytest.approx(sp) and r["effect_size"] == pytest.approx(margin / sp)
        assert abs(r["seeds_per_arm"] - math.ceil(n_normal_approx(margin / sp))) <= 1


def test_report_tables_name_sample_std_and_n(handmade):
    _, rep, files = handmade
    md = files["report"].read_text()
    t2 = files["table_md"].read_text()
    assert "Mean ± sample std (n − 1), n = 3" in t2
    for f in ("table2.csv", "table2_late.csv"):
        csv = pd.read_csv(files["table_csv"].parent / f)
        for _, r in csv.iterrows():
            fin = FINALS[r["env"]][r["variant"]]
            vals = fin if f == "table2.csv" else [f_ - 50.0 for f_ in fin]
            assert r["std"] == pytest.approx(np.std(vals, ddof=1))
    # every line with a '±' is a table row or sits under a caption that names the statistic
    assert md.count("sample std (n − 1)") >= 3
    assert "## Interval estimates, probability of improvement, power" in md
    assert "(normalised)" in md and "400 replications" in md  # the bootstrap's size is stated
    assert files["fig_intervals"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert files["fig_profiles"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_short_and_over_budget_runs_are_marked(tmp_path):
    root = tmp_path / "runs"
    for seed in (0, 1):
        _run(root, "Pendulum-v1", "td3", seed, [(10_000, -500.0), (20_050, -150.0 - seed)], 20_000)
    _run(root, "Pendulum-v1", "terl", 0, [(10_000, -600.0), (15_000, -300.0)], 20_000)  # stopped early
    _run(root, "Pendulum-v1", "terl", 1, [(10_000, -600.0), (20_000, -200.0)], 20_000)
    _run(root, "Pendulum-v1", "erl", 0, [(11_000, -900.0), (22_000, -1000.0)], 20_000)  # a generation over
    rep = report.build(root, reps=50)
    row = rep.table_md.splitlines()[2]
    cells = dict(zip([c.strip() for c in rep.table_md.splitlines()[0].strip("|").split("|")][1:],
                     [c.strip() for c in row.strip("|").split("|")][1:]))
    assert cells["TERL"].endswith("†") and cells["ERL (TD3)"].endswith("‡") and not cells["TD3"].endswith(("†", "‡"))
    assert "†" in rep.late_md.splitlines()[2] and "† a run in this cell ended short" in rep.table_md
    assert any("ended short of the budget of 20,000 steps (last test at t = 15,000)" in n for n in rep.notes["table"])
    iqm = rep.stats.iqm
    assert iqm[(iqm["variant"] == "terl")]["short_runs"].tolist() == [1, 1]
    assert "†" in report.iqm_markdown(rep.stats, "final")
    assert rep.table.set_index("variant").loc["terl", "short_runs"] == 1
    assert rep.table.set_index("variant").loc["erl", "over_runs"] == 1


def test_erl_re2_champion_and_rl_agent_are_two_rows(tmp_path):
    root = tmp_path / "runs"
    cfg = {"erl_re2": {"pop_size": 5}}
    # champion (a head 0-4) and RL agent (individual 5) at every test; no event log: the
    # individual tells them apart
    champ = {0: [-400.0, -150.0], 1: [-380.0, -160.0]}
    rl = {0: [-420.0, -100.0], 1: [-300.0, -200.0]}
    for s in (0, 1):
        tests = [(10_000, champ[s][0]), (10_000, rl[s][0]), (20_200, champ[s][1]), (20_200, rl[s][1])]
        _run(root, "Pendulum-v1", "erl-re2", s, tests, 20_000, cfg, individuals=[2, 5, 1, 5])
    df = load_runs(root)
    assert set(df["variant"]) == {"erl-re2", "erl-re2/rl", "erl-re2/best-of-two"}
    rep = report.build(root, reps=50)
    t = rep.table.set_index("variant")
    assert t.loc["erl-re2", "mean"] == pytest.approx(np.mean([-150.0, -160.0]))
    assert t.loc["erl-re2/rl", "mean"] == pytest.approx(np.mean([-100.0, -200.0]))
    assert t.loc["erl-re2/best-of-two", "mean"] == pytest.approx(np.mean([-100.0, -160.0]))
    header = rep.table_md.splitlines()[0]
    assert "ERL-Re2 (champion)" in header and "ERL-Re2 (RL agent)" in header
    assert "ERL-Re2 (better of two, biased up)" in header
    row = [c.strip() for c in rep.table_md.splitlines()[2].strip("|").split("|")]
    assert row[2].startswith("**") and "**" not in row[3]  # the RL agent is best here; the biased row never bold
    assert "erl-re2/best-of-two" not in set(rep.stats.iqm["variant"])  # nor in the statistics


def _full_config(**over) -> dict:
    """A config.yaml as a run writes it: every section of every method."""
    return to_dict(run_config(env="Pendulum-v1", total_steps=20_000, **over))


def test_an_arm_pooling_runs_of_two_settings_is_named(tmp_path):
    root = tmp_path / "runs"
    # ERL-Re2 seeds 0-2 with a smaller K than seeds 3-4; seed 4 predates a field; every run
    # tests its champion and its RL agent (two series of one arm). Hosting, budget, device
    # and thread fields differ too, and so do other methods' sections: none of that counts.
    for s in range(5):
        cfg = _full_config(algo="erl-re2", seed=s, **{"erl_re2.K": 1 if s < 3 else 2})
        cfg.update(out=f"/somewhere/{s}", checkpoint_every=1000 * (s + 1), keep_checkpoints=s + 1,
                   total_steps=20_000 + 100 * s)
        cfg["resources"]["cpus_buffer"] = float(s)
        cfg["td3"].update(torch_threads=s + 1, device="cpu" if s % 2 else "cuda")
        cfg["cemrl"]["pop_size"] = 10 + s
        if s == 4:
            del cfg["erl_re2"]["frac"]
        d = _run(root, "Pendulum-v1", "erl-re2", s, [(10_000, -400.0), (10_000, -300.0 + s)], 20_000,
                 individuals=[1, 5])
        (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    for s in range(3):  # TD3 (ours): seed 2 lacks a field the others have, at the same value
        cfg = _full_config(algo="td3", seed=s)
        if s == 2:
            del cfg["td3"]["sample_chunk"]
        (_run(root, "Pendulum-v1", "td3", s, [(10_000, -200.0 - s)], 20_000) / "config.yaml").write_text(yaml.safe_dump(cfg))
    df = load_runs(root)
    assert {"erl-re2", "erl-re2/rl"} <= set(df["variant"])
    got = pooled_settings(df)
    assert got == [{"env": "Pendulum-v1", "variant": "erl-re2", "n_runs": 5, "settings": {"erl_re2.K": {"1": 3, "2": 2}}}]
    # an old run without the field that differs is not compared on it, the others are
    cfg = yaml.safe_load((root / "Pendulum-v1" / "td3-s2" / "config.yaml").read_text())
    cfg["td3"]["batch_size"] = 100
    del cfg["td3"]["tau"]
    (root / "Pendulum-v1" / "td3-s2" / "config.yaml").write_text(yaml.safe_dump(cfg))
    got = pooled_settings(load_runs(root))
    assert got[1] == {"env": "Pendulum-v1", "variant": "td3", "n_runs": 3, "settings": {"td3.batch_size": {"100": 1, "256": 2}}}
    notes = report.build(root, reps=20).notes["table"]
    said = [n for n in notes if "runs of different settings" in n]
    assert said == [
        "Pendulum-v1: ERL-Re2 (champion) pools 5 runs of different settings (erl_re2.K 1 in 3, 2 in 2) as the seeds of "
        "one arm in every table and statistic: report their folders apart to compare the settings",
        "Pendulum-v1: TD3 pools 3 runs of different settings (td3.batch_size 100 in 1, 256 in 2) as the seeds of one "
        "arm in every table and statistic: report their folders apart to compare the settings"]


def test_cli_rejects_a_bad_bootstrap_count(tmp_path, capsys):
    with pytest.raises(SystemExit):
        report.main([str(tmp_path), "--bootstrap-reps", "0"])
    assert "--bootstrap-reps must be at least 1" in capsys.readouterr().err


def test_the_few_runs_remarks_follow_the_runs_at_hand(handmade, tmp_path):
    # 3 runs per arm: the remarks on what 3 runs can show stand; 10 per arm (the 10-seed
    # study) must not read as a 3-seed report, and the band's half-width is at n = 10.
    _, rep3, _ = handmade
    md3 = report.render_markdown(rep3, report.FILES)
    assert "with 3 runs a per-task interval is the range of the runs" in md3
    assert "Read p, not whether the CI spans 0.5" in md3 and "about 75% of the time at 3 runs" in md3
    assert "at 3 seeds ± 4.30 s / √3 ≈ ± 2.48 s, wide" in md3 and "give the middle" not in md3
    rng = np.random.default_rng(0)
    for algo in ("terl", "td3"):
        for seed in range(10):
            f = float(rng.uniform(500, 3000))
            _run(tmp_path, "Hopper-v5", algo, seed, [(100_000, 10.0), (300_000, f)], 300_000)
    md10 = report.render_markdown(report.build(tmp_path, reps=200), report.FILES)
    assert "With 3 runs" not in md10 and "range of the runs" not in md10 and "wide, as few" not in md10
    assert "93% at 10" in md10  # the coverage remark stays: 10 runs still cover less than 95%
    # trim_mean(x, 0.25) of 10 drops 2 at each end; t(0.975, 9) = 2.262 (tables), / sqrt(10) = 0.715
    assert "a task's 10 runs give the middle 6" in md10
    assert "at 10 seeds ± 2.26 s / √10 ≈ ± 0.72 s)" in md10
