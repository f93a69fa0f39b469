"""Learning check of ``td3.precision``: does the bf16 path still learn as well as float32?

    python benchmarks/learning_check.py                 # 8 seeds x 2 precisions, ~10 min on 2 cores
    python benchmarks/learning_check.py --seeds 3 --steps 5000 --env Pendulum-v1

Runs our TD3 (one individual: the same learner, buffer and test protocol as TERL,
in-process) once per seed and precision, two runs at a time (one per core), and prints
each run's final test return (mean of 5 noise-free episodes at the last step), the mean
and std over seeds per precision, and the mean learner time per update of each
precision (1 torch thread).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def one_run(args: tuple[str, str, int, int]) -> tuple[str, int, float, float]:
    env, precision, seed, steps = args
    import torch

    from terl_ray.algorithms.config import run_config
    from terl_ray.loops.coordinator import run_local

    torch.set_num_threads(1)
    cfg = run_config({"env": env, "total_steps": steps, "seed": seed, "checkpoint_every": 0,
                      "td3": {"learning_starts": 1000, "precision": precision},
                      "terl": {"test_every": 1000, "test_episodes": 5}},
                     algo="td3", **{"terl.pop_size": 1, "terl.ratio": 1.0})
    coord, events = run_local(cfg)
    final = [e for e in events if e["kind"] == "test"][-1]["return_mean"]
    (ind,) = coord.pop.individuals
    per_update = ind.timing["busy_s"] / max(ind.updates_done, 1)  # episodes included: ~1 ms/step
    return precision, seed, float(final), per_update


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="Pendulum-v1")
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    jobs = [(a.env, prec, seed, a.steps) for seed in range(a.seeds) for prec in ("float32", "bf16")]
    t = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as pool:
        results = list(pool.map(one_run, jobs))
    print(f"TD3 (ours) on {a.env}, {a.steps:,} steps, learning from 1,000, {a.seeds} seeds "
          f"({time.perf_counter() - t:.0f} s)")
    print("| precision | final test return per seed | mean +- std | busy time per update |\n|---|---|---|---|")
    for prec in ("float32", "bf16"):
        rows = sorted((s, r, u) for p_, s, r, u in results if p_ == prec)
        finals = [r for _, r, _ in rows]
        print(f"| {prec} | {', '.join(f'{r:.0f}' for r in finals)} | {statistics.mean(finals):.0f} +- "
              f"{statistics.pstdev(finals):.0f} | {1e3 * statistics.mean(u for *_, u in rows):.2f} ms |")


if __name__ == "__main__":
    main()
