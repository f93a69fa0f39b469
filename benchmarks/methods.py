"""Every method on one harness, side by side: speed, memory and final test return.

    # speed: one run at a time (a quiet machine), the issue's protocol
    python benchmarks/methods.py --env Hopper-v5 --steps 20000 --algos terl td3 erl cemrl
    # returns: seeds 0-2 on Pendulum-v1, two runs at a time (timings are not the point)
    python benchmarks/methods.py --env Pendulum-v1 --steps 20000 --seeds 0 1 2 --jobs 2 \
        --set resources.stage2_threads=1 --set td3:resources.cpus_per_individual=1

Each run is ``python -m terl_ray.run --preset paper --algo A --env E --total-steps N
--seed S --set td3.learning_starts=L`` in its own process (its own local Ray), so a run
is what a user gets from the CLI: Ray's start, the shipped resources and threads. Printed
per run: wall seconds, environment steps per second (``summary.json``: steps / wall,
Ray's start included), the final test return, and the peak RSS of the run's processes
(driver, coordinator, buffer and every individual, summed; Ray's own daemons left out),
then per method the median steps/s and the mean +- std of the final return over seeds.
The 1-minute load average is printed before and after each run: a timing is only worth
its load. Run folders go under ``--out`` (default ``/tmp/terl-methods``; replaced).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one_run(algo: str, env: str, steps: int, seed: int, learning_starts: int, out: Path,
            extra: list[str]) -> dict:
    run_dir = out / f"{env}-{algo}-s{seed}"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    cmd = [sys.executable, "-m", "terl_ray.run", "--preset", "paper", "--algo", algo, "--env", env,
           "--total-steps", str(steps), "--seed", str(seed), "--set", f"td3.learning_starts={learning_starts}",
           "--out", str(run_dir), "--no-progress"]
    for s in extra:
        only, sep, field = s.partition(":")
        if not sep or "=" in only:  # no ALGO: prefix (a ':' inside a value is not one)
            cmd += ["--set", s]
        elif only == algo:  # ALGO:FIELD=VALUE applies to that method's runs only
            cmd += ["--set", field]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    row = {"algo": algo, "env": env, "seed": seed, "load_before": round(load0, 2),
           "load_after": round(os.getloadavg()[0], 2), "process_s": round(wall, 1), "rc": proc.returncode}
    if proc.returncode != 0:
        row["error"] = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        return row
    s = json.loads((run_dir / "summary.json").read_text())
    rss = s["perf"]["peak_rss_mib"]
    procs = [rss.get("driver"), rss.get("coordinator"), rss.get("buffer"), *rss.get("individuals", [])]
    row.update({"wall_s": s["wall_s"], "steps": s["total_steps"], "steps_per_s": s["env_steps_per_s"],
                "final_return": s["final_return"], "peak_rss_mib_sum": round(sum(x for x in procs if x), 1),
                "peak_rss_mib_max_individual": max(rss.get("individuals") or [0]),
                "processes": sum(1 for x in procs if x)})
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--algos", nargs="+", default=["terl", "td3", "erl", "cemrl"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--jobs", type=int, default=1, help="runs at a time (1 for timings)")
    p.add_argument("--set", action="append", default=[],
                   help="extra FIELD=VALUE for every run, or ALGO:FIELD=VALUE for one method's runs")
    p.add_argument("--out", default="/tmp/terl-methods")
    p.add_argument("--json", help="also write the rows to this file")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = [(a, s) for s in args.seeds for a in args.algos]
    print(f"{len(todo)} runs, {args.jobs} at a time, {os.cpu_count()} CPUs; "
          f"{args.env}, {args.steps} steps, learning from {args.learning_starts}", flush=True)
    rows: list[dict] = []
    with ThreadPoolExecutor(args.jobs) as pool:
        futs = [pool.submit(one_run, a, args.env, args.steps, s, args.learning_starts, out, args.set) for a, s in todo]
        for f in futs:
            r = f.result()
            rows.append(r)
            print(json.dumps(r), flush=True)
    print()
    print(f"| method | runs | steps/s (median) | final return (mean +- std) | peak RSS, all processes (MiB, median) | load 1-min |")
    print("|---|---|---|---|---|---|")
    for a in args.algos:
        ok = [r for r in rows if r["algo"] == a and r["rc"] == 0]
        if not ok:
            print(f"| {a} | 0 | failed | | | |")
            continue
        rets = [r["final_return"] for r in ok]
        sd = statistics.stdev(rets) if len(rets) > 1 else 0.0
        loads = [r["load_before"] for r in ok] + [r["load_after"] for r in ok]
        print(f"| {a} | {len(ok)} | {statistics.median(r['steps_per_s'] for r in ok):.1f} | "
              f"{statistics.mean(rets):.1f} +- {sd:.1f} | {statistics.median(r['peak_rss_mib_sum'] for r in ok):.0f} | "
              f"{min(loads):.1f}-{max(loads):.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0 if all(r["rc"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
