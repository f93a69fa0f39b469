"""Benchmark suite: prints one table, every row measured side by side in the same run.

    python benchmarks/bench.py                  # everything (about 15 minutes on 2 cores)
    python benchmarks/bench.py --only update    # one section: update | e2e | memory
    python benchmarks/bench.py --steps 20000    # end-to-end budget (default 10,000)

Rows:
- the float32 matmul rate of this CPU (256x256x256, 1 thread) and the floor it sets for
  one TD3 update: the update's matrix FLOPs (counted by torch's FlopCounterMode on the
  real update) divided by that rate;
- one TD3 update at batch 256, 256-256 networks, Hopper-v5 sizes (11 obs, 3 actions):
  ours in each ``td3.precision`` ('float32', 'bf16'; batches sampled from our buffer
  included) vs Stable-Baselines3's ``TD3.train`` (which samples from its own buffer), at
  1 and 2 torch threads. The matmul block of the floor, our precisions and SB3 run
  interleaved round by round (so they share the machine's load) and each row is the
  median of 15 rounds, in wall time and in this process's CPU time (which leaves out
  waits for a core on a shared machine);
- end to end, environment steps per second over the same budget on Hopper-v5, learning
  from 1,000 steps: our TD3, TERL n = 5 in both schedules (on a local Ray with 2 CPUs)
  and Stable-Baselines3 TD3; TERL's share of wall time in Ray calls and waits;
- peak memory (RSS): one individual actor, the buffer actor holding 1e6 Hopper
  transitions, and the driver.

Stable-Baselines3 is a benchmark-only extra (``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from terl_ray.buffer import ReplayBuffer  # noqa: E402
from terl_ray.config import TD3Config, run_config  # noqa: E402
from terl_ray.td3 import TD3Learner  # noqa: E402

OBS, ACT, B = 11, 3, 256
ROWS: list[tuple[str, str, str]] = []


def row(name: str, value: str, note: str = "") -> None:
    ROWS.append((name, value, note))
    print(f"  {name:58s} {value:>14s}  {note}", flush=True)


def filled_buffer(n: int = 50_000, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(OBS, ACT, 1_000_000)
    buf.add_episode({
        "obs": rng.standard_normal((n, OBS), dtype=np.float32),
        "act": rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
        "rew": rng.standard_normal((n, 1), dtype=np.float32),
        "next_obs": rng.standard_normal((n, OBS), dtype=np.float32),
        "term": (rng.random((n, 1)) < 0.01).astype(np.float32),
    })
    return buf


def interleaved(fns: dict, repeats: int) -> dict[str, tuple[float, float]]:
    """Run each block once per round, in turn (A, B, C, A, B, C, ...), so that all rows see
    the same load on a shared machine. Returns name -> (median wall s, median CPU s) per
    block; CPU is this process's CPU time (all threads), so it leaves out the time the
    process waited for a core."""
    for fn in fns.values():
        fn()
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            w, c = time.perf_counter(), time.process_time()
            fn()
            cpu[k].append(time.process_time() - c)
            wall[k].append(time.perf_counter() - w)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in fns}


def update_flops(learner: TD3Learner, batch: dict) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    one = {k: v[:2] for k, v in batch.items()}  # two updates: one with, one without actor step
    with FlopCounterMode(display=False) as fc:
        learner.updates(one)
    return fc.get_total_flops() // 2


PRECISIONS = ("float32", "bf16")


def bench_update() -> None:
    """One update: our learner in each td3.precision, SB3, and the float32 matmul block that
    sets the floor, all interleaved round by round."""
    print("one TD3 update (batch 256, 256-256, Hopper-v5 sizes)", flush=True)
    buf = filled_buffer()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        ours = {p: TD3Learner(OBS, ACT, [-1.0] * ACT, [1.0] * ACT,
                              TD3Config(torch_threads=threads, precision=p), seed=0) for p in PRECISIONS}
        flops = update_flops(ours["float32"], buf.sample_many(2, B, seed=1))
        a, b = torch.randn(256, 256), torch.randn(256, 256)
        n_mm, k = 100, 30
        seeds = iter(range(10**6))

        def matmuls():
            for _ in range(n_mm):
                a @ b

        def block(learner):  # sampling included, as SB3's train samples from its buffer
            return lambda: learner.updates(buf.sample_many(k, B, seed=next(seeds)))

        fns = {"matmul": matmuls, **{p: block(learner) for p, learner in ours.items()}}
        sb3 = sb3_model(threads)
        if sb3 is not None:
            fns["sb3"] = lambda: sb3.train(gradient_steps=k, batch_size=B)
        res = interleaved(fns, repeats=15)
        per = {name: (w / k, c / k) for name, (w, c) in res.items() if name != "matmul"}
        rate_w, rate_c = (2 * 256**3 * n_mm / t for t in res["matmul"])
        floor_w, floor_c = flops / rate_w, flops / rate_c
        if threads == 1:
            row("float32 matmul rate, 256^3, 1 thread", f"{rate_w / 1e9:.1f} GFLOP/s",
                f"(CPU time: {rate_c / 1e9:.1f})")
            row("matrix FLOPs of one update (FlopCounterMode)", f"{flops / 1e9:.3f} GFLOP")
        row(f"floor of one update at {threads} thread(s)", f"{floor_w * 1e3:.2f} ms",
            f"({rate_w / 1e9:.0f} GFLOP/s; CPU time {floor_c * 1e3:.2f} ms)")
        t32 = per["float32"][0]
        for p in PRECISIONS:
            w, c = per[p]
            note = f"{w / floor_w:.2f}x floor (CPU time {c * 1e3:.2f} ms, {c / floor_c:.2f}x)"
            if p != "float32":
                note += f"; {w / t32:.2f}x float32 (CPU time {c / per['float32'][1]:.2f}x)"
            row(f"ours td3.precision={p}: one update, {threads} thread(s)", f"{w * 1e3:.2f} ms", note)
        if "sb3" in per:
            w, c = per["sb3"]
            row(f"SB3 TD3.train: one update, {threads} thread(s)", f"{w * 1e3:.2f} ms",
                f"ours (float32) is {w / t32:.2f}x faster (CPU time {per['sb3'][1] / per['float32'][1]:.2f}x)")
    torch.set_num_threads(1)


def _sb3_env():
    import gymnasium as gym

    return gym.make("Hopper-v5")


def sb3_model(threads: int):
    """SB3's TD3 with its replay buffer filled like ours, or None (row 'skipped')."""
    try:
        from stable_baselines3 import TD3 as SB3TD3
    except ImportError:
        row("SB3 TD3", "skipped", "pip install -e .[bench]")
        return None
    torch.set_num_threads(threads)
    model = SB3TD3("MlpPolicy", _sb3_env(), policy_kwargs={"net_arch": [256, 256]}, batch_size=B,
                   learning_starts=0, device="cpu", seed=0, verbose=0)
    rng = np.random.default_rng(0)
    rb = model.replay_buffer
    for _ in range(50_000):
        rb.add(rng.standard_normal((1, OBS)).astype(np.float32), rng.standard_normal((1, OBS)).astype(np.float32),
               rng.uniform(-1, 1, (1, ACT)).astype(np.float32), rng.standard_normal(1).astype(np.float32),
               np.zeros(1, dtype=bool), [{}])
    model._logger = __import__("stable_baselines3.common.logger", fromlist=["x"]).configure(None, [""])
    return model


# --------------------------------------------------------------------------- end to end


def e2e(steps: int) -> None:
    print(f"end to end on Hopper-v5, {steps:,} steps, learning from 1,000", flush=True)
    import ray

    from terl_ray.coordinator import run_local
    from terl_ray.run import Prepared, execute, init_ray

    common = {"env": "Hopper-v5", "total_steps": steps, "checkpoint_every": 0,
              "td3": {"learning_starts": 1000}, "terl": {"test_every": steps}}
    # Our TD3: one individual, in-process (the same learner and buffer as TERL).
    cfg = run_config(common, algo="td3", **{"terl.pop_size": 1, "terl.ratio": 1.0})
    torch.set_num_threads(1)
    t = time.perf_counter()
    run_local(cfg)
    ours = steps / (time.perf_counter() - t)
    row("our TD3 (in-process), env steps/s", f"{ours:.1f}")
    init_ray(None, 2)
    shares = {}
    for schedule in ("sequential", "parallel"):
        cfg = run_config(common, schedule=schedule)
        out = Path(tempfile.mkdtemp(prefix=f"bench_{schedule}_"))
        t = time.perf_counter()
        summary = execute(Prepared(cfg, out, None, 0), progress=False)
        sps = steps / (time.perf_counter() - t)
        shares[schedule] = summary["perf"]["ray_share"]
        row(f"TERL n=5 {schedule} (Ray, 2 CPUs), env steps/s", f"{sps:.1f}",
            f"{sps / ours:.2f}x our TD3; Ray share {100 * shares[schedule]:.1f}%")
    ray.shutdown()
    try:
        from stable_baselines3 import TD3 as SB3TD3
    except ImportError:
        row("SB3 TD3 end to end", "skipped", "pip install -e .[bench]")
        return
    torch.set_num_threads(1)
    model = SB3TD3("MlpPolicy", _sb3_env(), policy_kwargs={"net_arch": [256, 256]}, batch_size=B,
                   learning_starts=1000, device="cpu", seed=0, verbose=0,
                   action_noise=__import__("stable_baselines3.common.noise", fromlist=["x"]).NormalActionNoise(
                       np.zeros(ACT), 0.1 * np.ones(ACT)))
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    sb3 = steps / (time.perf_counter() - t)
    row("SB3 TD3 (train_freq 1 step, 1 thread), env steps/s", f"{sb3:.1f}", f"our TD3 is {ours / sb3:.2f}x")


# --------------------------------------------------------------------------- memory


def memory() -> None:
    print("peak memory (RSS)", flush=True)
    import ray

    from terl_ray.actors import BufferActor, IndividualActor, BufferClient
    from terl_ray.run import init_ray

    init_ray(None, 2)
    cfg = run_config({"env": "Hopper-v5"})

    def rss(actor) -> float:
        return ray.get(actor.__ray_call__.remote(
            lambda self: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))

    buf = BufferActor.remote(OBS, ACT, 1_000_000)
    rng = np.random.default_rng(0)
    for _ in range(100):  # 1e6 transitions in episodes of 10,000
        n = 10_000
        ray.get(buf.add_episode.remote({
            "obs": rng.standard_normal((n, OBS), dtype=np.float32),
            "act": rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
            "rew": rng.standard_normal((n, 1), dtype=np.float32),
            "next_obs": rng.standard_normal((n, OBS), dtype=np.float32),
            "term": np.zeros((n, 1), np.float32)}))
    ind = IndividualActor.remote(0, cfg, BufferClient(buf))
    ray.get(ind.evaluate.remote())
    ray.get(ind.train.remote(1000))
    row("buffer actor, 1e6 Hopper transitions", f"{rss(buf):.0f} MiB",
        f"arrays alone {4 * (2 * OBS + ACT + 2) * 1e6 / 2**20:.0f} MiB")
    row("one individual actor (after 1,000 updates)", f"{rss(ind):.0f} MiB")
    row("driver (this process)", f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    ray.shutdown()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=["update", "e2e", "memory"])
    p.add_argument("--steps", type=int, default=10_000)
    a = p.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, torch {torch.__version__}", flush=True)
    if a.only in (None, "update"):
        bench_update()
    if a.only in (None, "e2e"):
        e2e(a.steps)
    if a.only in (None, "memory"):
        memory()
    gc.collect()
    print("\n| benchmark | value | note |\n|---|---|---|")
    for name, value, note in ROWS:
        print(f"| {name} | {value} | {note} |")


if __name__ == "__main__":
    main()
