"""The table of the ERL actor check (docs/erl-family.md, "The actors of ERL and PDERL").

    python scripts/erl_actor_table.py [results/erl-actor-100k/Hopper-v5]

Reads every ``<algo>-<actor>-s<seed>/`` run folder there (summary.json, tests.csv) and
prints, per run and per actor: the final test of the champion (the method's score), its
best test, the RL agent's own return at the last test (tests.csv's ``rl_return``, recorded,
never the score) and the environment steps; per actor the mean and the sample std (n - 1)
over its seeds, the IQM with a 95% stratified-bootstrap interval (rliable, through
``terl_ray.analysis.stats``, as the report), and the probability that the authors' actor beats TD3's on the final
return, P(authors > td3), with its interval.
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

import numpy as np


def runs(root: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for d in sorted(root.iterdir()):
        m = re.fullmatch(r"(\w+)-(td3|authors)-s(\d+)", d.name)
        if not m or not (d / "summary.json").is_file():
            continue
        s = json.loads((d / "summary.json").read_text())
        with open(d / "tests.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        rl = rows[-1].get("rl_return") if rows else None
        out.setdefault(f"{m[1]} {m[2]}", []).append({
            "seed": int(m[3]), "final": float(s["final_return"]), "best": float(s["best_return"]),
            "rl": float(rl) if rl not in (None, "") else float("nan"), "steps": int(s["total_steps"])})
    return out


def main(argv: list[str]) -> int:
    root = Path(argv[0] if argv else "results/erl-actor-100k/Hopper-v5")
    if not root.is_dir():
        print(f"error: {root} is not a folder of runs (scripts/check_erl_actor.sh writes them)", file=sys.stderr)
        return 2
    arms = runs(root)
    print("| arm | seed | final test (champion) | best test | RL agent at the last test | env steps |")
    print("|---|---:|---:|---:|---:|---:|")
    for arm, rs in arms.items():
        for r in sorted(rs, key=lambda r: r["seed"]):
            print(f"| {arm} | {r['seed']} | {r['final']:.1f} | {r['best']:.1f} | {r['rl']:.1f} | {r['steps']:,} |")
    print()
    print("| arm | n | final: mean ± sample std | best: mean ± sample std | RL agent: mean ± sample std |")
    print("|---|---:|---:|---:|---:|")
    for arm, rs in arms.items():
        cells = []
        for k in ("final", "best", "rl"):
            x = np.array([r[k] for r in rs])
            sd = x.std(ddof=1) if len(x) > 1 else float("nan")
            cells.append(f"{x.mean():.1f} ± {sd:.1f}")
        print(f"| {arm} | {len(rs)} | " + " | ".join(cells) + " |")
    names = list(arms)
    if len(names) == 2 and all(len(v) > 1 for v in arms.values()):
        from terl_ray.analysis.stats import BOOTSTRAP_REPS, improvement_ci, improvement_test, iqm_ci

        scores = {a: np.array([[r["final"]] for r in arms[a]]) for a in names}
        print()
        for a in names:
            m, lo, hi = iqm_ci(scores[a])
            print(f"IQM final {a}: {m:.1f} [{lo:.1f}, {hi:.1f}]")
        a, b = sorted(names, key=lambda n: "td3" in n)  # the authors' actor first
        p, lo, hi = improvement_ci(scores[a], scores[b])
        print(f"P({a} > {b}) on the final return: {p:.2f} [{lo:.2f}, {hi:.2f}] "
              f"(rliable, {BOOTSTRAP_REPS} bootstrap resamples); permutation p = "
              f"{improvement_test(scores[a].T, scores[b].T):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
