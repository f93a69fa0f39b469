"""``python -m terl_ray.report RUNS... --out DIR``: the paper's table and figures from runs.

RUNS are run folders or experiment folders (any mix; see :mod:`terl_ray.analysis.results`). The
report folder gets:

    table2.md, table2.csv      Table 2: mean ± sample std (n - 1) over seeds of the final
                               test return, environment × algorithm (best mean per row in
                               bold; a run that ended short of its budget, or past it, marked)
    table2_late.csv            the same with each run's mean test return over the last 10%
                               of its budget, a fixed count of its last tests (also in report.md)
    stats_iqm.csv              IQM of the final and of the late-average return per task and
                               over the normalised tasks, with 95% stratified-bootstrap CIs
                               (rliable; analysis.stats)
    stats_improvement.csv      P(TERL > X) for every other algorithm, with its CI
    stats_power.csv            seeds per arm to detect the paper's 1M-step margin
    fig_interval_estimates.png the IQMs and their CIs
    fig_performance_profiles.png  fraction of runs above each score, with CI bands
    fig3_learning_curves.png   Figure 3: test return vs environment steps, mean over seeds
                               with its 95% Student-t CI band, one colour per algorithm, and
                               the published TD3 at the budget where one is on record
    fig4_exploration_stage.png Figure 4: TERL's best individual during the exploration stage
                               (one line per seed) against TD3 over as many steps
    fig5_ablation.png          Figure 5: TERL vs exploration-only vs exploitation-only (and own-best),
                               TD3 beside them where it ran on the same tasks
    table_ablation.md/.csv     the final returns of the Figure 5 variants
    stats_ablation_iqm.csv     IQMs [95% CI] of TERL, the variants and TD3 on the ablation tasks
    stats_ablation_improvement.csv  P(TERL > variant) with its CI; these two ablation CSVs
                               also hold the early-training average (each run's tests over
                               the first 25% of its budget; ``statistic`` "early")
    diagnostics.csv            TERL/TD3 runs' event logs in numbers: stage switch, PSO, copies
                               into b, changes of b, updates, b's share of stage 2
                               (analysis.diagnostics)
    diagnostics_outcome.csv    Spearman's rho of each of those counts with TERL's final return,
                               per task and pooled, with permutation p-values (Holm-adjusted
                               when pooled); diagnostics_copies.csv: TERL
                               runs with and without stage-2 copies into b
    runs.csv                   one row per run folder found
    results.parquet            the tidy frame of every test (results.load_runs)
    report.md                  all of it, with notes on what is missing

A figure that cannot be drawn from the runs given (no TD3 runs for Figure 4, no ablation
variants for Figure 5, ...) is left out, and report.md says why. No Ray here.

Conventions (written into report.md too):
- the final return of a run is its last test (largest t);
- "std" is the sample standard deviation over runs (ddof = 1), and every table says so
  with its n; one seed gives no spread: such cells say "(1 seed)";
- a run whose last test came before its budget x (1 - BUDGET_TOLERANCE) is marked † in
  every table, one whose last test came after budget x (1 + BUDGET_TOLERANCE) ‡;
- ERL-Re2 tests its champion and its RL agent: they are two rows, and the better of the
  two (what its authors report) a third, labelled as biased upward and left out of the
  statistics (results.split_actors);
- learning curves: each run is linearly interpolated onto a common grid of t, the union
  of the group's test steps between the latest first test and the earliest last test
  of its runs (no extrapolation), then averaged.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from terl_ray.analysis.diagnostics import COLUMNS as DIAG_COLUMNS
from terl_ray.analysis.diagnostics import OUTCOME_COLUMNS, SPLIT_COLUMNS, copy_split_table, diagnostics_table
from terl_ray.analysis.diagnostics import markdown as diagnostics_markdown
from terl_ray.analysis.diagnostics import outcome_runs, outcome_markdown, outcome_table
from terl_ray.analysis import stats
from terl_ray.analysis.results import ABLATIONS, BUDGET_TOLERANCE, STAGE_ABLATIONS, NoRunsError, RepeatedRunError, RunFolderError, final_returns, is_run_dir, list_runs, load_runs, pooled_settings, read_run_events, refuse_repeated_runs, to_parquet

#: The paper's task order (Table 2); other environments follow alphabetically.
PAPER_ENV_ORDER = ["HalfCheetah", "Swimmer", "Reacher", "Hopper", "Ant", "Walker2d",
                   "BipedalWalker", "LunarLander", "LunarLanderContinuous", "Pendulum"]

#: Table 2 of the paper (1M steps, 5 seeds, MuJoCo v2): (mean, std) of every column, as
#: printed there (its LunarLander row is the continuous task).
PAPER_TABLE2 = {
    "HalfCheetah": {"terl": (12632, 400), "erl": (8697, 108), "pderl": (10622, 221), "erl-re2": (9991, 2089),
                    "td3": (11880, 1327), "ppo": (2660, 1251)},
    "Swimmer": {"terl": (366, 2), "erl": (358, 4), "pderl": (347, 13), "erl-re2": (314, 88), "td3": (354, 19),
                "ppo": (246, 99)},
    "Reacher": {"terl": (-3.7, 0.4), "erl": (-4.3, 0.3), "pderl": (-4.6, 0.3), "erl-re2": (-7.3, 1.3),
                "td3": (-3.7, 0.5), "ppo": (-7.0, 1.1)},
    "Hopper": {"terl": (3736, 24), "erl": (1850, 608), "pderl": (3546, 97), "erl-re2": (3044, 130),
               "td3": (2900, 650), "ppo": (1656, 278)},
    "Ant": {"terl": (6611, 291), "erl": (4996, 1991), "pderl": (6116, 1075), "erl-re2": (7210, 93),
            "td3": (6552, 419), "ppo": (2872, 295)},
    "Walker2d": {"terl": (6149, 219), "erl": (1666, 835), "pderl": (5425, 696), "erl-re2": (5807, 582),
                 "td3": (5386, 227), "ppo": (2822, 646)},
    "BipedalWalker": {"terl": (311, 8), "erl": (-25, 31), "pderl": (54, 107), "erl-re2": (304, 11),
                      "td3": (304, 9), "ppo": (237, 15)},
    "LunarLanderContinuous": {"terl": (277, 5), "erl": (194, 34), "pderl": (248, 17), "erl-re2": (283, 4),
                              "td3": (273, 7), "ppo": (188, 24)},
    "Pendulum": {"terl": (-148, 18), "erl": (-581, 178), "pderl": (-564, 103), "erl-re2": (-201, 40),
                 "td3": (-153, 24), "ppo": (-937, 156)},
}

#: The columns of the paper's Table 2, in its order (ERL and PDERL ran on DDPG there; ours
#: run on TD3, see docs/erl-family.md).
PAPER_COLUMNS = ("terl", "erl", "pderl", "erl-re2", "td3", "ppo")


#: The evolutionary baselines, in the order of the paper's Table 2 (ERL, PDERL, ERL-Re2),
#: then CEM-RL (compared in the paper's related work, not in its table).
EVOLUTIONARY = ("erl", "pderl", "erl-re2", "cemrl")

#: Fixed colours so one algorithm has one colour in every figure.
_COLOURS = {
    "terl": "tab:red",
    "td3": "tab:blue",
    "ppo": "tab:green",
    "sac": "tab:purple",
    "exploration-only": "tab:orange",
    "exploitation-only": "tab:cyan",
    "own-best": "tab:olive",
    "erl": "sienna",
    "pderl": "darkgoldenrod",
    "erl-re2": "darkslategrey",
    "cemrl": "darkviolet",
}
_SPARE = ["tab:brown", "tab:pink", "tab:gray", "gold", "navy", "teal", "maroon"]

#: Display names.
_LABELS = {"terl": "TERL", "td3": "TD3", "ppo": "PPO", "sac": "SAC", "erl": "ERL (TD3)", "cemrl": "CEM-RL",
           "pderl": "PDERL (TD3)", "erl-re2": "ERL-Re2 (champion)",
           "exploration-only": "exploration only", "exploitation-only": "exploitation only",
           "own-best": "TERL (copy rule own_best)"}

#: Display names of an algorithm's second series (variant '<algorithm>/<actor>').
_ACTOR_LABELS = {"rl": "RL agent", "best-of-two": "better of two, biased up", "champion": "champion",
                 "mu": "mean actor"}
_BASE_LABELS = {"erl-re2": "ERL-Re2"}

FILES = {
    "table_md": "table2.md",
    "paper_md": "table2_paper_layout.md",
    "table_csv": "table2.csv",
    "late_csv": "table2_late.csv",
    "fig3": "fig3_learning_curves.png",
    "fig4": "fig4_exploration_stage.png",
    "fig5": "fig5_ablation.png",
    "ablation_md": "table_ablation.md",
    "ablation_csv": "table_ablation.csv",
    "iqm_csv": "stats_iqm.csv",
    "poi_csv": "stats_improvement.csv",
    "power_csv": "stats_power.csv",
    "fig_intervals": "fig_interval_estimates.png",
    "fig_profiles": "fig_performance_profiles.png",
    "diagnostics_csv": "diagnostics.csv",
    "outcome_csv": "diagnostics_outcome.csv",
    "copies_csv": "diagnostics_copies.csv",
    "abl_iqm_csv": "stats_ablation_iqm.csv",
    "abl_poi_csv": "stats_ablation_improvement.csv",
    "runs_csv": "runs.csv",
    "parquet": "results.parquet",
    "report": "report.md",
}


# --------------------------------------------------------------------------- ordering


def env_base(env: str) -> str:
    """'Hopper-v5' -> 'Hopper'."""
    return env.split("-v")[0] if "-v" in env else env


def env_order(envs: Sequence[str]) -> list[str]:
    envs = sorted(set(envs))

    def key(e: str) -> tuple:
        b = env_base(e)
        return (PAPER_ENV_ORDER.index(b), e) if b in PAPER_ENV_ORDER else (len(PAPER_ENV_ORDER), e)

    return sorted(envs, key=key)


def variant_order(variants: Sequence[str]) -> list[str]:
    """TERL first, then its other ratios, the ablations, the evolutionary baselines in the
    paper's Table 2 order (ERL, PDERL, ERL-Re2; then CEM-RL, not in the paper), TD3, PPO,
    SAC, anything else."""
    first = ["terl"]
    fixed_after = list(ABLATIONS) + list(EVOLUTIONARY) + ["td3", "ppo", "sac"]
    every = sorted(set(variants))
    vs = [v for v in every if "/" not in v]
    ratios = sorted((v for v in vs if v.startswith("ratio=")), key=lambda v: float(v.split("=", 1)[1]))
    rest = [v for v in vs if v not in first + fixed_after and v not in ratios]
    order = [v for v in first if v in vs] + ratios + [v for v in fixed_after if v in vs] + rest
    # an algorithm's other series ('erl-re2/rl', 'erl-re2/best-of-two') follow it, the biased
    # better-of-two last
    subs = sorted((v for v in every if "/" in v), key=lambda v: (v.endswith("/best-of-two"), v))
    out = []
    for v in order:
        out.append(v)
        out += [w for w in subs if w.split("/", 1)[0] == v]
    return out + [w for w in subs if w not in out]


def label(variant: str) -> str:
    if "/" in variant:
        algo, actor = variant.split("/", 1)
        return f"{_BASE_LABELS.get(algo, _LABELS.get(algo, algo.upper()))} ({_ACTOR_LABELS.get(actor, actor)})"
    return _LABELS.get(variant, f"TERL ({variant})" if variant.startswith("ratio=") else variant.upper())


def is_recorded_only(variant: str) -> bool:
    """ERL's / PDERL's RL agent: tested beside the champion and shown, but never the
    method's score (they deploy the champion), so never in bold."""
    return variant in ("erl/rl", "pderl/rl")


def is_biased(variant: str) -> bool:
    """The better of two actors at each test (ERL-Re2's reported number): shown, labelled,
    never used in the statistics or the figures."""
    return variant.endswith("/best-of-two")


def colours(variants: Sequence[str]) -> dict[str, str]:
    out, spare = {}, iter(_SPARE)
    for v in variant_order(variants):
        out[v] = _COLOURS.get(v) or next(spare, "black")
    return out


# --------------------------------------------------------------------------- tables



#: The late-training table averages each run's tests over this last fraction of its budget.
LATE_FRACTION = 0.1


def late_count(g: pd.DataFrame, fraction: float = LATE_FRACTION) -> int:
    """How many of one run's last tests its late-training average takes: the tests whose
    scheduled point (t rounded down to a multiple of ``test_every``) lies in the last
    ``fraction`` of the steps up to its last test's point, at least 1 (6 at 300,000 steps with
    a test every 5,000). Not a window of raw steps: a test lands some steps after its point
    (an episode ends first), so "t >= last t - fraction x budget" held 6 tests in one run and 7
    in another; and not a fixed count either: a test of the ERL family, one per generation,
    can stand for several points (its event's ``due_t``), so its last k tests can reach far
    back. A run without ``test_every`` (not a run of this project) falls back to the window
    of raw steps, the only reading its tests allow."""
    t, point, budget = _test_points(g)
    if point is not None:
        return max(1, int(np.sum(point > point.max() - fraction * budget + 1e-9)))
    return max(1, int(np.sum(t >= t.max() - fraction * budget)))


def _test_points(g: pd.DataFrame) -> tuple[np.ndarray, np.ndarray | None, float]:
    """One run's test steps t, their scheduled points (t rounded down to a multiple of
    ``test_every``; None for a run without it) and its budget (its last t without one)."""
    t = g["t"].to_numpy(float)
    budget = float(g["total_steps"].iloc[0]) if pd.notna(g["total_steps"].iloc[0]) else float(t.max())
    every = float(g["test_every"].iloc[0]) if "test_every" in g and pd.notna(g["test_every"].iloc[0]) else np.nan
    point = np.floor(t / every) * every if np.isfinite(every) and every > 0 else None
    return t, point, budget


#: The early-training average (the ablation section's third statistic) takes each run's tests
#: over this first fraction of its budget: TERL's exploration stage at the paper's ratio of
#: 0.25, where TERL and exploitation-only differ in what they train (five learners or one).
EARLY_FRACTION = 0.25


def early_count(g: pd.DataFrame, fraction: float = EARLY_FRACTION) -> int:
    """How many of one run's first tests (by t) its early-training average takes: those whose
    scheduled point (t rounded down to a multiple of ``test_every``, as in :func:`late_count`)
    is at most ``fraction`` of its budget, at least 1 (15 at 300,000 steps with a test every
    5,000 and a fraction of 0.25: the points 5,000 to 75,000). Without ``test_every``, the
    tests with t at most that many steps. A test that ran late for its point (one parallel
    iteration can cross several points) counts at the point it ran at, as in
    :func:`late_count`: it shows the policy after those steps."""
    t, point, budget = _test_points(g)
    return max(1, int(np.sum((t if point is None else point) <= fraction * budget + 1e-9)))


def _window_returns(df: pd.DataFrame, window: Callable[[pd.DataFrame], pd.DataFrame]) -> pd.DataFrame:
    """One row per run and variant, its last test's row, with ``return_mean`` replaced by the
    mean of ``window(g)`` (g: the run's tests sorted by t); NaN if any of those is NaN."""
    if df.empty:
        return df.copy()
    rows = []
    for _, g in df.sort_values(["run_dir", "variant", "t"], kind="stable").groupby(["run_dir", "variant"], sort=False):
        last = g.iloc[-1].copy()
        last["return_mean"] = float(window(g)["return_mean"].mean(skipna=False))
        rows.append(last)
    out = pd.DataFrame(rows)
    return out.sort_values(["env", "variant", "seed", "run_dir"], kind="stable").reset_index(drop=True)


def early_returns(df: pd.DataFrame, fraction: float = EARLY_FRACTION) -> pd.DataFrame:
    """One row per run like :func:`late_returns` (its last test's t and columns), but
    ``return_mean`` is the mean of its first :func:`early_count` tests: how far a run got
    early, the paper's claim that exploitation-only "learns faster" at first (Figure 5). NaN
    if any of those tests is NaN."""
    return _window_returns(df, lambda g: g.head(early_count(g, fraction)))


def late_returns(df: pd.DataFrame, fraction: float = LATE_FRACTION) -> pd.DataFrame:
    """One row per run like :func:`final_returns` (its last test's t), but ``return_mean`` is
    the mean of its last :func:`late_count` tests (those of the last ``fraction`` of its
    budget): a final return less at the mercy of one test (Hopper's tests swing by thousands
    from one to the next). NaN if any of those tests is NaN, as the final return would be."""
    return _window_returns(df, lambda g: g.tail(late_count(g, fraction)))


def end_status(last_t: float, budget: float) -> str:
    """'short' if a run's last test came before ``budget`` x (1 - BUDGET_TOLERANCE), 'over'
    if after ``budget`` x (1 + BUDGET_TOLERANCE), '' otherwise (or without a budget)."""
    if budget is None or not np.isfinite(budget) or budget <= 0:
        return ""
    if last_t < budget * (1 - BUDGET_TOLERANCE):
        return "short"
    if last_t > budget * (1 + BUDGET_TOLERANCE):
        return "over"
    return ""


#: How a table marks a cell with runs that ended short of their budget, or past it.
MARKS = {"short": "†", "over": "‡"}


def run_scores(df: pd.DataFrame, late_fraction: float | None = None,
               early_fraction: float | None = None) -> pd.DataFrame:
    """One row per run and variant: its final return (or, with ``late_fraction``, its
    late-training average; with ``early_fraction``, its early-training average) as ``score``,
    with ``end`` (:func:`end_status`, of the run's last test) and ``short``."""
    if late_fraction is not None and early_fraction is not None:
        raise ValueError("run_scores: give late_fraction or early_fraction, not both")
    fin = (early_returns(df, early_fraction) if early_fraction is not None else
           final_returns(df) if late_fraction is None else late_returns(df, late_fraction))
    if fin.empty:
        return fin.assign(score=[], end=[], short=[])
    ends = [end_status(float(t), float(b)) for t, b in zip(fin["t"], fin["total_steps"])]
    return fin.assign(score=fin["return_mean"].astype(float), end=ends, short=[e == "short" for e in ends])


def late_window_sizes(df: pd.DataFrame, fraction: float = LATE_FRACTION) -> pd.Series:
    """How many tests each run's late-training average holds (:func:`late_returns`)."""
    if df.empty:
        return pd.Series(dtype=int)
    return pd.Series([min(late_count(g, fraction), len(g)) for _, g in df.groupby(["run_dir", "variant"], sort=False)],
                     dtype=int)


def final_table(df: pd.DataFrame, variants: Sequence[str] | None = None,
                late_fraction: float | None = None) -> pd.DataFrame:
    """Long table of final returns: env, variant, mean, std (sample std, ddof 1; NaN for one
    run), n_runs, seeds, final_t, and the runs that ended short of their budget or past it.

    With ``late_fraction``, each run counts with :func:`late_returns` (the mean of its tests
    over that last fraction of its budget) instead of its last test."""
    fin = run_scores(df, late_fraction)
    if variants is not None:
        fin = fin[fin["variant"].isin(list(variants))]
    rows = []
    for (env, var), g in fin.groupby(["env", "variant"], sort=False):
        vals = g["return_mean"].to_numpy(float)
        rows.append({
            "env": env,
            "variant": var,
            "algorithm": g["algorithm"].iloc[0],
            "mean": float(np.mean(vals)),
            "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else float("nan"),
            "n_runs": int(len(vals)),
            "seeds": " ".join(str(s) for s in sorted(g["seed"].dropna().astype(int).unique())),
            "final_t_min": int(g["t"].min()),
            "final_t_max": int(g["t"].max()),
            "budget": int(g["total_steps"].max()) if g["total_steps"].notna().any() else -1,
            "short_runs": int((g["end"] == "short").sum()),
            "over_runs": int((g["end"] == "over").sum()),
        })
    cols = ["env", "variant", "algorithm", "mean", "std", "n_runs", "seeds", "final_t_min", "final_t_max",
            "budget", "short_runs", "over_runs"]
    out = pd.DataFrame(rows, columns=cols)
    if out.empty:
        return out
    eo, vo = env_order(out["env"]), variant_order(out["variant"])
    out["_e"] = out["env"].map(eo.index)
    out["_v"] = out["variant"].map(vo.index)
    return out.sort_values(["_e", "_v"]).drop(columns=["_e", "_v"]).reset_index(drop=True)


def _fmt(x: float) -> str:
    return f"{x:.1f}"


def n_phrase(table: pd.DataFrame) -> str:
    """'n = 3' when every cell has 3 runs, else 'n = 2-3 runs per cell (given in the cell
    where it differs from 3)'."""
    ns = sorted(set(int(n) for n in table["n_runs"])) if not table.empty else []
    if not ns:
        return "n = 0"
    if len(ns) == 1:
        return f"n = {ns[0]}"
    return f"n = {ns[0]}-{ns[-1]} runs per cell (given in the cell where it is not {_modal_n(table)})"


def _modal_n(table: pd.DataFrame) -> int:
    return int(table["n_runs"].astype(int).mode().max())


def caption(table: pd.DataFrame, what: str = "final test return") -> str:
    """The line that names the table's statistic: 'Mean ± sample std (n − 1), n = 3, ...'."""
    return (f"Mean ± sample std (n − 1), {n_phrase(table)}, over seeds of each run's {what}; "
            "best mean per row in **bold**.")


def mark(r) -> str:
    """† / ‡ after a cell with runs that ended short of their budget / past it."""
    return "".join(MARKS[k] for k, c in (("short", "short_runs"), ("over", "over_runs"))
                   if int(r.get(c, 0) or 0) > 0)


def marks_legend(table: pd.DataFrame) -> str:
    """The footnote for the marks a table uses ('' if none)."""
    out = []
    if "short_runs" in table and (table["short_runs"] > 0).any():
        out.append(f"† a run in this cell ended short of its budget (last test before "
                   f"{1 - BUDGET_TOLERANCE:.0%} of it): not comparable with the full-budget cells")
    if "over_runs" in table and (table["over_runs"] > 0).any():
        out.append(f"‡ a run in this cell ran past its budget by more than {BUDGET_TOLERANCE:.0%} "
                   "(a generation method stops at a generation's end): it had more steps than the others")
    return "".join(f"{x}.\n" if i == len(out) - 1 else f"{x};\n" for i, x in enumerate(out))


def cell(r, modal_n: int | None = None) -> str:
    """'mean ± std' (sample std), '(n = k)' where k is not the table's usual n, a mark."""
    if r["n_runs"] > 1:
        s = f"{_fmt(r['mean'])} ± {_fmt(r['std'])}"
        if modal_n is not None and int(r["n_runs"]) != modal_n:
            s += f" (n = {int(r['n_runs'])})"
    else:
        s = f"{_fmt(r['mean'])} (1 seed)"
    m = mark(r)
    return f"{s} {m}" if m else s


def markdown_table(table: pd.DataFrame) -> str:
    """Rows = environments, columns = variants, cells 'mean ± sample std'; best mean per row
    in bold (only where the row has two or more entries). A single-run cell reads 'mean (1
    seed)'; a cell whose n differs from the table's usual one says its n; cells with runs
    short of (†) or past (‡) their budget are marked, with a legend under the table."""
    if table.empty:
        return "_(no runs)_\n"
    envs = env_order(table["env"])
    vs = variant_order(table["variant"])
    modal = _modal_n(table)
    lines = ["| environment | " + " | ".join(label(v) for v in vs) + " |",
             "|---|" + "---:|" * len(vs)]
    for env in envs:
        sub = table[table["env"] == env].set_index("variant")
        fair = sub[[not is_biased(v) and not is_recorded_only(v) for v in sub.index]]
        best = fair["mean"].max() if len(fair) >= 2 else None
        cells = []
        for v in vs:
            if v not in sub.index:
                cells.append("–")
                continue
            r = sub.loc[v]
            s = cell(r, modal)
            if best is not None and r["mean"] == best and not is_biased(v) and not is_recorded_only(v):
                s = f"**{s}**"
            cells.append(s)
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    legend = marks_legend(table)
    return "\n".join(lines) + "\n" + ("\n" + legend if legend else "")


# --------------------------------------------------------------------------- curves


def common_grid(runs: Sequence[pd.DataFrame]) -> np.ndarray:
    """The union of the runs' test steps between the latest first test and the earliest
    last test (so no run is extrapolated). Empty if the runs do not overlap."""
    lo = max(float(r["t"].min()) for r in runs)
    hi = min(float(r["t"].max()) for r in runs)
    ts = np.unique(np.concatenate([r["t"].to_numpy(float) for r in runs]))
    return ts[(ts >= lo) & (ts <= hi)]


def learning_curves(df: pd.DataFrame, variants: Sequence[str] | None = None) -> pd.DataFrame:
    """Mean, sample std (ddof 1) and the 95% Student-t CI of the mean
    (:func:`terl_ray.analysis.stats.mean_band`) over
    runs of the test return, per env and variant, on each group's :func:`common_grid`: every
    run's tests linearly interpolated onto the same steps, so each point averages the runs at
    one step count. One run has NaN std and CI. Columns: env, variant, t, mean, std, ci_low,
    ci_high, n_runs."""
    out = []
    sub = df if variants is None else df[df["variant"].isin(list(variants))]
    for (env, var), g in sub.groupby(["env", "variant"], sort=False):
        runs = [r.sort_values("t") for _, r in g.groupby("run_dir", sort=True)]
        grid = common_grid(runs)
        if len(grid) == 0:
            continue
        ys = np.stack([np.interp(grid, r["t"].to_numpy(float), r["return_mean"].to_numpy(float)) for r in runs])
        sd = ys.std(0, ddof=1) if len(runs) > 1 else np.full(len(grid), np.nan)
        mean, lo, hi = stats.mean_band(ys)
        out.append(pd.DataFrame({"env": env, "variant": var, "t": grid, "mean": mean,
                                 "std": sd, "ci_low": lo, "ci_high": hi, "n_runs": len(runs)}))
    cols = ["env", "variant", "t", "mean", "std", "ci_low", "ci_high", "n_runs"]
    return pd.concat(out, ignore_index=True)[cols] if out else pd.DataFrame(columns=cols)


# --------------------------------------------------------------------------- figures


def new_figure(width_in: float, height_in: float):
    """A matplotlib Figure on the Agg canvas, without pyplot (no global state, no GUI;
    nothing to close). 100 dpi, so 10 x 7 inches is 1000 x 700 px."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig) -> bytes:
    """The figure as PNG bytes (e.g. for ``IPython.display.Image(data=...)``)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _grid(n: int):
    """A figure with n subplots: one big axes (~1000x700 px) or a grid of up to 3 columns."""
    if n == 1:
        fig = new_figure(10, 7)
        return fig, [fig.subplots()]
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = new_figure(5.2 * ncols, 4.0 * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _steps_formatter(ax) -> None:
    from matplotlib.ticker import FuncFormatter

    def f(x, _):
        if abs(x) >= 1e6:
            return f"{x / 1e6:g}M"
        if abs(x) >= 1e3:
            return f"{x / 1e3:g}k"
        return f"{x:g}"

    ax.xaxis.set_major_formatter(FuncFormatter(f))


#: The line drawn at the published TD3 score of a task at the runs' budget (stats.PUBLISHED_TD3).
ANCHOR_LABEL = "published TD3 at {budget} steps (Fujimoto et al. 2018)"


def _curve_axes(ax, curves: pd.DataFrame, env: str, cols: dict[str, str], stage2: float | None,
                anchor: tuple[float, float] | None = None) -> None:
    for var in variant_order(curves["variant"]):
        c = curves[(curves["env"] == env) & (curves["variant"] == var)]
        if c.empty:
            continue
        n = int(c["n_runs"].iloc[0])
        ax.plot(c["t"], c["mean"], color=cols[var], lw=1.8, label=f"{label(var)} (n={n})")
        if n > 1:
            ax.fill_between(c["t"], c["ci_low"], c["ci_high"], color=cols[var], alpha=0.2, lw=0)
    if stage2 is not None and not math.isnan(stage2):
        ax.axvline(stage2, color="grey", ls="--", lw=1, label="TERL stage 2 begins")
    if anchor is not None:
        budget, score = anchor
        ax.axhline(score, color="black", ls=":", lw=1.2, label=ANCHOR_LABEL.format(budget=f"{int(budget):,}"))
    ax.set_title(env)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("test return")
    ax.grid(alpha=0.3)
    _steps_formatter(ax)
    ax.legend(fontsize=8, loc="best")


def published_anchor(df: pd.DataFrame, env: str) -> tuple[float, float] | None:
    """(budget, score) of the published TD3 at the budget of ``env``'s runs in ``df``, or None
    when none is on record for that budget (:data:`terl_ray.analysis.stats.PUBLISHED_TD3`) or
    the runs have different budgets (the line would hold for some of them only)."""
    budgets = set(df[df["env"] == env]["total_steps"].dropna().astype(float))
    if len(budgets) != 1:
        return None
    budget = budgets.pop()
    score = stats.PUBLISHED_TD3.get(int(round(float(budget))), {}).get(env_base(env))
    return None if score is None else (float(budget), float(score))


def figure_learning_curves(df: pd.DataFrame, variants: Sequence[str], title: str):
    """Learning curves (mean over seeds with its 95% Student-t CI band) of ``variants``, one
    subplot per env, with the published TD3 at the runs' budget as a dotted line where one is
    on record. Returns (figure or None, notes)."""
    notes: list[str] = []
    curves = learning_curves(df, variants)
    if curves.empty:
        return None, ["no runs of these variants to draw"]
    envs = env_order(curves["env"])
    cols = colours(df["variant"])
    fig, axes = _grid(len(envs))
    drawn = df[df["variant"].isin(list(variants))]
    for ax, env in zip(axes, envs):
        s2 = df[(df["env"] == env) & (df["variant"] == "terl")].groupby("run_dir")["stage2_t"].first().dropna()
        _curve_axes(ax, curves, env, cols, float(s2.median()) if len(s2) else None, published_anchor(drawn, env))
    fig.suptitle(title)
    fig.tight_layout()
    single = curves.groupby(["env", "variant"])["n_runs"].first()
    for (env, var), n in single.items():
        if n == 1:
            notes.append(f"{env}: {label(var)} has a single run, so its curve has no CI band")
    return fig, notes


def exploration_stage_curves(df: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The data of Figure 4, and notes on what could not be drawn.

    For every environment with both TERL runs (default ratio) that reached stage 2 and TD3
    runs: each TERL run's tests taken in stage 1 (recorded at the step they ran, so the
    test at the end of the last exploration iteration sits at t = its stage-2 start), and
    each TD3 run's tests with t <= the horizon, the latest stage-2 start of that
    environment's TERL runs.
    Columns: env, variant ('terl' or 'td3'), run_dir, seed, t, return_mean, horizon.
    """
    notes: list[str] = []
    terl = df[df["variant"] == "terl"]
    td3 = df[df["algorithm"] == "td3"]
    parts = []
    for env in env_order(df["env"]):
        te, tt = terl[terl["env"] == env], td3[td3["env"] == env]
        if te.empty and tt.empty:
            continue
        if te.empty:
            notes.append(f"{env}: no TERL runs (default ratio), so no exploration-stage curve")
            continue
        if tt.empty:
            notes.append(f"{env}: no TD3 runs to compare the exploration stage with")
            continue
        if te["stage2_t"].isna().all():
            notes.append(f"{env}: no TERL run reached stage 2, so its exploration stage has no end to cut at")
            continue
        horizon = float(te["stage2_t"].max())
        a = te[(te["stage"] == 1) & (te["t"] <= te["stage2_t"])].assign(variant="terl")
        if a.empty:
            notes.append(f"{env}: no TERL test fell before stage 2 began")
            continue
        b = tt[tt["t"] <= horizon].assign(variant="td3")
        parts.append(pd.concat([a, b]).assign(horizon=horizon))
    cols = ["env", "variant", "run_dir", "seed", "t", "return_mean", "horizon"]
    if not parts:
        return pd.DataFrame(columns=cols), notes or ["no environment has both TERL and TD3 runs"]
    return pd.concat(parts, ignore_index=True)[cols], notes


def figure_exploration_stage(df: pd.DataFrame):
    """Figure 4: the best individual's test return during TERL's exploration stage
    (t < stage-2 start), one line per seed, against TD3 over the same number of steps.
    Returns (figure or None, notes)."""
    data, notes = exploration_stage_curves(df)
    if data.empty:
        return None, notes
    envs = env_order(data["env"])
    cols = colours(df["variant"])
    names = {"terl": "TERL best individual, exploration stage (one line per seed)", "td3": "TD3 (one line per seed)"}
    fig, axes = _grid(len(envs))
    for ax, env in zip(axes, envs):
        d = data[data["env"] == env]
        horizon = float(d["horizon"].iloc[0])
        for var, marker in (("terl", "o"), ("td3", "s")):
            for i, (_, r) in enumerate(d[d["variant"] == var].groupby("run_dir", sort=True)):
                r = r.sort_values("t")
                ax.plot(r["t"], r["return_mean"], color=cols.get(var, "black"), lw=1.3, alpha=0.85,
                        marker=marker, ms=3, label=names[var] if i == 0 else None)
        ax.set_xlim(0, horizon)
        ax.set_title(f"{env} (first {int(horizon):,} steps)")
        ax.set_xlabel("environment steps (TERL: all individuals)")
        ax.set_ylabel("test return")
        ax.grid(alpha=0.3)
        _steps_formatter(ax)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("Exploration stage: TERL's best individual vs a single TD3 agent")
    fig.tight_layout()
    return fig, notes


# --------------------------------------------------------------------------- statistics


#: The two scores of a run that the statistics read (both in Table 2 too).
STATISTICS = stats.STATISTIC_NAMES


def statistics_of(st: "Statistics") -> list[str]:
    """The statistics ``st`` holds, in :data:`STATISTICS` order (the early-training average
    only where it was asked for: the ablation section)."""
    return [s for s in STATISTICS if s in st.frames]


@dataclass
class Statistics:
    """The report's interval estimates (:mod:`terl_ray.analysis.stats`) and what they read."""

    frames: dict[str, pd.DataFrame]   # 'final' / 'late' (/ 'early') -> one row per run: env, variant, seed, score, ...
    tasks: list[str]
    variants: list[str]
    iqm: pd.DataFrame
    improvement: pd.DataFrame
    power: pd.DataFrame
    reps: int
    seed: int
    notes: list[str] = field(default_factory=list)


def stat_variants(variants: Sequence[str]) -> list[str]:
    """What the statistics compare: the compared algorithms less the biased better-of-two and
    the RL agents ERL and PDERL only record."""
    return [v for v in main_variants(variants) if not is_biased(v) and not is_recorded_only(v)]


def statistics(df: pd.DataFrame, reps: int = stats.BOOTSTRAP_REPS, seed: int = stats.BOOTSTRAP_SEED,
               variants: Sequence[str] | None = None, power: bool = True, early: bool = False) -> Statistics:
    """IQMs with CIs, P(TERL > X) with CIs and (with ``power``) the power lines, for the final
    return and the late-training average of ``variants`` (default: every compared variant,
    :func:`stat_variants`; the ablation section passes TERL, its variants and TD3), and with
    ``early`` the early-training average too (:func:`early_returns`; the ablation section)."""
    variants = stat_variants(df["variant"]) if variants is None else [v for v in variant_order(variants)
                                                                       if v in set(df["variant"])]
    frames = {"final": run_scores(df), "late": run_scores(df, LATE_FRACTION)}
    if early:
        frames["early"] = run_scores(df, early_fraction=EARLY_FRACTION)
    frames = {k: f[f["variant"].isin(variants)].reset_index(drop=True) for k, f in frames.items()}
    dropped = []
    for k, f in frames.items():  # a run whose score is NaN (a non-finite test) cannot enter a bootstrap
        bad = ~np.isfinite(f["score"].astype(float))
        if bad.any():
            dropped += [f"{r['env']} {label(r['variant'])} seed {r['seed']} ({k})" for _, r in f[bad].iterrows()]
            frames[k] = f[~bad].reset_index(drop=True)
    tasks = env_order(df["env"])
    iqm, notes = stats.iqm_table(frames, variants, tasks, reps, seed, name=label)
    if dropped:
        notes.append("left out of the statistics, their score not finite: " + ", ".join(dropped))
    if "terl" in variants:
        poi, poi_notes = stats.improvement_table(frames, "terl", [v for v in variants if v != "terl"], tasks, reps,
                                                 seed, name=label)
        notes += poi_notes
    else:
        poi = pd.DataFrame(columns=stats.POI_COLUMNS)
        notes.append("no TERL runs: no probability of improvement P(TERL > X)")
    power = stats.power_table(frames, tasks) if power else pd.DataFrame(columns=stats.POWER_COLUMNS)
    return Statistics(frames=frames, tasks=tasks, variants=variants, iqm=iqm, improvement=poi, power=power,
                      reps=reps, seed=seed, notes=notes)


def _num(x: float, normalised: bool) -> str:
    return f"{x:.2f}" if normalised else f"{x:.1f}"


def _columns(st: Statistics) -> list[str]:
    return [t for t in st.tasks if t in set(st.iqm["task"])] + (
        [stats.ALL_TASKS] if (st.iqm["task"] == stats.ALL_TASKS).any() else [])


def iqm_markdown(st: Statistics, statistic: str) -> str:
    """Rows = variants, columns = tasks (+ all tasks), cells 'IQM [low, high]'."""
    t = st.iqm[st.iqm["statistic"] == statistic]
    if t.empty:
        return "_(no runs)_\n"
    cols = _columns(st)
    heads = []
    for c in cols:
        normed = bool(t[t["task"] == c]["normalised"].all())
        heads.append(f"{c} (normalised)" if c == stats.ALL_TASKS else f"{c} ({'normalised' if normed else 'raw'})")
    lines = ["| algorithm | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(cols)]
    for v in variant_order(t["variant"]):
        cells = []
        for c in cols:
            r = t[(t["variant"] == v) & (t["task"] == c)]
            if r.empty:
                cells.append("–")
                continue
            r = r.iloc[0]
            nm = bool(r["normalised"])
            s = f"{_num(r['iqm'], nm)} [{_num(r['ci_low'], nm)}, {_num(r['ci_high'], nm)}] (n = {int(r['n_runs'])})"
            cells.append(s + (" †" if r["short_runs"] else ""))
        lines.append(f"| {label(v)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _p_value(p) -> str:
    """'; p = 0.20' for a cell of P(TERL > X) (its permutation test), '' without one."""
    if p is None or pd.isna(p):
        return ""
    if p < 0.001:
        return "; p < 0.001"
    return f"; p = {p:.3f}" if p < 0.01 else f"; p = {p:.2f}"


def improvement_markdown(st: Statistics) -> str:
    """Rows = (statistic, Y), columns = tasks (+ all tasks), cells 'P [low, high]'."""
    t = st.improvement
    if t.empty:
        return "_(no pairs)_\n"
    cols = [c for c in st.tasks if c in set(t["task"])] + ([stats.ALL_TASKS] if (t["task"] == stats.ALL_TASKS).any() else [])
    lines = ["| return | P(TERL > X) [95% CI]; permutation p | " + " | ".join(cols) + " |", "|---|---|" + "---:|" * len(cols)]
    for statistic in STATISTICS:
        sub = t[t["statistic"] == statistic]
        for y in variant_order(sub["y"]):
            cells = []
            for c in cols:
                r = sub[(sub["y"] == y) & (sub["task"] == c)]
                cells.append("–" if r.empty else
                             f"{r.iloc[0]['p']:.2f} [{r.iloc[0]['ci_low']:.2f}, {r.iloc[0]['ci_high']:.2f}]"
                             + _p_value(r.iloc[0].get("p_value")))
            lines.append(f"| {STATISTICS[statistic]} | X = {label(y)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def power_markdown(st: Statistics) -> str:
    t = st.power
    if t.empty:
        return ""
    lines = ["| task | return | TERL: n, sample std | TD3: n, sample std | pooled sample std | paper's margin (1M) "
             "| effect size d | power now | seeds per arm for power 0.8 |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for _, r in t.iterrows():
        need = "–" if pd.isna(r["seeds_per_arm"]) else f"**{int(r['seeds_per_arm'])}**"
        lines.append(f"| {r['task']} | {STATISTICS[r['statistic']]} | {int(r['n_x'])}, {r['sd_x']:.1f} | "
                     f"{int(r['n_y'])}, {r['sd_y']:.1f} | {r['pooled_sd']:.1f} | {r['margin']:g} | "
                     f"{r['effect_size']:.2f} | {r['power_now']:.2f} | {need} |")
    return "\n".join(lines) + "\n"


def normalisation_lines(st: Statistics) -> list[str]:
    """One line per task: how its scores are normalised, or that they are raw."""
    out = []
    fr = st.frames["final"]
    for task in st.tasks:
        g = fr[fr["env"] == task]
        if g.empty:
            continue
        budgets = sorted(pd.unique(g["total_steps"].astype(float)), key=lambda b: (np.isnan(b), b))
        a = stats.task_anchor(task, g["total_steps"].tolist())
        if a is None and len(budgets) > 1:
            out.append(f"{task}: **raw scores** (its runs have different budgets, "
                       f"{', '.join('?' if np.isnan(b) else f'{int(b):,}' for b in budgets)} steps: one scale for all)")
        elif a is None:
            budget = budgets[0]
            out.append(f"{task}: **raw scores** (no random-policy and published-TD3 anchors at "
                       f"{'?' if pd.isna(budget) else f'{int(budget):,}'} steps)")
        else:
            out.append(f"{task}: (score - random) / (TD3 - random), {a.source}")
    return out


def figure_intervals(st: Statistics):
    """The IQMs and their 95% CIs: one panel per statistic and task (+ all tasks)."""
    if st.iqm.empty:
        return None
    cols = _columns(st)
    colour = colours(st.variants)
    held = statistics_of(st)
    fig = new_figure(3.6 * len(cols) + 1.5, 1.2 + 0.45 * len(st.variants) * len(held))
    axes = fig.subplots(len(held), len(cols), squeeze=False)
    for i, statistic in enumerate(held):
        t = st.iqm[st.iqm["statistic"] == statistic]
        for j, c in enumerate(cols):
            ax = axes[i][j]
            vs = [v for v in variant_order(t["variant"]) if not t[(t["variant"] == v) & (t["task"] == c)].empty]
            for k, v in enumerate(vs):
                r = t[(t["variant"] == v) & (t["task"] == c)].iloc[0]
                ax.plot([r["ci_low"], r["ci_high"]], [k, k], color=colour.get(v, "black"), lw=6, alpha=0.5,
                        solid_capstyle="butt")
                ax.plot([r["iqm"]], [k], marker="|", ms=14, color="black")
            ax.set_yticks(range(len(vs)))
            ax.set_yticklabels([label(v) for v in vs] if j == 0 else [""] * len(vs), fontsize=8)
            ax.set_ylim(-0.6, len(vs) - 0.4)
            normed = c == stats.ALL_TASKS or bool(t[t["task"] == c]["normalised"].all())
            ax.set_title(f"{c}: {STATISTICS[statistic]}", fontsize=9)
            ax.set_xlabel("IQM, normalised score" if normed else "IQM, raw return", fontsize=8)
            ax.grid(alpha=0.3, axis="x")
    fig.suptitle(f"IQM with 95% stratified-bootstrap CIs ({st.reps:,} replications, seed {st.seed})", fontsize=10)
    fig.tight_layout()
    return fig


#: The performance profiles are drawn for these statistics (the interval figure has both).
PROFILE_STATISTICS = ("final",)


def figure_profiles(st: Statistics):
    """Performance profiles of the final return: the fraction of runs whose score exceeds
    tau, with 95% CI bands, per task (normalised where anchored, raw otherwise) and over all
    normalised tasks."""
    if st.iqm.empty:
        return None
    cols = _columns(st)
    colour = colours(st.variants)
    fig = new_figure(4.2 * len(cols), 3.4 * len(PROFILE_STATISTICS))
    axes = fig.subplots(len(PROFILE_STATISTICS), len(cols), squeeze=False)
    for i, statistic in enumerate(PROFILE_STATISTICS):
        fr = stats.normalised_frame(st.frames[statistic]) if not st.frames[statistic].empty else None
        if fr is None:
            continue
        agg_tasks = [t for t in st.tasks if not fr[fr["env"] == t].empty and fr[fr["env"] == t]["normalised"].all()]
        for j, c in enumerate(cols):
            ax = axes[i][j]
            mats = {}
            for v in st.variants:
                m = (stats.task_matrix(fr, v, agg_tasks) if c == stats.ALL_TASKS
                     else stats.task_matrix(fr, v, [c]))
                if m is not None and (c != stats.ALL_TASKS or len(agg_tasks) >= 2):
                    mats[v] = m
            if not mats:
                ax.set_visible(False)
                continue
            allv = np.concatenate([m.ravel() for m in mats.values()])
            span = float(allv.max() - allv.min()) or 1.0
            taus = np.linspace(allv.min() - 0.05 * span, allv.max() + 0.05 * span, 51)
            for v, m in mats.items():
                p, lo, hi = stats.performance_profile(m, taus, st.reps, st.seed)
                ax.plot(taus, p, color=colour.get(v, "black"), lw=1.8, label=f"{label(v)} (n = {m.size})")
                ax.fill_between(taus, lo, hi, color=colour.get(v, "black"), alpha=0.2, lw=0)
            normed = c == stats.ALL_TASKS or bool(fr[fr["env"] == c]["normalised"].all())
            ax.set_xlabel("normalised score τ" if normed else "raw return τ", fontsize=8)
            ax.set_ylabel("fraction of runs with score > τ", fontsize=8)
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"{c}: {STATISTICS[statistic]}", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Performance profiles with 95% stratified-bootstrap bands ({st.reps:,} replications)", fontsize=10)
    fig.tight_layout()
    return fig


def _coverage_remark(ns: list[int]) -> str:
    """What the percentile-bootstrap intervals cover at the runs per cell at hand."""
    if not ns or ns[0] > 10:
        return ""
    text = ("A percentile-bootstrap interval covers less than its nominal 95% at few runs: for normal "
            "scores a per-task interval of the IQM holds the true IQM about 75% of the time at 3 runs, 91% "
            "at 5 and 93% at 10 (simulated by `python benchmarks/bootstrap_coverage.py`)")
    n = ns[0]
    if n == 1:
        text += "; with 1 run a per-task interval is that run's score, no interval at all"
    elif n <= 3:
        text += (f"; with {n} runs a per-task interval is the range of the runs, lowest to highest (a resample "
                 f"repeats the lowest run {n} times with probability 1/{n ** n}, more than 2.5%)")
    return text + ". "


def _smallest_p_remark(ns: list[int]) -> str:
    """With few runs per arm one task's permutation p has a floor: 2 / C(2n, n)."""
    if not ns or not 2 <= ns[0] <= 5:
        return ""
    n = ns[0]
    splits = math.comb(2 * n, n)
    text = (f"With {n} runs against {n} one task's p cannot fall below 2/C({2 * n}, {n}) = {2 / splits:.2g} "
            f"(the observed split and its mirror are 2 of the {splits:,})")
    return text + (": no single task can show a difference at the 5% level. " if 2 / splits > 0.05 else ". ")


def _runs_per_cell(st: Statistics) -> list[int]:
    """The distinct numbers of runs behind the per-task cells (final return), smallest first."""
    t = st.iqm[(st.iqm["statistic"] == "final") & (st.iqm["task"] != stats.ALL_TASKS)]
    return sorted({int(n) for n in t["n_runs"]})


def _iqm_kept(n: int) -> int:
    """How many of n scores the IQM averages (trim_mean(x, 0.25) drops floor(n/4) at each end)."""
    return n - 2 * (n // 4)


def _band_words(ns: Sequence[int]) -> str:
    """The half-width of the Student-t band, at each number of seeds in ``ns``."""
    from scipy.stats import t as student_t

    return "; ".join(f"at {n} seeds ± {student_t.ppf(0.975, n - 1):.2f} s / √{n} ≈ "
                     f"± {student_t.ppf(0.975, n - 1) / math.sqrt(n):.2f} s" for n in ns if n >= 2)


def statistics_markdown(st: Statistics, files: dict[str, str], figures: dict[str, Any]) -> str:
    """The report's section on the statistics. The remarks on what few runs can show are
    made for the numbers of runs at hand (a 10-seed report must not read as a 3-seed one)."""
    ns = _runs_per_cell(st)
    here = ", ".join(f"{n} runs give the middle {_iqm_kept(n)}" for n in ns) if set(ns) - {3} else ""
    from importlib import metadata

    try:
        version = metadata.version("rliable")
    except metadata.PackageNotFoundError:  # pragma: no cover
        version = "?"
    out = ["## Interval estimates, probability of improvement, power\n",
           "Following Agarwal et al. (NeurIPS 2021, \"Deep RL at the Edge of the Statistical Precipice\"), "
           f"computed with its library rliable {version} (`terl_ray.analysis.stats`). Each run counts with "
           f"its final return and, separately, its late-training average (the mean of its last tests, those over "
           f"the last {LATE_FRACTION:.0%} of its budget), as in Table 2. Scores per task:\n"]
    out += [f"- {line}" for line in normalisation_lines(st)]
    out.append("")
    out.append(f"IQM is the interquartile mean, rliable's `aggregate_iqm` = `scipy.stats.trim_mean(x, 0.25)` over "
               "all runs (and tasks): it drops floor(n/4) scores at each end (never a fraction of one), so with "
               "3 runs of one task it is their plain mean and with 3 tasks x 3 runs the mean of the middle 5"
               + (f"; here a task's {here}" if here else "") + ". "
               "Intervals are 95% stratified-bootstrap CIs (runs resampled within each task; percentile "
               f"method; {st.reps:,} replications; numpy seeded with {st.seed} before each estimate, so the "
               "report regenerates to the same digits). "
               + _coverage_remark(ns)
               + "The aggregate (\"all tasks\") takes only "
               "normalised tasks; P(TERL > X) is rank-based and needs no normalisation, so its aggregate "
               "averages every task where both ran. Cells marked † hold a run that ended short of its budget. "
               f"CSV: [{files['iqm_csv']}]({files['iqm_csv']}).\n")
    for statistic in statistics_of(st):
        out.append(f"### IQM of the {STATISTICS[statistic]} [95% CI]\n")
        out.append(iqm_markdown(st, statistic))
    out.append("### Probability of improvement\n")
    out.append("P(TERL > X): the probability that a run of TERL scores above a run of X on the same task (per "
               "task the Mann-Whitney U over n_TERL x n_X, a tie counting 1/2; averaged over tasks for the "
               "aggregate), with its 95% stratified-bootstrap CI (the two sets of runs resampled "
               "independently). 0.5 is no difference; p is the two-sided permutation test of it (the arm "
               "labels shuffled among the runs of each task, statistic |P - 0.5|; exact over every split when "
               f"the splits number {stats.PERMUTATIONS:,} or fewer, else {stats.PERMUTATIONS:,} random ones; "
               "`stats.improvement_test`). Read p, not whether the CI spans 0.5: with few runs the bootstrap CI "
               "excludes 0.5 more often than 5% of the time when the arms do not differ (in 19% of tasks "
               "at 3 runs per arm, 9% at 5, 6% at 10, for normal scores; the test rejects at most 5%: "
               "`benchmarks/bootstrap_coverage.py`). "
               + _smallest_p_remark(ns)
               + f"CSV: [{files['poi_csv']}]({files['poi_csv']}).\n")
    out.append(improvement_markdown(st))
    if not st.power.empty:
        out.append("### Power\n")
        out.append("Seeds per arm a two-sided two-sample t-test (the same n in each arm, pooled variance, alpha "
                   f"{stats.ALPHA:g}) needs for power {stats.POWER:g} against the paper's 1M-step margin of TERL "
                   "over TD3 (its Table 2: Hopper 836, HalfCheetah 752, Walker2d 763), at the spread observed "
                   "here (the pooled sample std of the two arms; d = margin / pooled std). Power from the "
                   "noncentral t distribution (scipy), not the normal approximation; \"power now\" is the "
                   "power with the runs at hand (each arm's own n). The margins are at 1M steps, these runs at their own budget: "
                   "the line says how many seeds such a margin would need at this spread, not that the margin "
                   f"holds here. CSV: [{files['power_csv']}]({files['power_csv']}).\n")
        out.append(power_markdown(st))
    for key, title in (("fig_intervals", "Interval estimates"), ("fig_profiles", "Performance profiles")):
        if figures.get(key) is not None:
            out.append(f"![{title}]({files[key]})\n")
    out.append(_notes_md(st.notes))
    return "\n".join(out)


def schedule_notes(runs: pd.DataFrame) -> list[str]:
    """For ERL and PDERL: the environments where, in every run, the RL actor first entered the
    population after the last tested champion was chosen (from the runs' event logs), so that
    every test ran an actor made by the operators alone: such a table checks the schedule, it
    does not compare the methods."""
    from terl_ray.core.outputs import events_path

    found: dict[tuple[str, str], list[tuple[int | None, int | None, int]]] = {}
    for _, r in runs.iterrows():
        if r["algorithm"] not in ("erl", "pderl") or not is_run_dir(r["run_dir"]):
            continue
        ev = events_path(Path(r["run_dir"]))
        if ev is None:
            continue
        first_inj, last_test = None, None
        for rec in read_run_events(ev):
            if rec.get("kind") == "generation" and rec.get("injected") is not None and first_inj is None:
                first_inj = (int(rec["generation"]), int(rec["t"]))
            elif rec.get("kind") == "test" and rec.get("actor", "champion") == "champion":
                last_test = int(rec.get("generation", -1))
        if last_test is None:
            continue
        found.setdefault((r["env"], r["algorithm"]), []).append(
            (None if first_inj is None else first_inj[0], None if first_inj is None else first_inj[1], last_test))
    notes = []
    for env in env_order([e for e, _ in found]):
        algos = [a for a in ("erl", "pderl") if (env, a) in found]
        blind = [a for a in algos if all(g is None or g >= last for g, _, last in found[(env, a)])]
        if not blind:
            continue
        whens = sorted({(g, t) for a in blind for g, t, _ in found[(env, a)]}, key=lambda x: (x[0] is None, x))
        when = " or ".join("never" if g is None else f"at the end of generation {g + 1} (t = {t:,})" for g, t in whens)
        who = " and ".join(f"all {len(found[(env, a)])} {label(a)} runs" for a in blind)
        entered = ("never entered the population within the budget" if all(g is None for g, _ in whens) else
                   f"first entered the population {when}, after the last tested champion had been chosen")
        notes.append(f"{env}: **a schedule check, not a comparison.** In {who} the RL actor {entered}, so every "
                     "test of theirs ran an actor made by mutation and crossover alone: their numbers here say when "
                     "the schedule first injects the RL actor, not how the methods compare (their RL agent's own "
                     "tests, recorded beside, are its '(RL agent)' column: never the method's score).")
    return notes


# --------------------------------------------------------------------------- the report


@dataclass
class Report:
    """Everything the report shows, before it is written (the notebook displays this)."""

    df: pd.DataFrame
    runs: pd.DataFrame
    table: pd.DataFrame
    table_md: str
    late: pd.DataFrame
    late_md: str
    ablation: pd.DataFrame
    ablation_md: str
    figures: dict[str, Any] = field(default_factory=dict)  # fig3/fig4/fig5/fig_intervals/fig_profiles -> Figure or None
    diagnostics: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=DIAG_COLUMNS))
    notes: dict[str, list[str]] = field(default_factory=dict)  # section -> notes
    stats: Statistics | None = None
    ablation_stats: Statistics | None = None  # TERL, its variants and TD3 on the ablation tasks
    outcome: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=OUTCOME_COLUMNS))
    copy_split: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=SPLIT_COLUMNS))

    def show(self, key: str):
        """An IPython display object for a notebook: ``rep.show("fig3")`` is the figure as a
        PNG (or its notes if it was not drawn); "table" and "ablation" are the Markdown
        tables with their notes; "late" the late-training average table; "runs" the notes about
        the runs found."""
        from IPython.display import Image, Markdown

        if key in ("fig3", "fig4", "fig5", "fig_intervals", "fig_profiles"):
            fig = self.figures.get(key)
            if fig is not None:
                return Image(data=png_bytes(fig))
            return Markdown(_notes_md(self.notes.get(key, [])) or "_not drawn_")
        if key == "table":
            return Markdown(self.table_md + "\n" + _notes_md(self.notes["table"]))
        if key == "late":
            return Markdown(self.late_md)
        if key == "ablation":
            return Markdown(self.ablation_md + "\n" + _notes_md(self.notes["fig5"]))
        if key == "runs":
            return Markdown(_notes_md(self.notes["runs"]) or "_no notes_")
        if key == "stats" and self.stats is not None:
            return Markdown(statistics_markdown(self.stats, FILES, {}))
        raise KeyError(f"{key!r}: use fig3, fig4, fig5, fig_intervals, fig_profiles, table, late, ablation, stats or runs")


def main_variants(variants: Sequence[str]) -> list[str]:
    """Table 2 / Figure 3 compare algorithms: every variant except the two ablations."""
    return [v for v in variant_order(variants) if v not in ABLATIONS]


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,2,5-6' -> [0, 2, 5, 6]. ValueError on anything else."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        if not (lo.isascii() and lo.isdigit()) or (dash and not (hi.isascii() and hi.isdigit())):
            raise ValueError(f"{text!r}: write non-negative integers and ranges, e.g. 0-4 or 0,2,5-6")
        a, b = int(lo), int(hi) if dash else int(lo)
        if b < a:
            raise ValueError(f"{text!r}: the range {part} runs backwards (write {b}-{a})")
        out += range(a, b + 1)
    return sorted(set(out))


def select_runs(df: pd.DataFrame, runs: pd.DataFrame, seeds: Sequence[int] | None = None,
                envs: Sequence[str] | None = None) -> tuple[pd.DataFrame, pd.DataFrame, list[str]]:
    """Keep the runs of ``seeds`` and ``envs`` (None: all). Returns (df, runs, notes); a
    selection that names an environment without runs, or leaves no run, raises NoRunsError
    naming what there is."""
    notes = []
    if envs is not None:
        missing = [e for e in envs if e not in set(df["env"])]
        if missing:
            raise NoRunsError(f"no runs of {', '.join(missing)} here; the runs are of "
                              f"{', '.join(env_order(df['env']))} (--envs takes those names)")
        df, runs = df[df["env"].isin(list(envs))], runs[runs["env"].isin(list(envs))]
        notes.append(f"only the runs of {', '.join(envs)} (`--envs`)")
    if seeds is not None:
        have = sorted(int(x) for x in df["seed"].dropna().unique())
        missing = [k for k in seeds if k not in have]
        if missing:
            raise NoRunsError(f"no runs of seed(s) {', '.join(map(str, missing))} here; the seeds here are "
                              f"{', '.join(map(str, have)) or 'none'} (--seeds takes those)")
        df = df[df["seed"].isin(list(seeds))]
        runs = runs[runs["seed"].isin(list(seeds))]
        notes.append(f"only seeds {', '.join(map(str, seeds))} (`--seeds`)")
    return df.reset_index(drop=True), runs.reset_index(drop=True), notes


def build(*paths: str | Path, df: pd.DataFrame | None = None, reps: int = stats.BOOTSTRAP_REPS,
          seed: int = stats.BOOTSTRAP_SEED, seeds: Sequence[int] | None = None,
          envs: Sequence[str] | None = None) -> Report:
    """Load the runs under ``paths`` (or use ``df``) and build every table and figure;
    ``reps`` and ``seed`` are the bootstrap's (:mod:`terl_ray.analysis.stats`); ``seeds`` and
    ``envs`` keep only those runs (:func:`select_runs`), before the check that no run is there
    twice (:func:`~terl_ray.analysis.results.refuse_repeated_runs`): e.g. the 3-seed study
    and the 10-seed study holding a copy of its seeds 0-2 may be read together with
    ``seeds=range(3, 10)``."""
    loaded = df is None
    if loaded:
        df = load_runs(*paths, refuse_repeated=False)
        runs = list_runs(*paths)
    else:
        runs = df.groupby("run_dir", as_index=False).first()
    df, runs, selected = select_runs(df, runs, seeds, envs)
    if loaded:
        refuse_repeated_runs(df)
    if reps < 1:
        raise ValueError(f"the bootstrap needs at least 1 replication, got {reps}")
    notes: dict[str, list[str]] = {"runs": list(selected), "table": [], "fig3": [], "fig4": [], "fig5": []}
    variants = variant_order(df["variant"])
    main = main_variants(variants)

    # ----- what was found
    empty = runs[runs["num_tests"] == 0] if "num_tests" in runs else runs.iloc[0:0]
    for rd in empty["run_dir"]:
        notes["runs"].append(f"`{rd}` has no test yet and is left out")
    if "complete" in runs:
        for rd in runs[(~runs["complete"].astype(bool)) & (runs.get("num_tests", 1) > 0)]["run_dir"]:
            notes["runs"].append(f"`{rd}` has no summary.json (still running or stopped early): its last test "
                                 "is used as its final return")
    algos = set(df["algorithm"])
    if not algos - {"terl"}:
        notes["runs"].append("no baseline runs (TD3, PPO, SAC): Table 2 and Figure 3 show TERL alone. "
                             "Make TD3 runs with `python -m terl_ray.run --algo td3 ...`")
    if "terl" not in algos:
        notes["runs"].append("no TERL runs: only baselines are shown")

    # ----- Table 2
    table = final_table(df, main)
    table_md = markdown_table(table)
    if table.empty:
        notes["table"].append("no runs of the compared algorithms (only ablation variants): Table 2 is empty")
    notes["table"] += schedule_notes(runs)
    for arm in pooled_settings(df):
        what = "; ".join(f"{k} " + ", ".join(f"{v} in {n}" for v, n in vals.items())
                         for k, vals in arm["settings"].items())
        notes["table"].append(f"{arm['env']}: {label(arm['variant'])} pools {arm['n_runs']} runs of different settings "
                              f"({what}) as the seeds of one arm in every table and statistic: report their folders "
                              "apart to compare the settings")
    if (df["variant"].map(is_biased)).any():
        notes["table"].append("ERL-Re2 tests its champion and its RL agent at every test point; its authors report "
                              "the better of the two, a max over two noisy tests, biased upward. Both are shown as "
                              "their own rows; the better of two only as the row so labelled, never in bold and "
                              "never in the statistics")
    fin_runs = run_scores(df[df["variant"].isin(main)])
    off = fin_runs[fin_runs["end"] != ""].drop_duplicates("run_dir")
    for (env, algo, end), g in off.groupby(["env", "algorithm", "end"], sort=False):
        what = "short of" if end == "short" else "past"
        seeds = ", ".join(str(x) for x in sorted(g["seed"].dropna().astype(int)))
        ts = ", ".join(f"{int(t):,}" for t in sorted(set(g["t"])))
        notes["table"].append(f"{env}: {label(algo)} seed(s) {seeds} ended {what} the budget of "
                              f"{int(g['total_steps'].max()):,} steps (last test at t = {ts}): "
                              f"{MARKS[end]} in every table")
    for _, r in table.iterrows():
        if r["n_runs"] == 1:
            notes["table"].append(f"{r['env']}: {label(r['variant'])} has a single seed: no std")
        # (runs of one budget end with the episode that reaches it: a few hundred steps
        # apart is no difference; more than BUDGET_TOLERANCE is)
        if r["final_t_max"] > (1 + BUDGET_TOLERANCE) * r["final_t_min"]:
            notes["table"].append(f"{r['env']}: the runs of {label(r['variant'])} end at different steps "
                                  f"({r['final_t_min']:,} to {r['final_t_max']:,})")
    for env, g in table.groupby("env"):
        # A run stops at the end of the episode (or generation) that reaches its budget, so
        # the last steps differ a little between runs of one budget; more than
        # BUDGET_TOLERANCE apart, one algorithm had materially more steps.
        ends = sorted(set(g["final_t_max"]))
        if len(ends) > 1 and ends[-1] > (1 + BUDGET_TOLERANCE) * ends[0]:
            notes["table"].append(f"{env}: the algorithms' runs end at different budgets ({', '.join(f'{e:,}' for e in ends)} "
                                  "steps): their final returns are not directly comparable")
    late = final_table(df, main, late_fraction=LATE_FRACTION)
    late_md = markdown_table(late)
    windows = late_window_sizes(df[df["variant"].isin(main)])
    if len(windows) and (windows == 1).all():
        late_md += (f"\nEvery run has a single test in its last {LATE_FRACTION:.0%}: here the late-training "
                    "average is the final return.\n")
    elif len(windows):
        lo, hi = int(windows.min()), int(windows.max())
        late_md += (f"\nEach run's average holds its last {lo} tests.\n" if lo == hi else
                    f"\nA run's average holds from {lo} to {hi} of its last tests (a test that stands for several "
                    "scheduled points counts once; other budgets or test intervals; a run short of its budget).\n")
    # ----- statistics
    st = statistics(df, reps, seed)
    fig_int, fig_prof = figure_intervals(st), figure_profiles(st)
    # ----- Figure 3
    curve_vs = [v for v in main if not is_biased(v)]
    fig3, n3 = figure_learning_curves(df, curve_vs, "Learning curves (mean over seeds, 95% CI band)") if main else (
        None, ["no runs of the compared algorithms"])
    if (fin_runs["end"] == "short").any():
        n3.append("a group's curve ends at its earliest last test, so a run that ended short of its budget "
                  "cuts its group's curve there")
    notes["fig3"] += n3
    # ----- Figure 4
    fig4, n4 = figure_exploration_stage(df)
    notes["fig4"] += n4
    # ----- Figure 5 and its table
    terl_variants = [v for v in variants if v == "terl" or v in ABLATIONS or v.startswith("ratio=")]
    abl_envs = [env for env in env_order(df["env"])
                if len(set(df[(df["env"] == env)]["variant"]) & set(terl_variants)) >= 2
                and set(df[df["env"] == env]["variant"]) & set(ABLATIONS)]
    fig5_vs = terl_variants + (["td3"] if "td3" in variants else [])
    ablation = final_table(df[df["env"].isin(abl_envs)], fig5_vs) if abl_envs else final_table(df.iloc[0:0])
    ablation_md = markdown_table(ablation)
    abl_st = None
    if not abl_envs:
        fig5 = None
        if set(variants) & set(ABLATIONS):
            notes["fig5"].append("ablation runs were found, but no environment also has TERL runs "
                                 "(another ratio) to compare them with")
        else:
            notes["fig5"].append("no ablation runs: make them with `--ratio 1.0` (exploration only) and "
                                 "`--ratio 0.0` (exploitation only) beside the default-ratio TERL runs")
    else:
        abl_st = statistics(df[df["env"].isin(abl_envs)], reps, seed, variants=fig5_vs, power=False, early=True)
        fig5, n5 = figure_learning_curves(df[df["env"].isin(abl_envs)], fig5_vs,
                                          "Ablation: TERL vs its single-stage variants and copy rules "
                                          "(mean over seeds, 95% CI band)")
        notes["fig5"] += n5
        for env in env_order(df["env"]):
            have = set(df[df["env"] == env]["variant"])
            if env in abl_envs:
                for v in ("terl",) + STAGE_ABLATIONS:
                    if v not in have:
                        notes["fig5"].append(f"{env}: no {label(v)} runs")
            elif have & set(ABLATIONS):
                notes["fig5"].append(f"{env}: ablation runs but no default TERL runs to compare with")
    # ----- what the event logs say (TERL / TD3 runs)
    have_logs = [rd for rd in runs["run_dir"] if is_run_dir(rd)]  # a frame given as df may name none
    diagnostics = diagnostics_table(*have_logs) if have_logs else pd.DataFrame(columns=DIAG_COLUMNS)
    finals = st.frames["final"]
    notes["outcome"] = []
    if not diagnostics.empty:
        _, short_runs = outcome_runs(diagnostics, finals)
        if short_runs:
            notes["outcome"].append("left out of the correlations, ended short of their budget or at "
                                    "another budget than their task's most common one: "
                                    + ", ".join(f"`{r}`" for r in short_runs))
    outcome = outcome_table(diagnostics, finals, seed=seed) if not diagnostics.empty else None
    split = copy_split_table(diagnostics, finals, reps, seed) if not diagnostics.empty else None
    return Report(df=df, runs=runs, table=table, table_md=table_md, late=late, late_md=late_md,
                  ablation=ablation, ablation_md=ablation_md,
                  figures={"fig3": fig3, "fig4": fig4, "fig5": fig5, "fig_intervals": fig_int, "fig_profiles": fig_prof},
                  notes=notes, diagnostics=diagnostics, stats=st, ablation_stats=abl_st,
                  outcome=pd.DataFrame(columns=OUTCOME_COLUMNS) if outcome is None else outcome,
                  copy_split=pd.DataFrame(columns=SPLIT_COLUMNS) if split is None else split)


def _notes_md(notes: list[str]) -> str:
    return "".join(f"> **Note:** {n}\n>\n" for n in notes).rstrip(">\n") + "\n\n" if notes else ""


#: The paper's own names of its columns (its ERL-Re2 is the better of champion and RL agent).
_PAPER_LABELS = {"erl-re2": "ERL-Re2 (better of two)"}

#: What the paper's "±" is, as far as it says.
PAPER_PM = "the paper's ± is its std over its 5 seeds, as printed (it does not say n or n − 1)"


def _paper_md(envs: Sequence[str]) -> str:
    rows = [e for e in envs if env_base(e) in PAPER_TABLE2]
    if not rows:
        return ""
    lines = ["| environment | " + " | ".join(f"{_PAPER_LABELS.get(a, label(a))} (paper)" for a in PAPER_COLUMNS) + " |",
             "|---|" + "---:|" * len(PAPER_COLUMNS)]
    for e in rows:
        p = PAPER_TABLE2[env_base(e)]
        lines.append(f"| {e} | " + " | ".join(f"{p[a][0]:g} ± {p[a][1]:g}" for a in PAPER_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def paper_layout_md(table: pd.DataFrame) -> str:
    """The paper's Table 2 layout filled from runs: one row per environment with runs, the
    paper's six columns in its order (TERL, ERL, PDERL, ERL-Re2, TD3, PPO), each cell our
    'mean ± sample std' (or '–' without runs; ERL-Re2: its champion) beside the paper's
    number for that cell, under a line that names both statistics."""
    if table.empty:
        return "_(no runs)_\n"
    modal = _modal_n(table)
    lines = [f"Ours: mean ± sample std (n − 1), {n_phrase(table)}, of the final test return (ERL-Re2: its "
             f"champion; the paper reports the better of champion and RL agent); {PAPER_PM}.", "",
             "| environment | " + " | ".join(label(a) for a in PAPER_COLUMNS) + " |",
             "|---|" + "---:|" * len(PAPER_COLUMNS)]
    for env in env_order(table["env"]):
        sub = table[table["env"] == env].set_index("variant")
        paper = PAPER_TABLE2.get(env_base(env), {})
        cells = []
        for a in PAPER_COLUMNS:
            if a in sub.index:
                ours = cell(sub.loc[a], modal)
            else:
                ours = "–"
            cells.append(f"{ours} (paper {paper[a][0]:g} ± {paper[a][1]:g})" if a in paper else ours)
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    legend = marks_legend(table[table["variant"].isin(PAPER_COLUMNS)])
    return "\n".join(lines) + "\n" + ("\n" + legend if legend else "")


def table_file_md(table_md: str, table: pd.DataFrame, notes: Sequence[str], what: str = "final test return") -> str:
    """table2.md: the caption naming the statistic, the table, and the table's notes."""
    return caption(table, what) + "\n\n" + table_md + ("\n" + _notes_md(list(notes)) if notes else "")


def render_markdown(rep: Report, files: dict[str, str]) -> str:
    df, runs = rep.df, rep.runs
    counts = runs.groupby(["env", "variant"]).size().rename("runs").reset_index()
    eo, vo = env_order(counts["env"]), variant_order(counts["variant"])
    counts = counts.assign(_e=counts["env"].map(eo.index), _v=counts["variant"].map(vo.index))
    counts = counts.sort_values(["_e", "_v"])
    budget = df.groupby(["env", "variant"])["total_steps"].max()
    out = ["# TERL results report\n",
           f"{len(runs)} run folder(s), {df['run_dir'].nunique()} with tests; "
           f"{df['env'].nunique()} environment(s): {', '.join(env_order(df['env']))}.\n"]
    out.append("| environment | variant | runs | seeds | budget (steps) |\n|---|---|---:|---|---:|")
    for _, r in counts.iterrows():
        seeds = sorted(runs[(runs["env"] == r["env"]) & (runs["variant"] == r["variant"])]["seed"].dropna().astype(int))
        b = budget.get((r["env"], r["variant"]), float("nan"))
        out.append(f"| {r['env']} | {label(r['variant'])} | {r['runs']} | {' '.join(map(str, seeds))} | "
                   f"{'?' if pd.isna(b) else f'{int(b):,}'} |")
    out.append("")
    out.append(_notes_md(rep.notes["runs"]))
    out.append("## Table 2: final performance\n")
    out.append(caption(rep.table) + " The final test return is a run's last test; every test is the mean "
               "of the test episodes of the individual with the highest historical fitness (ERL, PDERL, ERL-Re2: "
               "the champion; CEM-RL: the mean actor; ERL-Re2's RL agent in its own row). "
               f"CSV: [{files['table_csv']}]({files['table_csv']}).\n")
    out.append(rep.table_md)
    out.append(_notes_md(rep.notes["table"]))
    if not rep.late.empty:
        out.append("### Late-training average\n")
        out.append(f"The same (mean ± sample std (n − 1), {n_phrase(rep.late)}), but each run counts with the "
                   f"mean of its tests over the last {LATE_FRACTION:.0%} of its budget, so that one test's swing weighs "
                   "less: the tests whose scheduled point (t rounded down to a multiple of the test interval) "
                   f"lies in the last {LATE_FRACTION:.0%}, not a window of raw steps (a test lands some steps after "
                   "its point, so such a window would hold one test more in some runs than in others). "
                   f"CSV: [{files['late_csv']}]({files['late_csv']}).\n")
        out.append(rep.late_md)
    out.append("### In the paper's layout\n")
    out.append("The paper's columns in its order, each cell our result beside the paper's (ERL and PDERL "
               "ran on DDPG there, on TD3 here; the paper's ERL-Re2 is the better of its champion and its RL "
               f"agent at each test, ours its champion). File: [{files['paper_md']}]({files['paper_md']}).\n")
    out.append(paper_layout_md(rep.table))
    paper = _paper_md(list(rep.table["env"].unique()) if not rep.table.empty else [])
    if paper:
        out.append("For reference, the paper's Table 2 (1M steps, 5 seeds, MuJoCo v2; not comparable to "
                   f"shorter budgets; {PAPER_PM}):\n")
        out.append(paper)
    if rep.stats is not None:
        out.append(statistics_markdown(rep.stats, files, rep.figures))
    seeds = sorted({int(n) for n in counts["runs"] if n >= 2})
    band = _band_words(seeds if len(seeds) <= 3 else [seeds[0], seeds[-1]]) or _band_words([3])
    band += ", wide, as few seeds are" if not seeds or seeds[0] <= 3 else ""
    sections = [
        ("fig3", "Figure 3: learning curves",
         "Test return against environment steps (all individuals' steps count for TERL); mean over seeds "
         "with its 95% confidence interval as a band (n in the legend; Student-t, mean ± t(0.975, n − 1) "
         f"s / √n at each step: {band}), read at common "
         "steps: each run's tests are "
         "interpolated linearly onto one grid per algorithm and task (the union of their test steps from "
         "the latest first test to the earliest last test, never extrapolated), so every point averages "
         "the runs at the same step count. The dashed line is where TERL's exploitation stage began "
         "(median over its runs); the dotted line is the published TD3 (Fujimoto et al. 2018) at the runs' "
         "budget, where one is on record (300,000 steps: the anchor of the normalised scores). ERL-Re2's "
         "better of two is not drawn."),
        ("fig4", "Figure 4: the exploration stage",
         "TERL's best individual (the one tested) during the exploration stage only (tests with t before "
         "stage 2 began), one line per seed, against single TD3 agents over the same number of steps."),
        ("fig5", "Figure 5: ablation",
         "TERL (ratio 0.25) against exploration only (ratio 1.0: stage 2 never starts) and exploitation "
         "only (ratio 0.0: only one individual is ever trained) and TERL with the copy rule own_best, with "
         "TD3 as reference where it ran on these tasks; mean over seeds with its 95% Student-t CI band, "
         "read as in Figure 3, with the same dotted published-TD3 line."),
    ]
    for key, title, text in sections:
        out.append(f"## {title}\n")
        if rep.figures.get(key) is not None:
            out.append(text + "\n")
            out.append(f"![{title}]({files[key]})\n")
        else:
            out.append("_Not drawn: see the note below._\n")
        if key == "fig5" and not rep.ablation.empty:
            out.append("Final returns of the ablation variants "
                       f"([{files['ablation_csv']}]({files['ablation_csv']})). {caption(rep.ablation)}\n")
            out.append(rep.ablation_md)
            if rep.ablation_stats is not None and not rep.ablation_stats.iqm.empty:
                out.append("The same runs in the statistics of the section above, on the ablation tasks only "
                           "(so that every variant's aggregate is over the same tasks). CSV: "
                           f"[{files['abl_iqm_csv']}]({files['abl_iqm_csv']}), "
                           f"[{files['abl_poi_csv']}]({files['abl_poi_csv']}).\n")
                for statistic in statistics_of(rep.ablation_stats):
                    name = STATISTICS[statistic]
                    if statistic == "early":
                        out.append(f"IQM of the {name} (the mean of each run's tests over the first "
                                   f"{EARLY_FRACTION:.0%} of its budget, TERL's exploration stage at the paper's "
                                   "ratio; the paper's claim that exploitation only learns faster early; "
                                   "normalised on the same scale as the final return, the published TD3 at "
                                   "the whole budget = 1, not at the window's end) [95% CI]:\n")
                    else:
                        out.append(f"IQM of the {name} [95% CI]:\n")
                    out.append(iqm_markdown(rep.ablation_stats, statistic))
                out.append("P(TERL > variant) [95% CI]:\n")
                out.append(improvement_markdown(rep.ablation_stats))
                out.append(_notes_md(rep.ablation_stats.notes))
        out.append(_notes_md(rep.notes[key]))
    if not rep.diagnostics.empty:
        out.append("## What the event logs say\n")
        out.append("Per TERL / TD3 run, from its `events.jsonl`: the t at which the exploitation stage began; "
                   "the PSO updates per stage; the explorer episodes whose fitness beat B[b] and were copied "
                   "into b (Algorithm 1, line 21); how often the best individual b changed, which one it was at "
                   "the end and from which t; its best-ever fitness B[b]; the gradient updates of that b (of "
                   "them, in stage 1) and of all individuals; and the episodes of the other individuals in "
                   "stage 2 (their count, best and mean fitness); b's share of the stage-2 environment steps "
                   "(its own episodes' steps over all stage-2 episodes' steps); and b's updates against a TD3 "
                   "run's on the same task (the mean over the TD3 runs found). TD3 is one individual: b never "
                   f"changes. CSV: [{files['diagnostics_csv']}]({files['diagnostics_csv']}).\n")
        out.append(diagnostics_markdown(rep.diagnostics, label))
        if not rep.outcome.empty:
            out.append("### The event logs against the outcome\n")
            out.append("Does any of those counts go with how a TERL run ended? Spearman's rank correlation rho "
                       "between each count and the run's final return, over the TERL runs of each task (paper "
                       "preset), and pooled over the tasks as the per-task rho weighted by runs (over the tasks "
                       "where both vary, so that the tasks' different scales and counts do not make a "
                       "correlation of their own), each with its two-sided permutation p-value (the final "
                       f"returns shuffled within each task, {stats.PERMUTATIONS:,} times) and, in the headline "
                       "column (pooled, or the one task), Holm's adjustment over the five counts. Runs are "
                       "compared within a task at its most common budget. Then, per task, the runs whose stage 2 "
                       "made no copy into b against those that made some (P(with > without): rliable's "
                       "probability of improvement; its 95% CI only with 5 runs or more in each group). Runs "
                       "that ended short of their budget are left out. **Correlation over runs, not cause**: a "
                       "run whose b found a good policy early can make fewer copies because its B[b] is hard to "
                       "beat, and fewer copies need not make the run worse. "
                       + ("With 3 runs a task's rho can only be ±0.5 or ±1 (also 0 or ±0.87 with ties) and its "
                          "p-value is at least 1/3: such cells cannot be told from no correlation. "
                          if (rep.outcome.loc[rep.outcome["task"] != stats.ALL_TASKS, "n_runs"] <= 3).any() else "")
                       + "CSV: "
                       f"[{files['outcome_csv']}]({files['outcome_csv']}), "
                       f"[{files['copies_csv']}]({files['copies_csv']}).\n")
            if rep.notes.get("outcome"):
                out.append(_notes_md(rep.notes["outcome"]))
            out.append(outcome_markdown(rep.outcome, rep.copy_split))
    out.append("## Files\n")
    out.append(f"- [{files['runs_csv']}]({files['runs_csv']}): one row per run folder\n"
               f"- [{files['parquet']}]({files['parquet']}): every test of every run "
               "(`terl_ray.analysis.results.load_runs`)\n")
    return "\n".join(out)


def shareable_run_dirs(df: pd.DataFrame, base: str | Path | None = None) -> pd.DataFrame:
    """``df`` with its ``run_dir`` column as written to a report's files: relative to
    ``base`` (default: the current folder) for a run under it, so that a report committed
    beside its runs names them as the repository does on any machine; absolute otherwise."""
    if "run_dir" not in df.columns or df.empty:
        return df
    root = Path(base if base is not None else Path.cwd()).resolve()

    def rel(value: Any) -> Any:
        if not isinstance(value, str):
            return value
        p = Path(value)
        try:
            return p.resolve().relative_to(root).as_posix()
        except ValueError:
            return value

    out = df.copy()
    out["run_dir"] = out["run_dir"].map(rel)
    return out


def write_report(rep: Report, out_dir: str | Path) -> dict[str, Path]:
    """Write the report's files into ``out_dir``; returns name -> path of what was written.
    The ``run_dir`` columns of diagnostics.csv, runs.csv and results.parquet are relative
    to the current folder for the runs under it (:func:`shareable_run_dirs`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def path(key: str) -> Path:
        written[key] = out / FILES[key]
        return written[key]

    rep.table.to_csv(path("table_csv"), index=False)
    if not rep.late.empty:
        rep.late.to_csv(path("late_csv"), index=False)
    path("table_md").write_text(table_file_md(rep.table_md, rep.table, rep.notes.get("table", [])), encoding="utf-8")
    path("paper_md").write_text(paper_layout_md(rep.table), encoding="utf-8")
    if not rep.ablation.empty:
        rep.ablation.to_csv(path("ablation_csv"), index=False)
        path("ablation_md").write_text(table_file_md(rep.ablation_md, rep.ablation, []), encoding="utf-8")
    if rep.stats is not None and not rep.stats.iqm.empty:
        rep.stats.iqm.to_csv(path("iqm_csv"), index=False)
        rep.stats.improvement.to_csv(path("poi_csv"), index=False)
        if not rep.stats.power.empty:
            rep.stats.power.to_csv(path("power_csv"), index=False)
    for key in ("fig3", "fig4", "fig5", "fig_intervals", "fig_profiles"):
        fig = rep.figures.get(key)
        if fig is not None:
            fig.savefig(path(key))
    if not rep.diagnostics.empty:
        shareable_run_dirs(rep.diagnostics).to_csv(path("diagnostics_csv"), index=False)
    if not rep.outcome.empty:
        rep.outcome.to_csv(path("outcome_csv"), index=False)
        rep.copy_split.to_csv(path("copies_csv"), index=False)
    if rep.ablation_stats is not None and not rep.ablation_stats.iqm.empty:
        rep.ablation_stats.iqm.to_csv(path("abl_iqm_csv"), index=False)
        rep.ablation_stats.improvement.to_csv(path("abl_poi_csv"), index=False)
    shareable_run_dirs(rep.runs).to_csv(path("runs_csv"), index=False)
    to_parquet(shareable_run_dirs(rep.df), path("parquet"))
    path("report").write_text(render_markdown(rep, FILES), encoding="utf-8")
    for key, name in FILES.items():  # a piece not made this time must not linger from an older report
        if key not in written and (out / name).is_file():
            (out / name).unlink()
    return written


class OutDirError(ValueError):
    """The report's folder cannot be (or must not be) written: one line naming it and the fix."""


def check_out_dir(out_dir: str | Path) -> Path:
    """Refuse, before any work, a report folder that :func:`write_report` could not make or
    must not write into: an existing file (or a file where one of its parent folders would
    be), and a run folder (the report's files would be mixed into a run's results). A
    folder holding an older report is fine: its files are replaced. Returns the path."""
    out = Path(out_dir)
    fix = "give a folder of its own for the report (made if missing), e.g. --out report"
    if out.exists() and not out.is_dir():
        raise OutDirError(f"--out {str(out)!r} is a file, not a folder: {fix}")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutDirError(f"--out {str(out)!r}: {str(parent)!r} is a file, not a folder: {fix}")
            break
    if is_run_dir(out):
        raise OutDirError(f"--out {str(out)!r} is a run folder (it holds config.yaml and tests.csv): the report's "
                          f"files would be mixed into a run's results; {fix}")
    return out


def make_report(paths: Sequence[str | Path], out_dir: str | Path, reps: int = stats.BOOTSTRAP_REPS,
                seed: int = stats.BOOTSTRAP_SEED, seeds: Sequence[int] | None = None,
                envs: Sequence[str] | None = None) -> dict[str, Path]:
    """Check the report folder (:func:`check_out_dir`), load, build and write; returns the
    files written."""
    check_out_dir(out_dir)
    return write_report(build(*paths, reps=reps, seed=seed, seeds=seeds, envs=envs), out_dir)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m terl_ray.report",
        description="Table 2 and Figures 3-5 of the TERL paper from run or experiment folders.",
    )
    p.add_argument("runs", nargs="+", metavar="RUNS", help="run folders or folders of runs (searched recursively)")
    p.add_argument("--out", default="report", help="report folder (default ./report); files in it are replaced")
    p.add_argument("--bootstrap-reps", type=int, default=stats.BOOTSTRAP_REPS, metavar="N",
                   help=f"replications of every bootstrap interval (default {stats.BOOTSTRAP_REPS:,})")
    p.add_argument("--bootstrap-seed", type=int, default=stats.BOOTSTRAP_SEED, metavar="S",
                   help=f"seed of every bootstrap (default {stats.BOOTSTRAP_SEED})")
    p.add_argument("--seeds", metavar="LIST", help="only these seeds, e.g. 0-4 or 0,2,5-6 (default: all)")
    p.add_argument("--envs", metavar="ENV,...", help="only these environments, e.g. Hopper-v5,Walker2d-v5")
    args = p.parse_args(argv)
    if args.bootstrap_reps < 1:
        p.error(f"--bootstrap-reps must be at least 1, got {args.bootstrap_reps}")
    try:
        seeds = None if args.seeds is None else parse_seeds(args.seeds)
    except ValueError as exc:
        print(f"error: --seeds {exc}", file=sys.stderr)
        return 2
    envs = None if args.envs is None else [e.strip() for e in args.envs.split(",") if e.strip()]
    if envs is not None and not envs:
        print("error: --envs names no environment; write e.g. --envs Hopper-v5,Walker2d-v5", file=sys.stderr)
        return 2
    try:
        # make_report checks --out (check_out_dir) before it loads any run
        written = make_report(args.runs, args.out, reps=args.bootstrap_reps, seed=args.bootstrap_seed,
                              seeds=seeds, envs=envs)
    except (OutDirError, NoRunsError, RepeatedRunError, RunFolderError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"report: {len(written)} files in {args.out}; open {written['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
