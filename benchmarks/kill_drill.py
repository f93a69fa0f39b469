"""A randomized kill drill: SIGKILL a run at random moments, resume it every time, and
check that it ends exactly as a straight run of the same seed.

    python benchmarks/kill_drill.py                       # the five methods, 10 kills each
    python benchmarks/kill_drill.py --methods erl --kills 10 --seed 7   # replay one drill

Per method, one short Pendulum-v1 run (2,400 steps, 32-32 nets, a checkpoint
every generation or iteration) runs in-process (``execute(..., local=True)``: the code of
a Ray run without Ray, so a run is deterministic) in a child process. Kill ``k`` of
``--kills`` is armed at a step count ``T_k`` (sorted uniform draws over the budget) plus a
delay ``D_k`` (uniform in [0, 0.6] s): at the first event with ``t >= T_k`` a timer
sends SIGKILL ``D_k`` seconds later, wherever the run is then (a rollout, a training block,
a checkpoint being written). Then ``--resume`` (a new child) continues from the newest
valid checkpoint, and is killed at the next point; after the last kill it runs to the end.
Both draws come from ``--seed``: a failing drill is replayed with the same seed (the
delay lands at about the same moment, not the same instruction).

Checked at the end, against a straight run of the same config and seed: the same events
(minus wall times and the service's ``checkpoint``/``resumed`` records), the same final
weights of every individual (learner tensors, RNG states, counters), the same method
arrays and the same buffer; and the log replays with the method's checker
(``tests/unit/replay*.py``). Prints one line per kill (the step it was armed at, the last
step logged when it died, the checkpoint resumed from and the steps redone) and one
PASS/FAIL line per method. Exit status 1 if any method fails. Not a test: the default
suite has the deterministic cases (tests/integration/test_erl_family_faults.py).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

_NETS = {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000}
CONFIGS = {
    # n = 2, sequential: 800-step iterations.
    "terl": {"env": "Pendulum-v1", "algo": "terl", "total_steps": 2400, "seed": 3, "checkpoint_every": 800,
             "schedule": "sequential", "td3": _NETS, "terl": {"pop_size": 2, "test_every": 400, "test_episodes": 2}},
    "erl": {"env": "Pendulum-v1", "algo": "erl", "total_steps": 2400, "seed": 2, "checkpoint_every": 800,
            "td3": _NETS, "terl": {"test_every": 600, "test_episodes": 2}, "erl": {"pop_size": 3, "synch_period": 2}},
    "cemrl": {"env": "Pendulum-v1", "algo": "cemrl", "total_steps": 2400, "seed": 2, "checkpoint_every": 800,
              "td3": _NETS, "terl": {"test_every": 600, "test_episodes": 2}, "cemrl": {"pop_size": 4}},
    "pderl": {"env": "Pendulum-v1", "algo": "pderl", "total_steps": 2400, "seed": 2, "checkpoint_every": 800,
              "td3": _NETS, "terl": {"test_every": 600, "test_episodes": 2},
              "pderl": {"pop_size": 3, "synch_period": 2, "genetic_memory": 600, "distil_epochs": 2}},
    "erl-re2": {"env": "Pendulum-v1", "algo": "erl-re2", "total_steps": 2400, "seed": 2, "checkpoint_every": 1000,
                "td3": _NETS, "terl": {"test_every": 600, "test_episodes": 2},
                "erl_re2": {"pop_size": 4, "encoder_sizes": [32, 24], "critic_sizes": [32, 32],
                            "pevfa_sizes": [32, 32], "pr": 8, "batch_size": 32, "train_min_buffer": 500,
                            "time_steps": 50, "synch_period": 2}},
}

CHILD = """
import os, signal, sys, threading
sys.path.insert(0, sys.argv[1])
from terl_ray.run import execute, prepare

class KillAt:
    def __init__(self, t, delay):
        self.t, self.delay, self.armed = int(t), float(delay), False
    def __call__(self, rec):
        if not self.armed and isinstance(rec.get("t"), int) and rec["t"] >= self.t:
            self.armed = True
            print(f"ARMED {rec['t']}", flush=True)
            threading.Timer(self.delay, lambda: os.kill(os.getpid(), signal.SIGKILL)).start()

argv = sys.argv[4:]
_, prep = prepare(argv)
sinks = [] if int(sys.argv[2]) < 0 else [KillAt(sys.argv[2], sys.argv[3])]
execute(prep, progress="off", local=True, coordinator_sinks=sinks, quiet=True)
"""


def _events(run: Path) -> list[dict]:
    from terl_ray.core.outputs import read_events

    return read_events(run / "events.jsonl")


def _algo(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events
            if e["kind"] not in ("checkpoint", "resumed", "restore")]


def _child(args: list[str], kill_t: int, delay: float, timeout: float) -> tuple[int, str]:
    r = subprocess.run([sys.executable, "-c", CHILD, str(REPO), str(kill_t), f"{delay:.3f}", *args],
                       capture_output=True, text=True, timeout=timeout, cwd=REPO)
    return r.returncode, r.stdout + r.stderr


def _same(a, b) -> bool:
    import torch

    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.shape == b.shape and bool(torch.equal(a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _state_differences(c1: Path, c2: Path) -> list[str]:
    """What differs between two checkpoints' saved states (individuals, buffer, method)."""
    import torch

    from terl_ray.core.checkpoints import load_npz

    out = []
    for p in sorted((c1 / "individuals").glob("*.pt")):
        a = torch.load(p, weights_only=True)
        b = torch.load(c2 / "individuals" / p.name, weights_only=True)
        if not _same(a, b):
            out.append(f"individuals/{p.name}")
    for name in ("buffer.npz", "method.npz", "velocities.npz"):
        if (c1 / name).exists() or (c2 / name).exists():
            a, b = load_npz(c1 / name), load_npz(c2 / name)
            if a.keys() != b.keys() or any(not np.array_equal(a[k], b[k]) for k in a):
                out.append(name)
    return out


def _replay(events, cfg) -> None:
    if cfg.algo == "terl":
        from tests.integration.test_service import check_log

        check_log(events, cfg, exact=True)
    else:
        from tests.integration.test_erl_family import replay

        replay(events, cfg)


def drill(method: str, kills: int, seed: int, root: Path, timeout: float) -> bool:
    from terl_ray.core.checkpoints import CheckpointError, choose, step_of
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.config import to_dict
    from terl_ray.core.checkpoints import list_checkpoints

    cfg = run_config(CONFIGS[method])
    rng = np.random.default_rng([seed, sum(map(ord, method))])
    points = np.sort(rng.integers(1, cfg.total_steps, size=kills))
    delays = rng.uniform(0.0, 2.0, size=kills)
    d = root / method
    d.mkdir(parents=True)
    cfg_path = d / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(to_dict(cfg)))
    run = d / "run"
    t0 = time.perf_counter()
    print(f"{method}: {kills} kills at steps {points.tolist()} (+ delays, s {np.round(delays, 2).tolist()}), "
          f"seed {seed}", flush=True)
    redone_total = 0
    n_resumes = n_fresh = 0
    finished_early = False
    for k in range(kills + 1):
        if k == 0:
            args = ["--config", str(cfg_path), "--out", str(run)]
        else:
            log = _events(run)
            last_t = max((e["t"] for e in log if isinstance(e.get("t"), int)), default=0)
            head = f"  kill {k:2d}: armed at t>={points[k - 1]}, +{delays[k - 1]:.2f}s; died with t={last_t} logged; "
            try:
                ckpt = choose(run).ckpt
            except CheckpointError:  # killed before its first checkpoint: nothing to resume
                redone_total += last_t
                n_fresh += 1
                print(head + f"no checkpoint yet: a fresh run, {last_t} steps redone", flush=True)
                shutil.rmtree(run)
                args = ["--config", str(cfg_path), "--out", str(run)]
            else:
                redone = last_t - step_of(ckpt)
                redone_total += redone
                n_resumes += 1
                print(head + f"resume from {ckpt.name}: {redone} steps redone", flush=True)
                args = ["--resume", str(run)]
        if finished_early:
            break
        last = k == kills
        rc, out = _child(args, -1 if last else int(points[k]), 0.0 if last else float(delays[k]), timeout)
        if last:
            if rc != 0:
                print(f"  the last resume failed (rc {rc}):\n{out[-3000:]}")
                return False
        elif rc != -signal.SIGKILL:
            if rc == 0 and (run / "summary.json").exists():
                print(f"  kill {k + 1}: the run finished before its kill point (t>={points[k]}); no more kills")
                finished_early = True
                break
            print(f"  kill {k + 1}: the child ended with rc {rc}, not SIGKILL:\n{out[-3000:]}")
            return False
    straight = d / "straight"
    rc, out = _child(["--config", str(cfg_path), "--out", str(straight)], -1, 0.0, timeout)
    if rc != 0:
        print(f"  the straight run failed (rc {rc}):\n{out[-3000:]}")
        return False
    problems = []
    events = _events(run)
    if _algo(events) != _algo(_events(straight)):
        a, b = _algo(events), _algo(_events(straight))
        i = next((j for j, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        problems.append(f"events differ from the straight run's at algorithm event {i} ({len(a)} vs {len(b)})")
    diff = _state_differences(list_checkpoints(run)[-1], list_checkpoints(straight)[-1])
    if diff:
        problems.append(f"final state differs: {', '.join(diff)}")
    try:
        _replay(events, cfg)
    except Exception as exc:  # noqa: BLE001 - report any checker failure
        problems.append(f"the checker refused the log: {str(exc).splitlines()[0][:200]}")
    wall = time.perf_counter() - t0
    verdict = "PASS" if not problems else "FAIL: " + "; ".join(problems)
    print(f"{method}: {verdict} ({n_resumes} resumes and {n_fresh} fresh starts, {redone_total} steps redone in all over a "
          f"{cfg.total_steps}-step run, {wall:.0f} s)", flush=True)
    return not problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--methods", default=",".join(CONFIGS), help=f"comma-separated, of {', '.join(CONFIGS)}")
    p.add_argument("--kills", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="folder for the runs (default: a temporary one, removed after a PASS)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per child process")
    args = p.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in CONFIGS]
    if unknown:
        p.error(f"unknown method {unknown[0]!r}: use {', '.join(CONFIGS)}")
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="terl_kill_drill_"))
    root.mkdir(parents=True, exist_ok=True)
    ok = {m: drill(m, args.kills, args.seed, root, args.timeout) for m in methods}
    print("RESULT " + json.dumps({m: "PASS" if v else "FAIL" for m, v in ok.items()}), flush=True)
    if all(ok.values()) and not args.out:
        shutil.rmtree(root, ignore_errors=True)
    elif not all(ok.values()):
        print(f"runs kept in {root}", flush=True)
    return 0 if all(ok.values()) else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
