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
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from terl_ray.analysis.results import _run_dirs, run_info
from terl_ray.algorithms.config import COPY_RULES  # the two readings of the stage-2 copy (docs/algorithm.md)

#: The algorithms whose event log has Algorithm 1's records (TD3 is TERL with n = 1).
ALGORITHMS = ("terl", "td3")

#: Columns of :func:`diagnostics_table`, in order.
COLUMNS = ["env", "algorithm", "variant", "seed", "pop_size", "last_t", "stage2_t", "pso_stage1", "pso_stage2",
           "copies", "first_copy_t", "b_changes", "b_final", "b_since_t", "B_b_final", "updates_b",
           "updates_b_stage1", "updates_total", "explorer_episodes_stage2", "explorer_best_stage2",
           "explorer_mean_stage2", "run_dir"]


def run_diagnostics(run_dir: str | Path) -> dict[str, Any] | None:
    """One run's counts from its event log, or None when the folder has no event log or the
    run is not TERL/TD3 (the ERL family logs generations, not Algorithm 1's records).

    Keys (:data:`COLUMNS`): ``stage2_t`` the t of the stage switch (None if it never came);
    ``pso_stage1`` / ``pso_stage2`` PSO updates per stage; ``copies`` explorer episodes
    copied into b (line 21) and ``first_copy_t``; ``b_changes`` how often the best
    individual changed after the first evaluation, ``b_final`` the last one and
    ``b_since_t`` the t from which it held; ``B_b_final`` its best-ever fitness at the end;
    ``updates_b`` / ``updates_b_stage1`` / ``updates_total`` gradient updates (of the final
    b, of it during stage 1, of all individuals); ``explorer_*_stage2`` the episodes of
    individuals other than b in stage 2 (count, best and mean fitness).
    """
    from terl_ray.core.outputs import events_path, read_events

    p = Path(run_dir)
    ev_path = events_path(p)
    if ev_path is None:
        return None
    info = run_info(p)
    if info["algorithm"] not in ALGORITHMS:
        return None
    recs = read_events(ev_path)
    n = max([len(r["B"]) for r in recs if r.get("kind") == "evaluation" and "B" in r] or [0])
    if not n:
        n = 1 if math.isnan(info["pop_size"]) else int(info["pop_size"])
    updates = [0] * n
    updates_s1 = [0] * n
    pso = {1: 0, 2: 0}
    copies: list[int] = []
    b_hist: list[tuple[int, int]] = []  # (t, b) each time b changed, from the first evaluation
    explorers: list[float] = []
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
            if int(rec.get("stage", 1)) == 2 and int(rec["individual"]) != b:
                explorers.append(float(rec["fitness"]))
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
        "updates_total": sum(updates),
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
    env, seed, the run's own rule, copies logged, copies under each rule, run_dir."""
    from terl_ray.core.outputs import events_path, read_events

    rows = []
    for r in _run_dirs(paths):
        info = run_info(r)
        ev_path = events_path(Path(r))
        if info["algorithm"] != "terl" or ev_path is None:
            continue
        cfg = yaml.safe_load((Path(r) / "config.yaml").read_text()) or {}
        rule = (cfg.get("terl") or {}).get("copy_rule", "population_best")
        c = copy_counts(read_events(ev_path), rule)
        rows.append({"env": info["env"], "seed": info["seed"], "variant": info["variant"], "copy_rule": rule,
                     "logged": c["logged"], "population_best": c["population_best"], "own_best": c["own_best"],
                     "run_dir": str(r)})
    cols = ["env", "seed", "variant", "copy_rule", "logged", "population_best", "own_best", "run_dir"]
    df = pd.DataFrame(rows, columns=cols)
    return df.sort_values(["env", "variant", "seed"], kind="stable").reset_index(drop=True) if len(df) else df


def diagnostics_table(*paths: str | Path) -> pd.DataFrame:
    """:func:`run_diagnostics` of every TERL/TD3 run under ``paths`` (run or experiment
    folders), one row per run, sorted by environment, algorithm and seed; empty (with
    :data:`COLUMNS`) when none has an event log."""
    rows = [d for d in (run_diagnostics(r) for r in _run_dirs(paths)) if d is not None]
    df = pd.DataFrame(rows, columns=COLUMNS)
    if df.empty:
        return df
    df["seed"] = df["seed"].astype("Int64")
    return df.sort_values(["env", "algorithm", "seed", "run_dir"], kind="stable").reset_index(drop=True)


def _cell(v: Any, fmt: str = "{:,}") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return "–"
    if fmt in ("{:,}", "{}") and isinstance(v, (float, np.floating)) and float(v).is_integer():
        v = int(v)  # a column with a missing value is float in pandas
    return fmt.format(v)


def markdown(df: pd.DataFrame) -> str:
    """The table as Markdown, the columns a reader checks first."""
    if df.empty:
        return "_(no TERL or TD3 run with an event log)_\n"
    lines = ["| environment | arm | seed | stage 2 from t | PSO (stage 1 / 2) | copies into b (first t) | "
             "b changes, final b (since t) | B[b] at the end | updates of b (stage 1) | all updates | "
             "stage-2 explorer episodes: best, mean |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for _, r in df.iterrows():
        arm = "TERL" if r["algorithm"] == "terl" else "TD3"
        copies = _cell(r["copies"]) + (f" ({_cell(r['first_copy_t'])})" if r["copies"] else "")
        expl = (f"{_cell(r['explorer_episodes_stage2'])}: {_cell(r['explorer_best_stage2'], '{:.1f}')}, "
                f"{_cell(r['explorer_mean_stage2'], '{:.1f}')}") if r["explorer_episodes_stage2"] else "–"
        lines.append(
            f"| {r['env']} | {arm} | {_cell(r['seed'], '{}')} | {_cell(r['stage2_t'])} | "
            f"{r['pso_stage1']} / {r['pso_stage2']} | {copies} | "
            f"{r['b_changes']}, {_cell(r['b_final'], '{}')} ({_cell(r['b_since_t'])}) | "
            f"{_cell(r['B_b_final'], '{:.1f}')} | {_cell(r['updates_b'])} ({_cell(r['updates_b_stage1'])}) | "
            f"{_cell(r['updates_total'])} | {expl} |")
    return "\n".join(lines) + "\n"


__all__ = ["ALGORITHMS", "COLUMNS", "COPY_RULES", "copy_counts", "copy_rule_table", "diagnostics_table", "main", "markdown",
           "run_diagnostics"]


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m terl_ray.analysis.diagnostics",
                                description="What TERL/TD3 event logs say (Markdown to stdout).")
    p.add_argument("paths", nargs="+", help="run folders or folders of runs")
    p.add_argument("--copies", action="store_true",
                   help="the copies into b each terl.copy_rule makes on each TERL log, instead of the diagnostics")
    args = p.parse_args(argv)
    if args.copies:
        df = copy_rule_table(*args.paths)
        print("| environment | variant | seed | run's rule | copies logged | population_best | own_best |")
        print("|---|---|---:|---|---:|---:|---:|")
        for row in df.itertuples():
            print(f"| {row.env} | {row.variant} | {row.seed} | {row.copy_rule} | {row.logged} | "
                  f"{row.population_best} | {row.own_best} |")
    else:
        print(markdown(diagnostics_table(*args.paths)), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
