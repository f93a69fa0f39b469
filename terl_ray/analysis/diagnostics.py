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

from terl_ray.analysis.results import _run_dirs, run_info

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


__all__ = ["ALGORITHMS", "COLUMNS", "diagnostics_table", "markdown", "run_diagnostics"]
