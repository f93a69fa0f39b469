"""terl_ray.analysis.report on real runs: every file, numbers checked independently, notes for gaps."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from terl_ray.analysis import report
from terl_ray.analysis.results import load_runs

from . import independent as ind

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALL_FILES = ["report.md", "table2.md", "table2.csv", "table2_late.csv", "fig3_learning_curves.png", "fig4_exploration_stage.png",
             "fig5_ablation.png", "table_ablation.md", "table_ablation.csv", "diagnostics.csv", "runs.csv", "results.parquet",
             "stats_iqm.csv", "stats_improvement.csv", "fig_interval_estimates.png", "fig_performance_profiles.png"]


@pytest.fixture(scope="module")
def full_report(runset, tmp_path_factory):
    """The report of the whole results folder, made through the real CLI entry point."""
    out = tmp_path_factory.mktemp("report")
    proc = subprocess.run([sys.executable, "-m", "terl_ray.report", str(runset.root), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert str(out) in proc.stdout
    return out


def independent_finals(runs: list[Path]) -> dict[tuple[str, str], tuple[float, float, int]]:
    """(env, variant) -> (mean, sample std, n) of the final test returns, from the raw files."""
    groups: dict[tuple[str, str], list[float]] = {}
    for rd in runs:
        cfg = ind.config(rd)
        groups.setdefault((cfg["env"], ind.variant(cfg)), []).append(ind.final_return(rd)[1])
    return {k: (*ind.mean_std(v), len(v)) for k, v in groups.items()}


def md_cells(md: str) -> tuple[list[str], dict[str, list[str]]]:
    lines = [l for l in md.strip().splitlines() if l.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for l in lines[2:]:
        cells = [c.strip() for c in l.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return header[1:], rows


def test_every_file_is_written(full_report):
    for name in ALL_FILES:
        p = full_report / name
        assert p.is_file() and p.stat().st_size > 0, name
    md = (full_report / "report.md").read_text()
    for png in ("fig3_learning_curves.png", "fig4_exploration_stage.png", "fig5_ablation.png"):
        assert f"]({png})" in md  # embedded
    assert "Not drawn" not in md


def test_diagnostics_has_one_row_per_terl_and_td3_run(full_report, runset):
    import pandas as pd

    diag = pd.read_csv(full_report / "diagnostics.csv")
    runs = [*runset.terl, *runset.td3, runset.exploration_only, runset.exploitation_only]
    assert sorted(diag["run_dir"]) == sorted(str(p.resolve()) for p in runs)
    td3 = diag[diag["algorithm"] == "td3"]
    assert (td3["b_changes"] == 0).all() and (td3["copies"] == 0).all() and (td3["pso_stage1"] == 0).all()
    # Exploration only never switches; every other TERL run here does.
    expl = diag[diag["run_dir"] == str(runset.exploration_only.resolve())].iloc[0]
    assert pd.isna(expl["stage2_t"]) and expl["pso_stage2"] == 0
    md = (full_report / "report.md").read_text()
    section = md.split("## What the event logs say")[1].split("### The event logs against the outcome")[0]
    assert sum(l.startswith("| ") for l in section.splitlines()) == len(runs) + 1  # + the header


def test_table2_equals_an_independent_computation(full_report, runset):
    want = independent_finals(ind.run_dirs(runset.root))
    csv = pd.read_csv(full_report / "table2.csv")
    # Table 2 compares algorithms: the ablation variants are in their own table
    assert set(zip(csv["env"], csv["variant"])) == {k for k in want if k[1] in ("terl", "td3")}
    for _, r in csv.iterrows():
        m, s, n = want[(r["env"], r["variant"])]
        assert r["mean"] == pytest.approx(m, rel=1e-9) and r["std"] == pytest.approx(s, rel=1e-9, abs=1e-9)
        assert r["n_runs"] == n == 2
    abl = pd.read_csv(full_report / "table_ablation.csv")
    # the ablation variants beside TERL, and TD3 as the reference
    assert set(abl["variant"]) == {"terl", "exploration-only", "exploitation-only", "td3"}
    for _, r in abl.iterrows():
        m, s, n = want[(r["env"], r["variant"])]
        assert r["mean"] == pytest.approx(m) and r["n_runs"] == n


def independent_late(root: Path, fraction: float) -> tuple[dict[tuple[str, str], list[float]], int]:
    """Each run's mean over its tests whose scheduled point (t rounded down to a multiple of
    test_every) lies in the last ``fraction`` of its budget, grouped by (env, variant); and the
    most tests any run's window held."""
    groups: dict[tuple[str, str], list[float]] = {}
    widest = 0
    for rd in ind.run_dirs(root):
        cfg = ind.config(rd)
        rows = ind.tests(rd)
        every = cfg["terl"]["test_every"]
        last_point = max(r["t"] for r in rows) // every * every
        window = [r["return_mean"] for r in rows if r["t"] // every * every > last_point - fraction * cfg["total_steps"]]
        widest = max(widest, len(window))
        groups.setdefault((cfg["env"], ind.variant(cfg)), []).append(sum(window) / len(window))
    return groups, widest


def test_late_table_equals_an_independent_computation(full_report, runset):
    groups, _ = independent_late(runset.root, report.LATE_FRACTION)
    csv = pd.read_csv(full_report / "table2_late.csv")
    assert set(zip(csv["env"], csv["variant"])) == {k for k in groups if k[1] in ("terl", "td3")}
    for _, r in csv.iterrows():
        m, s = ind.mean_std(groups[(r["env"], r["variant"])])
        assert r["mean"] == pytest.approx(m, rel=1e-9) and r["std"] == pytest.approx(s, rel=1e-9, abs=1e-9)
    assert "### Late-training average" in (full_report / "report.md").read_text()


@pytest.mark.parametrize("fraction", [0.5, 0.75])
def test_late_table_over_a_window_of_several_tests(runset, fraction):
    # the runs' last 10% holds one test (1,200 steps, a test every 300); wider windows hold 2
    # and 3, so that the average, not just the last test, is checked on real runs
    groups, widest = independent_late(runset.root, fraction)
    assert widest >= 2
    table = report.final_table(load_runs(runset.root), late_fraction=fraction)
    assert set(zip(table["env"], table["variant"])) == set(groups)
    for _, r in table.iterrows():
        m, s = ind.mean_std(groups[(r["env"], r["variant"])])
        assert r["mean"] == pytest.approx(m, rel=1e-9)
        assert (np.isnan(s) and np.isnan(r["std"])) or r["std"] == pytest.approx(s, rel=1e-9, abs=1e-9)


def test_late_returns_average_the_window_by_hand():
    # One run, budget 1,000, a test every 100: tests at 700, 800, 900, 1000 with returns 1, 2,
    # 4, 8. The last 10% is round(0.1 x 1000 / 100) = 1 test (8); the last 30% the last 3.
    df = pd.DataFrame({"run_dir": "r", "env": "E", "variant": "td3", "algorithm": "td3", "seed": 0,
                       "t": [1000, 700, 900, 800], "return_mean": [8.0, 1.0, 4.0, 2.0], "total_steps": 1000.0,
                       "test_every": 100.0})
    assert report.late_returns(df, 0.1)["return_mean"].tolist() == [8.0]
    assert report.late_returns(df, 0.3)["return_mean"].tolist() == [pytest.approx(14.0 / 3)]
    assert report.late_returns(df, 0.1)["t"].tolist() == [1000]  # the last test's step
    assert report.final_table(df, late_fraction=0.3)["mean"].tolist() == [pytest.approx(14.0 / 3)]
    assert report.final_table(df)["mean"].tolist() == [8.0]
    # a run without test_every (not one of ours): the window of steps, t >= 1000 - 300: all four
    assert report.late_returns(df.drop(columns="test_every"), 0.3)["return_mean"].tolist() == [3.75]


def test_late_average_takes_the_same_number_of_tests_when_tests_land_late():
    # Two runs, budget 1,000, a test every 100, the last 20% = 2 tests. Run a tests exactly on
    # the grid; run b's tests land a few steps after their points (an episode ends first). A
    # window of steps "t >= last t - 200" would hold 3 tests of a (800, 900, 1000) and 2 of b
    # (902, 1010): the count must not depend on where a test happened to land.
    a = pd.DataFrame({"run_dir": "a", "seed": 0, "t": [800, 900, 1000], "return_mean": [1.0, 2.0, 3.0]})
    b = pd.DataFrame({"run_dir": "b", "seed": 1, "t": [803, 902, 1010], "return_mean": [1.0, 2.0, 3.0]})
    df = pd.concat([a, b]).assign(env="E", variant="td3", algorithm="td3", total_steps=1000.0, test_every=100.0)
    assert report.late_window_sizes(df, 0.2).tolist() == [2, 2]
    assert report.late_returns(df, 0.2)["return_mean"].tolist() == [2.5, 2.5]


def test_a_test_that_stands_for_several_points_counts_once():
    # An ERL-family run tests once per generation: its test at 83,214 stands for 70k, 75k and
    # 80k, the one at 100,523 for 85k-100k. The last 10% of 100,000 steps is the points past
    # 90k: only the last test, where "the last round(0.1 x 100k / 5k) = 2 tests" would reach
    # back to 70k.
    df = pd.DataFrame({"run_dir": "r", "env": "E", "variant": "erl", "algorithm": "erl", "seed": 0,
                       "t": [40_117, 61_530, 83_214, 100_523], "return_mean": [1.0, 2.0, 4.0, 8.0],
                       "total_steps": 100_000.0, "test_every": 5_000.0})
    assert report.late_window_sizes(df).tolist() == [1]
    assert report.late_returns(df)["return_mean"].tolist() == [8.0]
    assert report.late_returns(df, 0.3)["return_mean"].tolist() == [6.0]  # points past 70k: 83,214 (80k) and the last


def test_early_returns_average_the_first_window_by_hand():
    # One run, budget 1,000, a test every 100, tests landing a few steps after their points
    # (103 -> 100, 205 -> 200, ...). The first 25% is the points up to 250: 100 and 200, so
    # the tests at 103 and 205 (returns 1 and 3); the first 30% adds 302 (point 300).
    df = pd.DataFrame({"run_dir": "r", "env": "E", "variant": "td3", "algorithm": "td3", "seed": 0,
                       "t": [1004, 302, 103, 205, 498], "return_mean": [50.0, 8.0, 1.0, 3.0, 20.0],
                       "total_steps": 1000.0, "test_every": 100.0})
    assert report.early_count(df, 0.25) == 2 and report.early_count(df, 0.3) == 3
    assert report.early_returns(df, 0.25)["return_mean"].tolist() == [2.0]
    assert report.early_returns(df, 0.3)["return_mean"].tolist() == [4.0]
    assert report.early_returns(df, 0.25)["t"].tolist() == [1004]  # the row is the run's, at its last test
    assert report.run_scores(df, early_fraction=0.25)["score"].tolist() == [2.0]
    assert report.run_scores(df)["score"].tolist() == [50.0]  # the final return is untouched
    # without test_every: the tests with t <= 250 (103 and 205), the same two here
    assert report.early_returns(df.drop(columns="test_every"), 0.25)["return_mean"].tolist() == [2.0]
    # a window before the first test: the first test alone, not none
    assert report.early_returns(df, 0.05)["return_mean"].tolist() == [1.0]
    with pytest.raises(ValueError, match="not both"):
        report.run_scores(df, late_fraction=0.1, early_fraction=0.25)
    # a non-finite test inside the window makes the early average NaN (the run is then left out
    # of the statistics with a note, as for the other two); one outside it does not
    inside, outside = df.copy(), df.copy()
    inside.loc[inside["t"] == 205, "return_mean"] = np.nan
    outside.loc[outside["t"] == 498, "return_mean"] = np.nan
    assert np.isnan(report.early_returns(inside, 0.25)["return_mean"].iloc[0])
    assert report.early_returns(outside, 0.25)["return_mean"].tolist() == [2.0]


def test_a_non_finite_test_in_the_late_window_makes_the_late_average_nan():
    # as it makes the final return NaN: both statistics then leave the run out with a note
    df = pd.DataFrame({"run_dir": "r", "env": "E", "variant": "td3", "algorithm": "td3", "seed": 0,
                       "t": [700, 800, 900, 1000], "return_mean": [1.0, 2.0, 3.0, np.nan], "total_steps": 1000.0,
                       "test_every": 100.0})
    assert np.isnan(report.late_returns(df, 0.3)["return_mean"].iloc[0])
    late = report.run_scores(df, 0.3)
    assert not np.isfinite(late["score"]).any()


def test_markdown_table_numbers_and_bold(full_report, runset):
    want = independent_finals(ind.run_dirs(runset.root))
    header, rows = md_cells((full_report / "table2.md").read_text())
    assert header == ["TERL", "TD3"]
    names = {"TERL": "terl", "TD3": "td3"}
    for env, cells in rows.items():
        nums = {}
        for h, c in zip(header, cells):
            m, s, n = want[(env, names[h])]
            got = [float(x) for x in re.findall(r"-?\d+\.\d", c)]
            assert got[0] == pytest.approx(m, abs=0.051) and got[1] == pytest.approx(s, abs=0.051)
            nums[h] = (m, c.startswith("**") and c.endswith("**"))
        best = max(nums, key=lambda h: nums[h][0])
        assert [h for h in nums if nums[h][1]] == [best]  # exactly the best one is bold


def test_single_seed_cells_say_so():
    df = pd.DataFrame({"env": ["E-v0", "E-v0"], "variant": ["terl", "td3"], "mean": [1.0, 2.0], "std": [0.0, 0.5],
                       "n_runs": [1, 3]})
    _, rows = md_cells(report.markdown_table(df))
    assert rows["E-v0"] == ["1.0 (1 seed)", "**2.0 ± 0.5**"]


def test_an_rl_agent_tested_beside_the_champion_is_never_bold():
    # ERL's / PDERL's RL agent is recorded beside the champion, never the method's score: a
    # better mean than every method's must not take the bold (nor ERL-Re2's better of two).
    df = pd.DataFrame({"env": ["E-v0"] * 5, "variant": ["terl", "erl", "erl/rl", "pderl/rl", "erl-re2/best-of-two"],
                       "mean": [1.0, -5.0, 9.0, 8.0, 7.0], "std": [0.5] * 5, "n_runs": [3] * 5})
    _, rows = md_cells(report.markdown_table(df))
    bold = [c for c in rows["E-v0"] if c.startswith("**")]
    assert bold == ["**1.0 ± 0.5**"]
    assert report.is_recorded_only("erl/rl") and report.is_recorded_only("pderl/rl")
    assert not report.is_recorded_only("erl-re2/rl")  # ERL-Re2 deploys either: its RL agent is a method row


def test_pngs_are_valid_images_of_a_sensible_size(full_report):
    import matplotlib.image as mpimg

    for name in ("fig3_learning_curves.png", "fig4_exploration_stage.png", "fig5_ablation.png"):
        p = full_report / name
        assert p.read_bytes()[:8] == PNG_MAGIC, name
        img = mpimg.imread(p)
        h, w = img.shape[:2]
        assert 600 <= w <= 3000 and 400 <= h <= 2500, (name, w, h)
        assert float(np.std(img[..., :3])) > 0.01, f"{name} is blank"


def test_learning_curves_are_means_over_seeds_on_a_common_grid(runset):
    df = load_runs(runset.root)
    curves = report.learning_curves(df)
    for (env, var), c in curves.groupby(["env", "variant"]):
        runs = [rd for rd in ind.run_dirs(runset.root) if ind.variant(ind.config(rd)) == var]
        series = []
        for rd in runs:
            rows = sorted(ind.tests(rd), key=lambda r: r["t"])
            series.append(([r["t"] for r in rows], [r["return_mean"] for r in rows]))
        lo, hi = max(s[0][0] for s in series), min(s[0][-1] for s in series)
        assert c["t"].min() >= lo and c["t"].max() <= hi  # never extrapolated
        assert set(c["t"]) == {t for s in series for t in s[0] if lo <= t <= hi}
        for _, r in c.iterrows():
            ys = [ind.interp(r["t"], xs, vs) for xs, vs in series]
            m, s = ind.mean_std(ys)
            assert r["mean"] == pytest.approx(m) and r["std"] == pytest.approx(s, abs=1e-9, nan_ok=True)
            assert r["n_runs"] == len(runs)


def test_interpolation_of_runs_tested_at_different_steps(runset, tmp_path):
    """Two real curves, one shifted by 150 steps: the mean is taken on the union grid."""
    df = load_runs(*runset.td3)
    a, b = [g.sort_values("t") for _, g in df.groupby("run_dir")]
    b = b.assign(t=b["t"] + 150)
    both = pd.concat([a, b])
    c = report.learning_curves(both)
    xa, ya = a["t"].tolist(), a["return_mean"].tolist()
    xb, yb = b["t"].tolist(), b["return_mean"].tolist()
    grid = sorted(t for t in set(xa) | set(xb) if max(xa[0], xb[0]) <= t <= min(xa[-1], xb[-1]))
    assert c["t"].tolist() == grid
    for t, m in zip(c["t"], c["mean"]):
        assert m == pytest.approx((ind.interp(t, xa, ya) + ind.interp(t, xb, yb)) / 2)


def test_exploration_stage_data(runset):
    df = load_runs(runset.root)
    data, notes = report.exploration_stage_curves(df)
    assert set(data["variant"]) == {"terl", "td3"}
    horizon = max(ind.stage2_t(rd) for rd in runset.terl)
    assert (data["horizon"] == horizon).all()
    for rd in runset.terl:
        got = data[data["run_dir"] == str(rd.resolve())]["t"].tolist()
        # exploration stage only: the tests taken in stage 1 (the last one runs at the end
        # of the last exploration iteration, at t = the stage-2 start)
        want = [r["t"] for r in ind.tests(rd) if r["stage"] == 1]
        assert got == want and all(t <= ind.stage2_t(rd) for t in want) and want
    for rd in runset.td3:
        got = data[data["run_dir"] == str(rd.resolve())]["t"].tolist()
        assert got == [r["t"] for r in ind.tests(rd) if r["t"] <= horizon]
    # the ablation runs are not TERL's default variant: not in Figure 4
    assert str(runset.exploration_only.resolve()) not in set(data["run_dir"])


def test_missing_baselines_and_ablations_give_notes_not_crashes(runset, tmp_path):
    out = tmp_path / "terl_only"
    written = report.make_report(runset.terl, out)
    assert "fig4" not in written and "fig5" not in written and "fig3" in written
    md = (out / "report.md").read_text()
    assert "no baseline runs" in md
    assert "no TD3 runs" in md
    assert "no ablation runs" in md
    assert md.count("Not drawn") == 2
    assert not (out / "fig4_exploration_stage.png").exists()
    header, _ = md_cells((out / "table2.md").read_text())
    assert header == ["TERL"]


def test_single_seed_note(runset, tmp_path):
    out = tmp_path / "one"
    report.make_report([runset.cli_run], out)
    md = (out / "report.md").read_text()
    assert "single seed" in md and "(1 seed)" in (out / "table2.md").read_text()


def test_baselines_only(runset, tmp_path):
    out = tmp_path / "td3"
    report.make_report(runset.td3, out)
    md = (out / "report.md").read_text()
    assert "no TERL runs" in md
    assert (out / "fig3_learning_curves.png").is_file()


def test_rewriting_a_report_drops_stale_figures(runset, tmp_path):
    out = tmp_path / "r"
    report.make_report([runset.root], out)
    assert (out / "fig5_ablation.png").is_file()
    report.make_report(runset.terl, out)
    assert not (out / "fig5_ablation.png").exists() and not (out / "table_ablation.csv").exists()


def test_cli_errors(tmp_path, capsys):
    assert report.main([str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert report.main([str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no runs under" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_ablations_alone(runset, tmp_path):
    """Only the two single-stage variants: Figure 5 compares them and says TERL is missing;
    Table 2 (which compares algorithms) has no rows."""
    out = tmp_path / "abl"
    written = report.make_report([runset.exp], out)
    md = (out / "report.md").read_text()
    fig5_section = md.split("## Figure 5")[1].split("## Files")[0]
    assert "fig5" in written and "no TERL runs" in fig5_section
    assert "fig4" not in written and "no environment has both TERL and TD3 runs" in md
    assert pd.read_csv(out / "table2.csv").empty and "Table 2 is empty" in md
    # a single ablation variant alone: nothing to compare it with
    out1 = tmp_path / "abl1"
    written = report.make_report([runset.exploration_only], out1)
    assert "fig5" not in written and "ablation runs were found" in (out1 / "report.md").read_text()


def _synthetic_run(root: Path, algo: str, seed: int, last_t: int) -> None:
    """A run folder of tests only (an RLlib-style layout: no event log needed)."""
    import yaml

    d = root / f"{algo}-s{seed}"
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump({"env": "Pendulum-v1", "algo": algo, "seed": seed,
                                                   "total_steps": 20_000}))
    ts = [5_000, 10_000, 15_000, last_t]
    rows = "".join(f"{t},1,0,{-1000.0 + t / 100},1.0,{t / 100}\n" for t in ts)
    (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n" + rows)


@pytest.mark.parametrize("ppo_end, noted", [(20_150, False), (22_000, True)])
def test_budget_note_only_when_the_last_steps_are_materially_apart(tmp_path, ppo_end, noted):
    # A run stops with the episode that reaches its budget: TD3 at 20,050 and PPO at 20,150
    # had the same budget (0.5% apart); PPO at 22,000 had 10% more steps than TD3.
    root = tmp_path / "runs"
    _synthetic_run(root, "td3", 0, 20_050)
    _synthetic_run(root, "ppo", 0, ppo_end)
    report.make_report([root], tmp_path / "out")
    md = (tmp_path / "out" / "report.md").read_text()
    assert ("end at different budgets" in md) is noted
    if noted:
        assert "(20,050, 22,000 steps)" in md


@pytest.mark.parametrize("s1_end, noted", [(20_150, False), (22_000, True)])
def test_within_an_arm_the_end_note_only_when_materially_apart(tmp_path, s1_end, noted):
    # Two seeds of one algorithm: 20,050 and 20,150 end with the episode that reached the
    # same budget (no note); 22,000 is 10% past the other seed's end (noted).
    root = tmp_path / "runs"
    _synthetic_run(root, "td3", 0, 20_050)
    _synthetic_run(root, "td3", 1, s1_end)
    report.make_report([root], tmp_path / "out")
    md = (tmp_path / "out" / "report.md").read_text()
    assert ("end at different steps" in md) is noted


def test_own_best_runs_join_figure5_and_its_table_not_table2(tmp_path):
    """TERL with terl.copy_rule own_best is an ablation: beside TERL and the single-stage
    variants in Figure 5's table, never a row of Table 2; its absence is not a note."""
    import yaml

    def run(name, seed, terl, shift):
        d = tmp_path / "runs" / f"{name}-s{seed}"
        d.mkdir(parents=True)
        (d / "config.yaml").write_text(yaml.safe_dump({"env": "Pendulum-v1", "algo": "terl", "seed": seed,
                                                       "total_steps": 20_000, "terl": terl}))
        rows = "".join(f"{t},1,0,{-1000.0 + t / 100 + shift + seed},1.0,{t / 100}\n" for t in (5_000, 10_000, 20_000))
        (d / "tests.csv").write_text("t,stage,individual,return_mean,return_std,wall_time\n" + rows)

    for seed in (0, 1):
        run("terl", seed, {}, 0.0)
        run("own", seed, {"copy_rule": "own_best"}, -50.0)
        run("explore", seed, {"ratio": 1.0}, -100.0)
    out = tmp_path / "rep"
    written = report.make_report([tmp_path / "runs"], out, reps=200)
    abl = pd.read_csv(out / "table_ablation.csv")
    assert set(abl["variant"]) == {"terl", "own-best", "exploration-only"}
    row = abl.set_index("variant").loc["own-best"]
    # final returns -1000 + 200 - 50 + seed for seeds 0 and 1: mean -849.5, sample std sqrt(0.5)
    assert (row["mean"], row["std"], row["n_runs"]) == (pytest.approx(-849.5), pytest.approx(0.5 ** 0.5), 2)
    assert set(pd.read_csv(out / "table2.csv")["variant"]) == {"terl"}
    assert "fig5" in written
    md = (out / "report.md").read_text()
    assert "no exploitation only runs" in md and "no TERL (copy rule own_best) runs" not in md
