"""``python -m terl_ray.report RUNS... --out DIR``: the paper's table and figures from runs.

RUNS are run folders or experiment folders (any mix; see :mod:`terl_ray.analysis.results`). The
report folder gets:

    table2.md, table2.csv      Table 2: mean ± std over seeds of the final test return,
                               environment × algorithm (best mean per row in bold)
    table2_late.csv            the same with each run's mean test return over the last 10%
                               of its budget (also in report.md)
    fig3_learning_curves.png   Figure 3: test return vs environment steps, mean over seeds
                               with a ±std band, one colour per algorithm
    fig4_exploration_stage.png Figure 4: TERL's best individual during the exploration stage
                               (one line per seed) against TD3 over as many steps
    fig5_ablation.png          Figure 5: TERL vs exploration-only vs exploitation-only
    table_ablation.md/.csv     the final returns of the Figure 5 variants
    diagnostics.csv            TERL/TD3 runs' event logs in numbers: stage switch, PSO, copies
                               into b, changes of b, updates (analysis.diagnostics)
    runs.csv                   one row per run folder found
    results.parquet            the tidy frame of every test (results.load_runs)
    report.md                  all of it, with notes on what is missing

A figure that cannot be drawn from the runs given (no TD3 runs for Figure 4, no ablation
variants for Figure 5, ...) is left out, and report.md says why. No Ray here.

Conventions (written into report.md too):
- the final return of a run is its last test (largest t);
- "std" is the population standard deviation over runs (numpy's default, ddof = 0), so
  one seed gives no spread: such cells say "(1 seed)";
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
from typing import Any, Sequence

import numpy as np
import pandas as pd

from terl_ray.analysis.diagnostics import COLUMNS as DIAG_COLUMNS
from terl_ray.analysis.diagnostics import diagnostics_table
from terl_ray.analysis.diagnostics import markdown as diagnostics_markdown
from terl_ray.analysis.results import ABLATIONS, NoRunsError, final_returns, is_run_dir, list_runs, load_runs, to_parquet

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
    "erl": "sienna",
    "pderl": "darkgoldenrod",
    "erl-re2": "darkslategrey",
    "cemrl": "darkviolet",
}
_SPARE = ["tab:brown", "tab:pink", "tab:olive", "tab:gray", "gold", "navy", "teal", "maroon"]

#: Display names.
_LABELS = {"terl": "TERL", "td3": "TD3", "ppo": "PPO", "sac": "SAC", "erl": "ERL (TD3)", "cemrl": "CEM-RL",
           "pderl": "PDERL (TD3)", "erl-re2": "ERL-Re2",
           "exploration-only": "exploration only", "exploitation-only": "exploitation only"}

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
    "diagnostics_csv": "diagnostics.csv",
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
    vs = sorted(set(variants))
    ratios = sorted((v for v in vs if v.startswith("ratio=")), key=lambda v: float(v.split("=", 1)[1]))
    rest = [v for v in vs if v not in first + fixed_after and v not in ratios]
    return [v for v in first if v in vs] + ratios + [v for v in fixed_after if v in vs] + rest


def label(variant: str) -> str:
    return _LABELS.get(variant, f"TERL ({variant})" if variant.startswith("ratio=") else variant.upper())


def colours(variants: Sequence[str]) -> dict[str, str]:
    out, spare = {}, iter(_SPARE)
    for v in variant_order(variants):
        out[v] = _COLOURS.get(v) or next(spare, "black")
    return out


# --------------------------------------------------------------------------- tables


#: Table 2 notes "different budgets" when the algorithms' last steps in one environment are
#: more than this fraction apart (a run ends with the episode that reaches its budget).
BUDGET_TOLERANCE = 0.01

#: The late-training table averages each run's tests over this last fraction of its budget.
LATE_FRACTION = 0.1


def late_returns(df: pd.DataFrame, fraction: float = LATE_FRACTION) -> pd.DataFrame:
    """One row per run like :func:`final_returns` (its last test's t), but ``return_mean`` is
    the mean of the run's tests with t >= last t - ``fraction`` x its budget: a final return
    less at the mercy of one test (Hopper's tests swing by thousands from one to the next)."""
    if df.empty:
        return df.copy()
    rows = []
    for _, g in df.sort_values(["run_dir", "t"], kind="stable").groupby("run_dir", sort=False):
        last = g.iloc[-1].copy()
        budget = float(g["total_steps"].iloc[0]) if pd.notna(g["total_steps"].iloc[0]) else float(last["t"])
        window = g[g["t"] >= last["t"] - fraction * budget]
        last["return_mean"] = float(window["return_mean"].mean())
        rows.append(last)
    out = pd.DataFrame(rows)
    return out.sort_values(["env", "variant", "seed", "run_dir"], kind="stable").reset_index(drop=True)


def final_table(df: pd.DataFrame, variants: Sequence[str] | None = None,
                late_fraction: float | None = None) -> pd.DataFrame:
    """Long table of final returns: env, variant, mean, std (ddof 0), n_runs, seeds, final_t.

    With ``late_fraction``, each run counts with :func:`late_returns` (the mean of its tests
    over that last fraction of its budget) instead of its last test."""
    fin = final_returns(df) if late_fraction is None else late_returns(df, late_fraction)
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
            "std": float(np.std(vals)),
            "n_runs": int(len(vals)),
            "seeds": " ".join(str(s) for s in sorted(g["seed"].dropna().astype(int).unique())),
            "final_t_min": int(g["t"].min()),
            "final_t_max": int(g["t"].max()),
        })
    cols = ["env", "variant", "algorithm", "mean", "std", "n_runs", "seeds", "final_t_min", "final_t_max"]
    out = pd.DataFrame(rows, columns=cols)
    if out.empty:
        return out
    eo, vo = env_order(out["env"]), variant_order(out["variant"])
    out["_e"] = out["env"].map(eo.index)
    out["_v"] = out["variant"].map(vo.index)
    return out.sort_values(["_e", "_v"]).drop(columns=["_e", "_v"]).reset_index(drop=True)


def _fmt(x: float) -> str:
    return f"{x:.1f}"


def markdown_table(table: pd.DataFrame) -> str:
    """Rows = environments, columns = variants, cells 'mean ± std'; best mean per row in bold
    (only where the row has two or more entries). A single-run cell reads 'mean (1 seed)'."""
    if table.empty:
        return "_(no runs)_\n"
    envs = env_order(table["env"])
    vs = variant_order(table["variant"])
    lines = ["| environment | " + " | ".join(label(v) for v in vs) + " |",
             "|---|" + "---:|" * len(vs)]
    for env in envs:
        sub = table[table["env"] == env].set_index("variant")
        best = sub["mean"].max() if len(sub) >= 2 else None
        cells = []
        for v in vs:
            if v not in sub.index:
                cells.append("–")
                continue
            r = sub.loc[v]
            s = f"{_fmt(r['mean'])} ± {_fmt(r['std'])}" if r["n_runs"] > 1 else f"{_fmt(r['mean'])} (1 seed)"
            if best is not None and r["mean"] == best:
                s = f"**{s}**"
            cells.append(s)
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- curves


def common_grid(runs: Sequence[pd.DataFrame]) -> np.ndarray:
    """The union of the runs' test steps between the latest first test and the earliest
    last test (so no run is extrapolated). Empty if the runs do not overlap."""
    lo = max(float(r["t"].min()) for r in runs)
    hi = min(float(r["t"].max()) for r in runs)
    ts = np.unique(np.concatenate([r["t"].to_numpy(float) for r in runs]))
    return ts[(ts >= lo) & (ts <= hi)]


def learning_curves(df: pd.DataFrame, variants: Sequence[str] | None = None) -> pd.DataFrame:
    """Mean and std (ddof 0) over runs of the test return, per env and variant, on each
    group's :func:`common_grid`. Columns: env, variant, t, mean, std, n_runs."""
    out = []
    sub = df if variants is None else df[df["variant"].isin(list(variants))]
    for (env, var), g in sub.groupby(["env", "variant"], sort=False):
        runs = [r.sort_values("t") for _, r in g.groupby("run_dir", sort=True)]
        grid = common_grid(runs)
        if len(grid) == 0:
            continue
        ys = np.stack([np.interp(grid, r["t"].to_numpy(float), r["return_mean"].to_numpy(float)) for r in runs])
        out.append(pd.DataFrame({"env": env, "variant": var, "t": grid, "mean": ys.mean(0),
                                 "std": ys.std(0), "n_runs": len(runs)}))
    cols = ["env", "variant", "t", "mean", "std", "n_runs"]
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


def _curve_axes(ax, curves: pd.DataFrame, env: str, cols: dict[str, str], stage2: float | None) -> None:
    for var in variant_order(curves["variant"]):
        c = curves[(curves["env"] == env) & (curves["variant"] == var)]
        if c.empty:
            continue
        n = int(c["n_runs"].iloc[0])
        ax.plot(c["t"], c["mean"], color=cols[var], lw=1.8, label=f"{label(var)} (n={n})")
        ax.fill_between(c["t"], c["mean"] - c["std"], c["mean"] + c["std"], color=cols[var], alpha=0.2, lw=0)
    if stage2 is not None and not math.isnan(stage2):
        ax.axvline(stage2, color="grey", ls="--", lw=1, label="TERL stage 2 begins")
    ax.set_title(env)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("test return")
    ax.grid(alpha=0.3)
    _steps_formatter(ax)
    ax.legend(fontsize=8, loc="best")


def figure_learning_curves(df: pd.DataFrame, variants: Sequence[str], title: str):
    """Learning curves (mean ± std over seeds) of ``variants``, one subplot per env.
    Returns (figure or None, notes)."""
    notes: list[str] = []
    curves = learning_curves(df, variants)
    if curves.empty:
        return None, ["no runs of these variants to draw"]
    envs = env_order(curves["env"])
    cols = colours(df["variant"])
    fig, axes = _grid(len(envs))
    for ax, env in zip(axes, envs):
        s2 = df[(df["env"] == env) & (df["variant"] == "terl")].groupby("run_dir")["stage2_t"].first().dropna()
        _curve_axes(ax, curves, env, cols, float(s2.median()) if len(s2) else None)
    fig.suptitle(title)
    fig.tight_layout()
    single = curves.groupby(["env", "variant"])["n_runs"].first()
    for (env, var), n in single.items():
        if n == 1:
            notes.append(f"{env}: {label(var)} has a single run, so its curve has no ±std band")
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
    figures: dict[str, Any] = field(default_factory=dict)  # fig3/fig4/fig5 -> Figure or None
    diagnostics: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=DIAG_COLUMNS))
    notes: dict[str, list[str]] = field(default_factory=dict)  # section -> notes

    def show(self, key: str):
        """An IPython display object for a notebook: ``rep.show("fig3")`` is the figure as a
        PNG (or its notes if it was not drawn); "table" and "ablation" are the Markdown
        tables with their notes; "late" the late-training average table; "runs" the notes about
        the runs found."""
        from IPython.display import Image, Markdown

        if key in ("fig3", "fig4", "fig5"):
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
        raise KeyError(f"{key!r}: use fig3, fig4, fig5, table, late, ablation or runs")


def main_variants(variants: Sequence[str]) -> list[str]:
    """Table 2 / Figure 3 compare algorithms: every variant except the two ablations."""
    return [v for v in variant_order(variants) if v not in ABLATIONS]


def build(*paths: str | Path, df: pd.DataFrame | None = None) -> Report:
    """Load the runs under ``paths`` (or use ``df``) and build every table and figure."""
    if df is None:
        df = load_runs(*paths)
        runs = list_runs(*paths)
    else:
        runs = df.groupby("run_dir", as_index=False).first()
    notes: dict[str, list[str]] = {"runs": [], "table": [], "fig3": [], "fig4": [], "fig5": []}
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
    for _, r in table.iterrows():
        if r["n_runs"] == 1:
            notes["table"].append(f"{r['env']}: {label(r['variant'])} has a single seed: no std")
        if r["final_t_min"] != r["final_t_max"]:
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
    # ----- Figure 3
    fig3, n3 = figure_learning_curves(df, main, "Learning curves (mean ± std over seeds)") if main else (None, [
        "no runs of the compared algorithms"])
    notes["fig3"] += n3
    # ----- Figure 4
    fig4, n4 = figure_exploration_stage(df)
    notes["fig4"] += n4
    # ----- Figure 5 and its table
    terl_variants = [v for v in variants if v == "terl" or v in ABLATIONS or v.startswith("ratio=")]
    abl_envs = [env for env in env_order(df["env"])
                if len(set(df[(df["env"] == env)]["variant"]) & set(terl_variants)) >= 2
                and set(df[df["env"] == env]["variant"]) & set(ABLATIONS)]
    ablation = final_table(df[df["env"].isin(abl_envs)], terl_variants) if abl_envs else final_table(df.iloc[0:0])
    ablation_md = markdown_table(ablation)
    if not abl_envs:
        fig5 = None
        if set(variants) & set(ABLATIONS):
            notes["fig5"].append("ablation runs were found, but no environment also has TERL runs "
                                 "(another ratio) to compare them with")
        else:
            notes["fig5"].append("no ablation runs: make them with `--ratio 1.0` (exploration only) and "
                                 "`--ratio 0.0` (exploitation only) beside the default-ratio TERL runs")
    else:
        fig5, n5 = figure_learning_curves(df[df["env"].isin(abl_envs)], terl_variants,
                                          "Ablation: TERL vs its single-stage variants (mean ± std over seeds)")
        notes["fig5"] += n5
        for env in env_order(df["env"]):
            have = set(df[df["env"] == env]["variant"])
            if env in abl_envs:
                for v in ("terl",) + ABLATIONS:
                    if v not in have:
                        notes["fig5"].append(f"{env}: no {label(v)} runs")
            elif have & set(ABLATIONS):
                notes["fig5"].append(f"{env}: ablation runs but no default TERL runs to compare with")
    # ----- what the event logs say (TERL / TD3 runs)
    have_logs = [rd for rd in runs["run_dir"] if is_run_dir(rd)]  # a frame given as df may name none
    diagnostics = diagnostics_table(*have_logs) if have_logs else pd.DataFrame(columns=DIAG_COLUMNS)
    return Report(df=df, runs=runs, table=table, table_md=table_md, late=late, late_md=late_md,
                  ablation=ablation, ablation_md=ablation_md,
                  figures={"fig3": fig3, "fig4": fig4, "fig5": fig5}, notes=notes, diagnostics=diagnostics)


def _notes_md(notes: list[str]) -> str:
    return "".join(f"> **Note:** {n}\n>\n" for n in notes).rstrip(">\n") + "\n\n" if notes else ""


def _paper_md(envs: Sequence[str]) -> str:
    rows = [e for e in envs if env_base(e) in PAPER_TABLE2]
    if not rows:
        return ""
    lines = ["| environment | " + " | ".join(f"{label(a)} (paper)" for a in PAPER_COLUMNS) + " |",
             "|---|" + "---:|" * len(PAPER_COLUMNS)]
    for e in rows:
        p = PAPER_TABLE2[env_base(e)]
        lines.append(f"| {e} | " + " | ".join(f"{p[a][0]:g} ± {p[a][1]:g}" for a in PAPER_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def paper_layout_md(table: pd.DataFrame) -> str:
    """The paper's Table 2 layout filled from runs: one row per environment with runs, the
    paper's six columns in its order (TERL, ERL, PDERL, ERL-Re2, TD3, PPO), each cell our
    'mean ± std' (or '–' without runs) beside the paper's number for that cell."""
    if table.empty:
        return "_(no runs)_\n"
    lines = ["| environment | " + " | ".join(label(a) for a in PAPER_COLUMNS) + " |",
             "|---|" + "---:|" * len(PAPER_COLUMNS)]
    for env in env_order(table["env"]):
        sub = table[table["env"] == env].set_index("variant")
        paper = PAPER_TABLE2.get(env_base(env), {})
        cells = []
        for a in PAPER_COLUMNS:
            if a in sub.index:
                r = sub.loc[a]
                ours = f"{_fmt(r['mean'])} ± {_fmt(r['std'])}" if r["n_runs"] > 1 else f"{_fmt(r['mean'])} (1 seed)"
            else:
                ours = "–"
            cells.append(f"{ours} (paper {paper[a][0]:g} ± {paper[a][1]:g})" if a in paper else ours)
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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
    out.append("Mean ± std over seeds of each run's final test return (its last test; every test is the mean "
               "of the test episodes of the individual with the highest historical fitness). "
               "Std is the population std over runs (ddof 0). Best mean per row in **bold**. "
               f"CSV: [{files['table_csv']}]({files['table_csv']}).\n")
    out.append(rep.table_md)
    out.append(_notes_md(rep.notes["table"]))
    if not rep.late.empty:
        out.append("### Late-training average\n")
        out.append(f"The same, but each run counts with the mean of its tests over the last "
                   f"{LATE_FRACTION:.0%} of its budget (t from its last test's minus {LATE_FRACTION:g} x budget), "
                   "so that one test's swing weighs less. "
                   f"CSV: [{files['late_csv']}]({files['late_csv']}).\n")
        out.append(rep.late_md)
    out.append("### In the paper's layout\n")
    out.append("The paper's columns in its order, each cell our result beside the paper's (ERL and PDERL "
               "ran on DDPG there, on TD3 here; ERL-Re2 reports the better of its champion and its RL "
               f"agent at each test). File: [{files['paper_md']}]({files['paper_md']}).\n")
    out.append(paper_layout_md(rep.table))
    paper = _paper_md(list(rep.table["env"].unique()) if not rep.table.empty else [])
    if paper:
        out.append("For reference, the paper's Table 2 (1M steps, 5 seeds, MuJoCo v2; not comparable to "
                   "shorter budgets):\n")
        out.append(paper)
    sections = [
        ("fig3", "Figure 3: learning curves",
         "Test return against environment steps (all individuals' steps count for TERL); mean over seeds "
         "with a ±std band, each run interpolated linearly onto a common grid of steps. The dashed line "
         "is where TERL's exploitation stage began (median over its runs)."),
        ("fig4", "Figure 4: the exploration stage",
         "TERL's best individual (the one tested) during the exploration stage only (tests with t before "
         "stage 2 began), one line per seed, against single TD3 agents over the same number of steps."),
        ("fig5", "Figure 5: ablation",
         "TERL (ratio 0.25) against exploration only (ratio 1.0: stage 2 never starts) and exploitation "
         "only (ratio 0.0: only one individual is ever trained); mean ± std over seeds."),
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
                       f"([{files['ablation_csv']}]({files['ablation_csv']})):\n")
            out.append(rep.ablation_md)
        out.append(_notes_md(rep.notes[key]))
    if not rep.diagnostics.empty:
        out.append("## What the event logs say\n")
        out.append("Per TERL / TD3 run, from its `events.jsonl`: the t at which the exploitation stage began; "
                   "the PSO updates per stage; the explorer episodes whose fitness beat B[b] and were copied "
                   "into b (Algorithm 1, line 21); how often the best individual b changed, which one it was at "
                   "the end and from which t; its best-ever fitness B[b]; the gradient updates of that b (of "
                   "them, in stage 1) and of all individuals; and the episodes of the other individuals in "
                   "stage 2 (their count, best and mean fitness). TD3 is one individual: b never changes. "
                   f"CSV: [{files['diagnostics_csv']}]({files['diagnostics_csv']}).\n")
        out.append(diagnostics_markdown(rep.diagnostics))
    out.append("## Files\n")
    out.append(f"- [{files['runs_csv']}]({files['runs_csv']}): one row per run folder\n"
               f"- [{files['parquet']}]({files['parquet']}): every test of every run "
               "(`terl_ray.analysis.results.load_runs`)\n")
    return "\n".join(out)


def write_report(rep: Report, out_dir: str | Path) -> dict[str, Path]:
    """Write the report's files into ``out_dir``; returns name -> path of what was written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def path(key: str) -> Path:
        written[key] = out / FILES[key]
        return written[key]

    rep.table.to_csv(path("table_csv"), index=False)
    if not rep.late.empty:
        rep.late.to_csv(path("late_csv"), index=False)
    path("table_md").write_text(rep.table_md, encoding="utf-8")
    path("paper_md").write_text(paper_layout_md(rep.table), encoding="utf-8")
    if not rep.ablation.empty:
        rep.ablation.to_csv(path("ablation_csv"), index=False)
        path("ablation_md").write_text(rep.ablation_md, encoding="utf-8")
    for key in ("fig3", "fig4", "fig5"):
        fig = rep.figures.get(key)
        if fig is not None:
            fig.savefig(path(key))
    if not rep.diagnostics.empty:
        rep.diagnostics.to_csv(path("diagnostics_csv"), index=False)
    rep.runs.to_csv(path("runs_csv"), index=False)
    to_parquet(rep.df, path("parquet"))
    path("report").write_text(render_markdown(rep, FILES), encoding="utf-8")
    for key, name in FILES.items():  # a piece not made this time must not linger from an older report
        if key not in written and (out / name).is_file():
            (out / name).unlink()
    return written


def make_report(paths: Sequence[str | Path], out_dir: str | Path) -> dict[str, Path]:
    """Load, build and write; returns the files written."""
    return write_report(build(*paths), out_dir)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m terl_ray.report",
        description="Table 2 and Figures 3-5 of the TERL paper from run or experiment folders.",
    )
    p.add_argument("runs", nargs="+", metavar="RUNS", help="run folders or folders of runs (searched recursively)")
    p.add_argument("--out", default="report", help="report folder (default ./report); files in it are replaced")
    args = p.parse_args(argv)
    try:
        written = make_report(args.runs, args.out)
    except (NoRunsError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"report: {len(written)} files in {args.out}; open {written['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
