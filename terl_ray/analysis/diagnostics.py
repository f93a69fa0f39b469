"""What a TERL (or TD3) run's event log says about selection, PSO and training. No Ray here.

The report's final-return table says *how well* a run did; this says *why*, from the
records Algorithm 1 leaves in ``events.jsonl`` (or the gzipped copy of a committed result
folder): when the exploitation stage began, how often PSO ran, how often an explorer's
episode beat ``B[b]`` and was copied into ``b`` (line 21), how often ``b`` changed, and how
many gradient updates each individual made. These are the checks the reproduction study
runs before it calls a gap between TERL and TD3 a result (docs/reproduction.md)::

    from terl_ray.analysis.diagnostics import run_diagnostics, diagnostics_table
    run_diagnostics("results/mujoco-300k/Hopper-v5/terl-s0")["copies"]
    diagnostics_table("results/mujoco-300k")          # one row per TERL / TD3 run
    copy_rule_table("results/mujoco-300k")            # copies into b under each copy rule

or ``python -m terl_ray.analysis.diagnostics --copies results/mujoco-300k``.

Counts are of the records as logged: a run resumed from a checkpoint has its log cut back
to the checkpoint first (:func:`terl_ray.core.outputs.truncate_events`), so nothing is
counted twice; updates an individual lost to a restore (``restore`` records) are taken off.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from terl_ray.analysis.results import (BUDGET_TOLERANCE, NoRunsError, RepeatedRunError, RunFolderError, _read_yaml,
                                       _run_dirs, read_run_events, run_info)
from terl_ray.algorithms.config import COPY_RULES  # the two readings of the stage-2 copy (docs/algorithm.md)

#: The algorithms whose event log has Algorithm 1's records (TD3 is TERL with n = 1).
ALGORITHMS = ("terl", "td3")

#: Columns of :func:`diagnostics_table`, in order.
COLUMNS = ["env", "algorithm", "variant", "seed", "pop_size", "total_steps", "last_t", "stage2_t", "pso_stage1", "pso_stage2",
           "copies", "first_copy_t", "b_changes", "b_final", "b_since_t", "B_b_final", "updates_b",
           "updates_b_stage1", "updates_b_stage2", "updates_total", "updates_b_vs_td3", "stage2_steps",
           "b_steps_stage2", "b_share_stage2", "explorer_episodes_stage2", "explorer_best_stage2",
           "explorer_mean_stage2", "run_dir"]

#: What :func:`outcome_table` correlates with a run's final return: column -> what it is.
OUTCOME_DIAGNOSTICS = {
    "copies": "copies into b (stage 2)",
    "b_share_stage2": "b's share of the stage-2 steps",
    "updates_b_vs_td3": "b's updates / TD3's",
    "stage2_t": "t of the stage switch",
    "b_changes": "changes of b",
}

#: The fewest runs in each group for which :func:`copy_split_table` gives an interval.
MIN_GROUP_FOR_CI = 5

#: Columns of :func:`outcome_table` and :func:`copy_split_table`.
OUTCOME_COLUMNS = ["diagnostic", "task", "n_runs", "n_counted", "rho", "p", "p_holm"]
SPLIT_COLUMNS = ["task", "n_zero", "n_some", "mean_zero", "mean_some", "p_some", "ci_low", "ci_high"]


def run_diagnostics(run_dir: str | Path) -> dict[str, Any] | None:
    """One run's counts from its event log, or None when the folder has no event log or the
    run is not TERL/TD3 (the ERL family logs generations, not Algorithm 1's records).

    Keys (:data:`COLUMNS`): ``stage2_t`` the t of the stage switch (None if it never came);
    ``pso_stage1`` / ``pso_stage2`` PSO updates per stage; ``copies`` explorer episodes
    copied into b (line 21) and ``first_copy_t``; ``b_changes`` how often the best
    individual changed after the first evaluation, ``b_final`` the last one and
    ``b_since_t`` the t from which it held; ``B_b_final`` its best-ever fitness at the end;
    ``updates_b`` / ``updates_b_stage1`` / ``updates_b_stage2`` / ``updates_total`` gradient
    updates (of the final b, of it during stage 1 and stage 2, of all individuals);
    ``stage2_steps`` the environment steps of stage-2 episodes, ``b_steps_stage2`` those of
    b's own episodes and ``b_share_stage2`` their ratio (None without a stage 2);
    ``explorer_*_stage2`` the episodes of individuals other than b in stage 2 (count, best
    and mean fitness). ``updates_b_vs_td3`` is filled by :func:`diagnostics_table` (it needs
    the TD3 runs of the task).
    """
    from terl_ray.core.outputs import events_path

    p = Path(run_dir)
    ev_path = events_path(p)
    if ev_path is None:
        return None
    info = run_info(p)
    if info["algorithm"] not in ALGORITHMS:
        return None
    recs = read_run_events(ev_path)
    n = max([len(r["B"]) for r in recs if r.get("kind") == "evaluation" and "B" in r] or [0])
    if not n:
        n = 1 if math.isnan(info["pop_size"]) else int(info["pop_size"])
    updates = [0] * n
    updates_s1 = [0] * n
    pso = {1: 0, 2: 0}
    copies: list[int] = []
    b_hist: list[tuple[int, int]] = []  # (t, b) each time b changed, from the first evaluation
    explorers: list[float] = []
    steps2 = b_steps2 = 0
    stage2_t = None
    last_eval: dict | None = None
    last_t = 0
    for rec in recs:
        kind = rec.get("kind")
        last_t = max(last_t, int(rec.get("t", 0)))
        if kind == "evaluation":
            trained = rec.get("trained")
            if trained is not None:
                updates[trained] += int(rec.get("updates", 0))
                if int(rec.get("stage", 1)) == 1:
                    updates_s1[trained] += int(rec.get("updates", 0))
            if rec.get("copied_to_best"):
                copies.append(int(rec["t"]))
            b = int(rec["b"])
            if not b_hist or b_hist[-1][1] != b:
                b_hist.append((int(rec["t"]), b))
            if int(rec.get("stage", 1)) == 2:
                steps2 += int(rec.get("steps", 0))
                if int(rec["individual"]) != b:
                    explorers.append(float(rec["fitness"]))
                else:
                    b_steps2 += int(rec.get("steps", 0))
            last_eval = rec
        elif kind == "restore":
            i = int(rec["individual"])
            lost = int(rec.get("lost_updates", 0))
            updates[i] -= lost
            if stage2_t is None:
                updates_s1[i] -= lost
        elif kind == "pso":
            pso[2 if int(rec.get("stage", 1)) == 2 else 1] += 1
        elif kind == "stage" and int(rec.get("stage", 0)) == 2 and stage2_t is None:
            stage2_t = int(rec["t"])
    b_final = b_hist[-1][1] if b_hist else None
    B_final = None
    if last_eval is not None and b_final is not None:
        v = last_eval["B"][b_final]
        B_final = None if v is None else float(v)
    return {
        "env": info["env"],
        "algorithm": info["algorithm"],
        "variant": info["variant"],
        "seed": info["seed"],
        "pop_size": n,
        "total_steps": info["total_steps"],
        "last_t": last_t,
        "stage2_t": stage2_t,
        "pso_stage1": pso[1],
        "pso_stage2": pso[2],
        "copies": len(copies),
        "first_copy_t": copies[0] if copies else None,
        "b_changes": max(len(b_hist) - 1, 0),
        "b_final": b_final,
        "b_since_t": b_hist[-1][0] if b_hist else None,
        "B_b_final": B_final,
        "updates_b": updates[b_final] if b_final is not None else None,
        "updates_b_stage1": updates_s1[b_final] if b_final is not None else None,
        "updates_b_stage2": updates[b_final] - updates_s1[b_final] if b_final is not None else None,
        "updates_total": sum(updates),
        "updates_b_vs_td3": None,
        "stage2_steps": steps2 if stage2_t is not None else None,
        "b_steps_stage2": b_steps2 if stage2_t is not None else None,
        "b_share_stage2": b_steps2 / steps2 if stage2_t is not None and steps2 else None,
        "explorer_episodes_stage2": len(explorers),
        "explorer_best_stage2": max(explorers) if explorers else None,
        "explorer_mean_stage2": float(np.mean(explorers)) if explorers else None,
        "run_dir": str(Path(info["run_dir"])),
    }




def copy_counts(events: list[dict], copy_rule: str = "population_best") -> dict[str, Any]:
    """How many stage-2 copies into b each copy rule makes on one TERL event log.

    Replays the logged evaluations (individual, fitness, stage, b) with B starting at -inf.
    Both rules leave B, e, b and index_list the same (under either one B[b] stays max(B)),
    so on a given sequence of episodes they differ only in ``copied_to_best``:
    ``population_best`` copies when an explorer's new best beats max(B) taken before the
    episode, ``own_best`` whenever an explorer (i != b) beats its own previous best B[i].
    The counts are the decisions each rule takes on *these* episodes; a run under the
    other rule would, after its first different copy, have different actors and episodes.

    ``copy_rule`` is the rule the run used: its count must equal the logged
    ``copied_to_best`` flags and the replayed B must equal the logged B, else ValueError
    (the log is not a TERL log of that rule). Returns ``population_best``, ``own_best``
    (counts), ``logged`` (copies the log records), ``first_t`` (per rule, the t of its
    first copy or None) and ``stage2_evaluations`` (explorer and b episodes of stage 2).
    """
    if copy_rule not in COPY_RULES:
        raise ValueError(f"copy_rule must be one of {', '.join(COPY_RULES)}, got {copy_rule!r}")
    B: list[float] | None = None
    counts = {r: 0 for r in COPY_RULES}
    first: dict[str, int | None] = {r: None for r in COPY_RULES}
    logged = stage2 = 0
    for k, rec in enumerate(events):
        if rec.get("kind") != "evaluation":
            continue
        i, f, b, stage = int(rec["individual"]), float(rec["fitness"]), int(rec["b"]), int(rec["stage"])
        if B is None:
            B = [-math.inf] * len(rec["B"])
        pop_best = max(B)
        decide = {r: False for r in COPY_RULES}
        if f > B[i]:
            B[i] = f
            if stage == 2 and i != b:
                decide["population_best"] = f > pop_best
                decide["own_best"] = True
                B[b] = max(B[b], f)
        stage2 += stage == 2
        for r in COPY_RULES:
            if decide[r]:
                counts[r] += 1
                if first[r] is None:
                    first[r] = int(rec["t"])
        logged += bool(rec.get("copied_to_best"))
        if bool(rec.get("copied_to_best")) != decide[copy_rule]:
            raise ValueError(f"evaluation record #{k} (t={rec['t']}): copied_to_best = {rec.get('copied_to_best')}, "
                             f"but {copy_rule} says {decide[copy_rule]}: not a {copy_rule} TERL log")
        got = [-math.inf if x is None else float(x) for x in rec["B"]]
        if got != B:
            raise ValueError(f"evaluation record #{k} (t={rec['t']}): B = {rec['B']}, the replay says {B}")
    return {**counts, "logged": logged, "first_t": first, "stage2_evaluations": stage2}


def copy_rule_table(*paths: str | Path) -> pd.DataFrame:
    """:func:`copy_counts` of every TERL run under ``paths`` (run or experiment folders):
    env, seed, the run's own rule, copies logged, copies under each rule, run_dir. Other
    methods' runs are passed over; a TERL run whose event log is missing, cannot be read or
    does not replay (:func:`copy_counts`) raises :class:`RunFolderError` naming it (a table
    without it would read as complete)."""
    from terl_ray.core.outputs import events_path

    rows = []
    for r in _run_dirs(paths):
        info = run_info(r)
        if info["algorithm"] != "terl":
            continue
        ev_path = events_path(Path(r))
        if ev_path is None:
            raise RunFolderError(f"{r}: a TERL run without its event log (events.jsonl or events.jsonl.gz): its "
                                 "copies into b cannot be counted; restore the log or move the run folder out of "
                                 "the paths given")
        terl = _read_yaml(Path(r) / "config.yaml").get("terl")
        rule = (terl if isinstance(terl, dict) else {}).get("copy_rule", "population_best")
        if rule not in COPY_RULES:
            raise RunFolderError(f"{r}/config.yaml: terl.copy_rule = {rule!r} is none of {', '.join(COPY_RULES)}")
        events = read_run_events(ev_path)
        try:
            c = copy_counts(events, rule)
        except (KeyError, TypeError, ValueError) as exc:  # not a TERL log of its rule, or torn records
            why = f"an evaluation record lacks {exc}" if isinstance(exc, KeyError) else str(exc)
            raise RunFolderError(f"{ev_path}: {why}: its copies into b cannot be counted") from exc
        rows.append({"env": info["env"], "seed": info["seed"], "variant": info["variant"], "copy_rule": rule,
                     "logged": c["logged"], "population_best": c["population_best"], "own_best": c["own_best"],
                     "run_dir": str(r)})
    cols = ["env", "seed", "variant", "copy_rule", "logged", "population_best", "own_best", "run_dir"]
    df = pd.DataFrame(rows, columns=cols)
    return df.sort_values(["env", "variant", "seed"], kind="stable").reset_index(drop=True) if len(df) else df


def diagnostics_table(*paths: str | Path) -> pd.DataFrame:
    """:func:`run_diagnostics` of every TERL/TD3 run under ``paths`` (run or experiment
    folders), one row per run, sorted by environment, algorithm, variant (the paper preset
    first) and seed; empty (with
    :data:`COLUMNS`) when none has an event log."""
    rows = [d for d in (run_diagnostics(r) for r in _run_dirs(paths)) if d is not None]
    df = pd.DataFrame(rows, columns=COLUMNS)
    if df.empty:
        return df
    df["seed"] = df["seed"].astype("Int64")
    # b's updates against a TD3 run's on the same task and budget: the share of a lone TD3
    # agent's training that TERL's final b got. The TD3 side is the mean over the TD3 runs of
    # that task and budget that reached it (an unfinished run would shrink the denominator).
    budget = df["total_steps"].astype(float)
    done = df["last_t"].astype(float) >= budget * (1 - BUDGET_TOLERANCE)
    td3 = df[(df["algorithm"] == "td3") & done].groupby(["env", "total_steps"])["updates_total"].mean()
    df["updates_b_vs_td3"] = [
        r["updates_b"] / td3[(r["env"], r["total_steps"])]
        if r["algorithm"] == "terl" and (r["env"], r["total_steps"]) in td3.index
        and td3[(r["env"], r["total_steps"])] > 0 and pd.notna(r["updates_b"]) else None
        for _, r in df.iterrows()]
    # The paper preset's runs of an algorithm first, then each ablation variant's, by seed.
    df["_preset"] = df["variant"] != df["algorithm"]
    return (df.sort_values(["env", "algorithm", "_preset", "variant", "seed", "run_dir"], kind="stable")
            .drop(columns="_preset").reset_index(drop=True))


def outcome_runs(diag: pd.DataFrame, scores: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The TERL rows of ``diag`` (variant 'terl') with each run's ``score`` (``scores``:
    run_dir, score and, from the report, ``short``), and the run folders left out: those that
    ended short of their budget, and those of another budget than their task's most common
    one. Counts and returns grow with t, so a shorter run, or a mix of budgets, would make a
    correlation of their own."""
    terl = diag[(diag["algorithm"] == "terl") & (diag["variant"] == "terl")]
    sc = scores.drop_duplicates("run_dir").set_index("run_dir")
    out = terl.assign(score=terl["run_dir"].map(sc["score"]).astype(float))
    out = out[np.isfinite(out["score"])]
    drop = pd.Series(False, index=out.index)
    if "short" in sc:
        drop |= out["run_dir"].map(sc["short"]).fillna(False).astype(bool)
    for _, g in out.groupby("env"):
        budgets = g["total_steps"].astype(float)
        modal = budgets.mode()
        if len(modal):
            drop[g.index] |= (budgets != modal.max()).to_numpy()  # a tie: the larger budget
    return out[~drop], sorted(out[drop]["run_dir"])


def outcome_table(diag: pd.DataFrame, scores: pd.DataFrame, permutations: int | None = None,
                  seed: int | None = None) -> pd.DataFrame:
    """Does any event-log count go with how a TERL run ended? For each of
    :data:`OUTCOME_DIAGNOSTICS`, Spearman's rho between it and the run's final return over the
    TERL runs (the paper preset's, variant 'terl') of each task, then pooled over the tasks
    (:func:`terl_ray.analysis.stats.stratified_spearman`: the per-task rho weighted by runs,
    over the tasks where both vary), each with its two-sided stratified permutation p-value
    (:func:`terl_ray.analysis.stats.spearman_test`: the scores shuffled within each task).
    ``p_holm`` is Holm's adjustment over the family of the headline column (the pooled rows,
    or the one task's): five counts tested at once, one would pass at 0.05 by chance about a
    fifth of the time. ``diag``: :func:`diagnostics_table`; ``scores``: run_dir, score and
    short (the report's final returns); runs short of their budget are left out.

    A correlation over runs, not a cause: a run whose b found a good policy early can make
    fewer copies because its B[b] is hard to beat. Within a task (one budget: see
    :func:`outcome_runs`) "b's updates / TD3's" has one denominator, so its rho is that of
    b's updates. Columns :data:`OUTCOME_COLUMNS`:
    ``n_runs`` the TERL runs with the count known, ``n_counted`` those of tasks where both
    vary (NaN rho when none)."""
    from terl_ray.analysis import stats

    permutations = stats.PERMUTATIONS if permutations is None else permutations
    seed = stats.BOOTSTRAP_SEED if seed is None else seed
    d, _ = outcome_runs(diag, scores)
    rows = []
    tasks = list(dict.fromkeys(d["env"]))
    headline = stats.ALL_TASKS if len(tasks) > 1 else (tasks[0] if tasks else None)
    for col in OUTCOME_DIAGNOSTICS:
        known = d[pd.notna(d[col])]
        for task in tasks + ([stats.ALL_TASKS] if len(tasks) > 1 else []):
            g = known if task == stats.ALL_TASKS else known[known["env"] == task]
            if g.empty:
                continue
            rho, p, n = stats.spearman_test(g[col].astype(float), g["score"], g["env"], permutations, seed)
            rows.append({"diagnostic": col, "task": task, "n_runs": len(g), "n_counted": n, "rho": rho,
                         "p": p, "p_holm": float("nan")})
    out = pd.DataFrame(rows, columns=OUTCOME_COLUMNS)
    if not out.empty:
        head = out["task"] == headline
        out.loc[head, "p_holm"] = stats.holm(out.loc[head, "p"].to_numpy(float))
    return out


def copy_split_table(diag: pd.DataFrame, scores: pd.DataFrame, reps: int | None = None,
                     seed: int | None = None) -> pd.DataFrame:
    """Per task, the TERL runs (variant 'terl') whose stage 2 made no copy into b against those
    that made at least one: how many, their mean final return, and P(some > zero), the
    probability that a run with copies ended above a run without (rliable's probability of
    improvement with its 95% stratified-bootstrap CI; NaN where one group is empty, and NaN
    bounds where one has fewer than :data:`MIN_GROUP_FOR_CI` runs).
    Runs that never reached stage 2 are left out. Columns :data:`SPLIT_COLUMNS`."""
    from terl_ray.analysis import stats

    reps = stats.BOOTSTRAP_REPS if reps is None else reps
    seed = stats.BOOTSTRAP_SEED if seed is None else seed
    d, _ = outcome_runs(diag, scores)
    d = d[pd.notna(d["stage2_t"])]
    rows = []
    for task in dict.fromkeys(d["env"]):
        g = d[d["env"] == task]
        zero = g[g["copies"] == 0]["score"].to_numpy(float)
        some = g[g["copies"] > 0]["score"].to_numpy(float)
        p = lo = hi = float("nan")
        if len(zero) and len(some):
            p, lo, hi = stats.improvement_ci(some, zero, reps, seed)
            if min(len(zero), len(some)) < MIN_GROUP_FOR_CI:  # a resample of a few runs is no interval
                lo = hi = float("nan")
        rows.append({"task": task, "n_zero": len(zero), "n_some": len(some),
                     "mean_zero": float(zero.mean()) if len(zero) else float("nan"),
                     "mean_some": float(some.mean()) if len(some) else float("nan"),
                     "p_some": p, "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(rows, columns=SPLIT_COLUMNS)


def _num(v: float, fmt: str) -> str:
    return "–" if v is None or not np.isfinite(v) else fmt.format(v)


def _p(p: float) -> str:
    """'= 0.04', or '< 0.001' below it (a permutation p is never 0)."""
    return "< 0.001" if p < 0.001 else f"= {p:.3f}" if p < 0.01 else f"= {p:.2f}"


def outcome_markdown(outcome: pd.DataFrame, split: pd.DataFrame) -> str:
    """The two tables of :func:`outcome_table` and :func:`copy_split_table` as Markdown."""
    if outcome.empty:
        return "_(no TERL run with an event log and a final return)_\n"
    tasks = list(dict.fromkeys(outcome["task"]))
    lines = ["| diagnostic | " + " | ".join(tasks) + " |", "|---|" + "---:|" * len(tasks)]
    for col, name in OUTCOME_DIAGNOSTICS.items():
        cells = []
        for task in tasks:
            r = outcome[(outcome["diagnostic"] == col) & (outcome["task"] == task)]
            if r.empty:
                cells.append("–")
                continue
            r = r.iloc[0]
            if not np.isfinite(r["rho"]):
                why = ("one run" if int(r["n_runs"]) < 2 else
                       "no task with two runs that vary" if task == "all tasks" else "no rank order: constant")
                cells.append(f"– ({why}, n = {int(r['n_runs'])})")
                continue
            holm = "" if not np.isfinite(r["p_holm"]) else f", Holm {_p(r['p_holm'])}"
            cells.append(f"{r['rho']:+.2f} (p {_p(r['p'])}{holm}; n = {int(r['n_counted'])})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    out = "\n".join(lines) + "\n"
    if not split.empty:
        out += ("\n| task | runs with no stage-2 copy: n, mean final | with copies: n, mean final | "
                "P(with > without) [95% CI] |\n|---|---:|---:|---:|\n")
        for _, r in split.iterrows():
            p = ("–" if not np.isfinite(r["p_some"]) else
                 f"{r['p_some']:.2f} [{_num(r['ci_low'], '{:.2f}')}, {_num(r['ci_high'], '{:.2f}')}]")
            out += (f"| {r['task']} | {int(r['n_zero'])}, {_num(r['mean_zero'], '{:.1f}')} | "
                    f"{int(r['n_some'])}, {_num(r['mean_some'], '{:.1f}')} | {p} |\n")
    return out


def _cell(v: Any, fmt: str = "{:,}") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return "–"
    if fmt in ("{:,}", "{}") and isinstance(v, (float, np.floating)) and float(v).is_integer():
        v = int(v)  # a column with a missing value is float in pandas
    return fmt.format(v)


def _arm(variant: str) -> str:
    """A run's arm for the table when no display names are given: TERL, TD3, or the TERL
    variant's name (an ablation's run must not read as the paper preset's)."""
    return {"terl": "TERL", "td3": "TD3"}.get(variant, f"TERL ({variant})")


def markdown(df: pd.DataFrame, label: Callable[[str], str] = _arm) -> str:
    """The table as Markdown, the columns a reader checks first; ``label`` names each
    run's arm from its variant (the report passes its display names)."""
    if df.empty:
        return "_(no TERL or TD3 run with an event log)_\n"
    lines = ["| environment | arm | seed | stage 2 from t | PSO (stage 1 / 2) | copies into b (first t) | "
             "b changes, final b (since t) | B[b] at the end | updates of b (stage 1) | all updates | "
             "b's share of stage-2 steps | b's updates / TD3's | stage-2 explorer episodes: best, mean |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for _, r in df.iterrows():
        arm = label(str(r["variant"]))
        copies = _cell(r["copies"]) + (f" ({_cell(r['first_copy_t'])})" if r["copies"] else "")
        expl = (f"{_cell(r['explorer_episodes_stage2'])}: {_cell(r['explorer_best_stage2'], '{:.1f}')}, "
                f"{_cell(r['explorer_mean_stage2'], '{:.1f}')}") if r["explorer_episodes_stage2"] else "–"
        lines.append(
            f"| {r['env']} | {arm} | {_cell(r['seed'], '{}')} | {_cell(r['stage2_t'])} | "
            f"{r['pso_stage1']} / {r['pso_stage2']} | {copies} | "
            f"{r['b_changes']}, {_cell(r['b_final'], '{}')} ({_cell(r['b_since_t'])}) | "
            f"{_cell(r['B_b_final'], '{:.1f}')} | {_cell(r['updates_b'])} ({_cell(r['updates_b_stage1'])}) | "
            f"{_cell(r['updates_total'])} | {_cell(r['b_share_stage2'], '{:.0%}')} | "
            f"{_cell(r['updates_b_vs_td3'], '{:.2f}')} | {expl} |")
    return "\n".join(lines) + "\n"


__all__ = ["ALGORITHMS", "COLUMNS", "COPY_RULES", "OUTCOME_COLUMNS", "OUTCOME_DIAGNOSTICS", "SPLIT_COLUMNS",
           "copy_counts", "copy_rule_table", "copy_split_table", "diagnostics_table", "main", "markdown",
           "outcome_markdown", "outcome_runs", "outcome_table", "run_diagnostics"]


def _unlogged_runs(paths: Sequence[str | Path]) -> list[str]:
    """The TERL/TD3 run folders under ``paths`` without an event log (which
    :func:`diagnostics_table` passes over): the CLI names them."""
    from terl_ray.core.outputs import events_path

    return [str(r) for r in _run_dirs(paths) if events_path(r) is None and run_info(r)["algorithm"] in ALGORITHMS]


def main(argv: list[str] | None = None) -> int:
    """``python -m terl_ray.analysis.diagnostics PATHS [--copies]``: the table on stdout; a
    path without runs, or a run folder that cannot be read, is one line on stderr, exit 2."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m terl_ray.analysis.diagnostics",
                                description="What TERL/TD3 event logs say (Markdown to stdout).")
    p.add_argument("paths", nargs="+", help="run folders or folders of runs")
    p.add_argument("--copies", action="store_true",
                   help="the copies into b each terl.copy_rule makes on each TERL log, instead of the diagnostics")
    args = p.parse_args(argv)
    try:
        if args.copies:
            df = copy_rule_table(*args.paths)
            if df.empty:
                raise NoRunsError(f"no TERL run under {', '.join(args.paths)}: --copies counts the copies into b "
                                  "by replaying TERL's event logs only (leave it out for the TERL/TD3 diagnostics)")
        else:
            df = diagnostics_table(*args.paths)
            for r in _unlogged_runs(args.paths):
                print(f"note: {r}: a TERL/TD3 run without an event log (events.jsonl or events.jsonl.gz), left "
                      "out of the table", file=sys.stderr)
    except (NoRunsError, RepeatedRunError, RunFolderError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.copies:
        print("| environment | variant | seed | run's rule | copies logged | population_best | own_best |")
        print("|---|---|---:|---|---:|---:|---:|")
        for row in df.itertuples():
            print(f"| {row.env} | {row.variant} | {row.seed} | {row.copy_rule} | {row.logged} | "
                  f"{row.population_best} | {row.own_best} |")
    else:
        print(markdown(df), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
