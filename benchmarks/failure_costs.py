"""What each failure path costs: steps redone and seconds to recover, on a small run.

    python benchmarks/failure_costs.py        # ~3 min on 2 cores; prints one table

Pendulum-v1, n = 3, 32-32 networks, sequential schedule, 6,000 steps, a checkpoint every
1,200 steps. Each row breaks one run at a fixed event (terl_ray.core.faults) and measures:
``redone`` = environment steps the run collects twice (after the last checkpoint, or the
retried episode), ``recover_s`` = wall seconds from the failure to the run being back at
the step where it failed (for stops: until the process has exited with its checkpoint).
Not a test: numbers depend on the machine and its load.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CFG = {
    "env": "Pendulum-v1", "total_steps": 6000, "seed": 3, "checkpoint_every": 1200, "schedule": "sequential",
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32},
    "terl": {"pop_size": 3, "test_every": 600, "test_episodes": 2},
}

KILL = """
import os, signal, sys
from terl_ray.core.faults import SignalOnEvent
from terl_ray.run import execute, init_ray, prepare
args, prep = prepare(["--config", sys.argv[1], "--out", sys.argv[2]])
init_ray(None, 2)
execute(prep, progress=False, coordinator_sinks=[SignalOnEvent(os.getpid(), "evaluation", int(sys.argv[3]),
        int(sys.argv[4]))])
"""


def events(run):
    return [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines() if x.strip()]


def resumed_eval_t(evs):
    """The last evaluation's t after the (last) `resumed` record, 0 before it."""
    kinds = [e["kind"] for e in evs]
    if "resumed" not in kinds:
        return 0
    k = len(kinds) - 1 - kinds[::-1].index("resumed")
    return max((e["t"] for e in evs[k:] if e["kind"] == "evaluation"), default=0)


def stop_and_resume(tmp, signum, nth):
    cfg_path = tmp / f"cfg-{signum}.yaml"
    cfg_path.write_text(yaml.safe_dump(CFG))
    run = tmp / f"run-{signum}"
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", KILL, str(cfg_path), str(run), str(nth), str(signum)],
                       cwd=REPO, capture_output=True, text=True)
    stop_s = time.perf_counter() - t0
    evs = events(run)
    t_fail = [e for e in evs if e["kind"] == "evaluation"][nth - 1]["t"]
    ckpts = sorted((run / "checkpoints").glob("step_*"))
    t_ckpt = int(ckpts[-1].name.split("_")[1])
    t0 = time.perf_counter()
    r = subprocess.Popen([sys.executable, "-m", "terl_ray.run", "--resume", str(run), "--no-progress"], cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    back_s = None
    while r.poll() is None:
        time.sleep(0.2)
        if back_s is None and (resumed_eval_t(events(run)) >= t_fail or t_ckpt >= t_fail):
            back_s = time.perf_counter() - t0
    return {"rc_stop": p.returncode, "t_fail": t_fail, "t_checkpoint": t_ckpt,
            "redone": max(0, t_fail - t_ckpt) if signum == signal.SIGKILL else 0,
            "stop_s": round(stop_s, 1), "resume_back_s": None if back_s is None else round(back_s, 1),
            "rc_resume": r.returncode}


def individual_lost(tmp):
    """Kill individual 1's process mid-run (in-process Ray): the restore event's numbers."""
    import ray

    from terl_ray.service.actors import start_coordinator
    from terl_ray.algorithms.config import run_config

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        cfg = run_config(CFG, checkpoint_every=2400)  # the kill comes an iteration after it
        run = tmp / "run-kill-ind"
        run.mkdir()
        coord = start_coordinator(cfg, run)
        evs = []
        while not any(e["kind"] == "checkpoint" for e in evs):
            evs += ray.get(coord.run_iteration.remote())
        evs += ray.get(coord.run_iteration.remote())  # train past the checkpoint
        os.kill(ray.get(coord.individual_pids.remote())[1], signal.SIGKILL)
        while not any(e["kind"] == "restore" for e in evs):
            evs += ray.get(coord.run_iteration.remote())
        (r,) = [e for e in evs if e["kind"] == "restore"]
        ray.get(coord.shutdown.remote())
        return r
    finally:
        ray.shutdown()


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = {}
        # Evaluation 15 = iteration 2, slot 2 (t = 2,400 + 3 episodes): after the checkpoint at 2,400.
        rows["SIGTERM mid-iteration"] = stop_and_resume(tmp, signal.SIGTERM, 15)
        rows["SIGKILL of the driver mid-iteration"] = stop_and_resume(tmp, signal.SIGKILL, 15)
        lost = individual_lost(tmp)
    print(f"{'failure':40s} {'t_fail':>7s} {'ckpt_t':>7s} {'redone':>7s} {'stop_s':>7s} {'back_s':>7s}")
    for k, r in rows.items():
        print(f"{k:40s} {r['t_fail']:7d} {r['t_checkpoint']:7d} {r['redone']:7d} {r['stop_s']:7.1f} "
              f"{r['resume_back_s'] if r['resume_back_s'] is not None else float('nan'):7.1f}")
    print(f"individual process killed: restored from t={lost['restored_from_t']} at t={lost['t']}, "
          f"{lost['lost_updates']} updates lost, {lost['retried_steps']} steps re-collected, "
          f"recovery {lost['recovery_s']} s (detection to a running replacement with its state)")
    print("(stop_s: the stopped process's whole life, Ray start included; back_s: from the --resume command "
          "to the step where it failed, Ray start included)")


if __name__ == "__main__":
    main()
