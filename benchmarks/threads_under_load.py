"""Does a 2-thread TD3 update survive a busy machine? Threads x OpenMP wait policy.

    python benchmarks/threads_under_load.py [--busy 1] [--rounds 3] [--updates 200]

Each variant runs in a fresh process (OpenMP reads ``OMP_WAIT_POLICY`` when torch loads):
1 or 2 torch threads, OpenMP's default wait policy (threads spin between parallel
regions, libgomp: up to ``GOMP_SPINCOUNT`` = 300,000 spins, then sleep), ``PASSIVE``
(they sleep at once), or a shorter spin (``GOMP_SPINCOUNT``). ``--busy N`` starts N processes that spin a core
each for the whole benchmark, the way another run or a test suite competes for the CPUs.
Printed: milliseconds per update (batch 256, 256-256, Hopper-v5 sizes), median over
rounds, variants interleaved round by round, and the load average.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import sys, time, json
import numpy as np, torch
sys.path.insert(0, {root!r})
torch.set_num_threads({threads})
from terl_ray.core.config import TD3Config
from terl_ray.core.td3 import TD3Learner
obs, act, B, k = 11, 3, 256, 20
L = TD3Learner(obs, act, [-1.0] * act, [1.0] * act, TD3Config(torch_threads={threads}), seed=0)
rng = np.random.default_rng(0)
def batches():
    return {{"obs": rng.standard_normal((k, B, obs), dtype=np.float32),
             "act": rng.uniform(-1, 1, (k, B, act)).astype(np.float32),
             "rew": rng.standard_normal((k, B, 1)).astype(np.float32),
             "next_obs": rng.standard_normal((k, B, obs), dtype=np.float32),
             "term": np.zeros((k, B, 1), np.float32)}}
L.updates(batches())
n, t0 = 0, time.perf_counter()
while n < {updates}:
    n += L.updates(batches())
print(json.dumps((time.perf_counter() - t0) / n * 1e3))
"""


def spin() -> None:
    while True:
        pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--busy", type=int, default=1, help="spinning processes beside the benchmark")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--updates", type=int, default=200)
    args = p.parse_args(argv)
    variants = [(1, "default"), (1, "PASSIVE"), (2, "default"), (2, "PASSIVE"),
                (2, "GOMP_SPINCOUNT=1000"), (2, "GOMP_SPINCOUNT=10000"), (2, "GOMP_SPINCOUNT=100000")]
    spinners = [mp.Process(target=spin, daemon=True) for _ in range(args.busy)]
    for s in spinners:
        s.start()
    res: dict[tuple[int, str], list[float]] = {v: [] for v in variants}
    loads = [os.getloadavg()[0]]
    try:
        for _ in range(args.rounds):
            for t, w in variants:
                env = dict(os.environ)
                env.pop("OMP_WAIT_POLICY", None)
                env.pop("GOMP_SPINCOUNT", None)
                if "=" in w:
                    key, _, value = w.partition("=")
                    env[key] = value
                elif w != "default":
                    env["OMP_WAIT_POLICY"] = w
                code = CHILD.format(root=str(ROOT), threads=t, updates=args.updates)
                out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
                res[(t, w)].append(json.loads(out.stdout.strip().splitlines()[-1]))
            loads.append(os.getloadavg()[0])
    finally:
        for s in spinners:
            s.terminate()
    print(f"{os.cpu_count()} CPUs, {args.busy} spinning process(es), load average {min(loads):.1f}-{max(loads):.1f}")
    print("| torch threads | OpenMP wait setting | ms per update (median) | all rounds |")
    print("|---|---|---|---|")
    for (t, w), xs in res.items():
        print(f"| {t} | {w} | {statistics.median(xs):.2f} | {', '.join(f'{x:.2f}' for x in xs)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
