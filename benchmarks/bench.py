"""Benchmark suite: prints one table, every row measured side by side in the same run.

    python benchmarks/bench.py                  # everything (about 20 minutes on 2 cores)
    python benchmarks/bench.py --only update    # one section: update | e2e | precision | memory
    python benchmarks/bench.py --steps 20000    # end-to-end budget (default 10,000)

Rows:
- the float32 and the bfloat16 matmul rate of this CPU (256x256x256, 1 thread) and the
  floor each sets for one TD3 update: the update's matrix FLOPs (counted by torch's
  FlopCounterMode on the real update) divided by that rate; each precision's update is
  printed as a ratio to both floors. On a CPU without AMX the bf16 rows run emulated
  (``TERL_BF16_ANY_CPU=1``, labelled so): bf16 is refused there in real runs;
- one TD3 update at batch 256, 256-256 networks, Hopper-v5 sizes (11 obs, 3 actions):
  ours in each ``td3.precision`` ('float32', 'bf16'; batches sampled from our buffer
  included) vs Stable-Baselines3's ``TD3.train`` (which samples from its own buffer), at
  1 and 2 torch threads. The matmul block of the floor, our precisions and SB3 run
  interleaved round by round (so they share the machine's load) and each row is the
  median of 15 rounds, in wall time and in this process's CPU time (which leaves out
  waits for a core on a shared machine);
- end to end, environment steps per second over the same budget on Hopper-v5, learning
  from 1,000 steps: our TD3 and TERL n = 5 in both schedules, each a ``python -m
  terl_ray.run`` process on a local Ray with 2 CPUs (steps/s over the run itself, from
  its summary.json; the process wall with Ray's start is printed beside it), and
  Stable-Baselines3 TD3 at 1 and 2 torch threads; TERL's share of wall time in Ray calls
  and waits (``summary.json["perf"]["ray_share"]``);
- peak memory (RSS, VmHWM): the buffer actor holding 1e6 Hopper transitions, and every
  process of the TERL parallel run above (individuals, buffer, coordinator, driver).

Stable-Baselines3 is a benchmark-only extra (``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from terl_ray.core.buffer import ReplayBuffer  # noqa: E402
from terl_ray.algorithms.config import run_config
from terl_ray.core.config import TD3Config  # noqa: E402
from terl_ray.core.td3 import TD3Learner  # noqa: E402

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


def bf16_label() -> str:
    """'' on a CPU with AMX; else a note, and bf16 allowed for the benchmark (emulated)."""
    from terl_ray.core.td3 import cpu_bf16_units

    amx, what = cpu_bf16_units()
    if amx:
        return ""
    os.environ["TERL_BF16_ANY_CPU"] = "1"
    return f" [emulated: no AMX on {what}]"


def bench_update() -> None:
    """One update: our learner in each td3.precision, SB3, and the float32 matmul block that
    sets the floor, all interleaved round by round."""
    print("one TD3 update (batch 256, 256-256, Hopper-v5 sizes)", flush=True)
    buf = filled_buffer()
    emu = bf16_label()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        ours = {p: TD3Learner(OBS, ACT, [-1.0] * ACT, [1.0] * ACT,
                              TD3Config(torch_threads=threads, precision=p), seed=0) for p in PRECISIONS}
        flops = update_flops(ours["float32"], buf.sample_many(2, B, seed=1))
        a, b = torch.randn(256, 256), torch.randn(256, 256)
        a16, b16 = a.bfloat16(), b.bfloat16()
        n_mm, k = 100, 30
        seeds = iter(range(10**6))

        def matmuls():
            for _ in range(n_mm):
                a @ b

        def matmuls16():
            for _ in range(n_mm):
                a16 @ b16

        def block(learner):  # sampling included, as SB3's train samples from its buffer
            return lambda: learner.updates(buf.sample_many(k, B, seed=next(seeds)))

        fns = {"matmul": matmuls, "matmul16": matmuls16, **{p: block(learner) for p, learner in ours.items()}}
        sb3 = sb3_model(threads)
        if sb3 is not None:
            fns["sb3"] = lambda: sb3.train(gradient_steps=k, batch_size=B)
        res = interleaved(fns, repeats=15)
        per = {name: (w / k, c / k) for name, (w, c) in res.items() if not name.startswith("matmul")}
        rate_w, rate_c = (2 * 256**3 * n_mm / t for t in res["matmul"])
        rate16_w = 2 * 256**3 * n_mm / res["matmul16"][0]
        floor_w, floor_c = flops / rate_w, flops / rate_c
        floor16 = flops / rate16_w
        if threads == 1:
            row("float32 matmul rate, 256^3, 1 thread", f"{rate_w / 1e9:.1f} GFLOP/s",
                f"(CPU time: {rate_c / 1e9:.1f})")
            row("bfloat16 matmul rate, 256^3, 1 thread", f"{rate16_w / 1e9:.1f} GFLOP/s",
                f"{rate16_w / rate_w:.2f}x float32{emu}")
            row("matrix FLOPs of one update (FlopCounterMode)", f"{flops / 1e9:.3f} GFLOP")
        row(f"float32 floor of one update at {threads} thread(s)", f"{floor_w * 1e3:.2f} ms",
            f"({rate_w / 1e9:.0f} GFLOP/s; CPU time {floor_c * 1e3:.2f} ms)")
        row(f"bf16 floor of one update at {threads} thread(s)", f"{floor16 * 1e3:.2f} ms",
            f"({rate16_w / 1e9:.0f} GFLOP/s){emu}")
        t32 = per["float32"][0]
        for p in PRECISIONS:
            w, c = per[p]
            note = (f"{w / floor_w:.2f}x float32 floor, {w / floor16:.2f}x bf16 floor "
                    f"(CPU time {c * 1e3:.2f} ms, {c / floor_c:.2f}x float32 floor)")
            if p != "float32":
                note += f"; {w / t32:.2f}x float32 (CPU time {c / per['float32'][1]:.2f}x){emu}"
                if threads == 1:
                    note += f"; target <= 1.5 ms: {'met' if w <= 1.5e-3 else 'not met'}"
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
    _quiet_logger(model)
    return model


def _quiet_logger(model) -> None:
    """An SB3 logger that writes nothing and leaves no SB3-<date> folder in /tmp."""
    import atexit
    import shutil

    from stable_baselines3.common.logger import configure

    folder = tempfile.mkdtemp(prefix="bench_sb3_log_")
    atexit.register(shutil.rmtree, folder, True)
    model.set_logger(configure(folder, []))


# --------------------------------------------------------------------------- end to end


def _cli_run(out: Path, *args: str) -> tuple[dict, float]:
    """``python -m terl_ray.run ...`` as a user runs it; returns (summary.json, process wall s)."""
    import json
    import subprocess

    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "terl_ray.run", *args, "--out", str(out), "--no-progress"],
                   check=True, stdout=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[1])
    return json.loads((out / "summary.json").read_text()), time.perf_counter() - t


def _sb3_learn(steps: int, threads: int) -> float:
    """SB3 TD3 end to end (its defaults: train_freq 1 step, 1 gradient step per env step,
    Gaussian action noise 0.1 as in TD3), env steps/s of ``learn`` alone."""
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(threads)
    model = SB3TD3("MlpPolicy", _sb3_env(), policy_kwargs={"net_arch": [256, 256]}, batch_size=B,
                   learning_starts=1000, device="cpu", seed=0, verbose=0,
                   action_noise=NormalActionNoise(np.zeros(ACT), 0.1 * np.ones(ACT)))
    _quiet_logger(model)
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    torch.set_num_threads(1)
    return steps / (time.perf_counter() - t)


def e2e_precision(steps: int) -> None:
    """Item 5 of the bf16 work: our TD3 and TERL (paper preset, learning from 1,000) on
    Hopper-v5, float32 against bf16, each a CLI run in its own process, run one after the
    other in this order (TD3 f32, TD3 bf16, TERL f32, TERL bf16); env steps/s from
    summary.json. Skipped on a CPU without AMX (bf16 is refused there)."""
    from terl_ray.core.td3 import cpu_bf16_units

    print(f"float32 vs bf16 end to end on Hopper-v5, {steps:,} steps, learning from 1,000", flush=True)
    amx, what = cpu_bf16_units()
    if not amx:
        row("float32 vs bf16 end to end", "skipped", f"no AMX on {what}: bf16 is refused there")
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_e2e_prec_"))
    common = ["--env", "Hopper-v5", "--total-steps", str(steps), "--preset", "paper",
              "--set", "td3.learning_starts=1000", "--set", "checkpoint_every=0", "--num-cpus", "2"]
    for algo in ("td3", "terl"):
        rate = {}
        for p in PRECISIONS:
            s, wall = _cli_run(tmp / f"{algo}-{p}", "--algo", algo, *common, "--set", f"td3.precision={p}")
            rate[p] = s["env_steps_per_s"]
            row(f"{algo} td3.precision={p}, env steps/s", f"{rate[p]:.1f}", f"process wall {wall:.0f} s")
        target = 2.5 if algo == "td3" else 2.0
        row(f"{algo}: bf16 / float32 env steps/s", f"{rate['bf16'] / rate['float32']:.2f}x", f"target >= {target}x")


#: Filled in by e2e() from the TERL run's summary.json, printed by memory().
RUN_RSS: dict = {}


def e2e(steps: int) -> None:
    """Env steps/s over the same budget: runs of our CLI (each in its own process, on a
    local Ray with 2 CPUs; steps/s over the run, without Ray's start) and SB3's TD3."""
    print(f"end to end on Hopper-v5, {steps:,} steps, learning from 1,000", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_e2e_"))
    print(f"  (run folders in {tmp})", flush=True)
    common = ["--env", "Hopper-v5", "--total-steps", str(steps), "--set", "td3.learning_starts=1000",
              "--set", f"terl.test_every={steps}", "--set", "checkpoint_every=0", "--num-cpus", "2"]
    rates = {}
    s, wall = _cli_run(tmp / "td3", "--algo", "td3", *common)
    rates["td3"] = s["env_steps_per_s"]
    row("our TD3 (python -m terl_ray.run --algo td3), env steps/s", f"{rates['td3']:.1f}",
        f"process wall with Ray start {wall:.0f} s")
    for schedule in ("sequential", "parallel"):
        s, wall = _cli_run(tmp / schedule, *common, "--schedule", schedule)
        rates[schedule] = s["env_steps_per_s"]
        perf = s["perf"]
        row(f"TERL n=5 {schedule}, env steps/s", f"{rates[schedule]:.1f}",
            f"{rates[schedule] / rates['td3']:.2f}x our TD3; Ray share {100 * perf['ray_share']:.1f}%; "
            f"b in stage 2 on {perf['stage2_threads']} threads; process wall {wall:.0f} s")
        if schedule == "parallel":
            RUN_RSS.update(perf["peak_rss_mib"])
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        row("SB3 TD3 end to end", "skipped", "pip install -e .[bench]")
        return
    sb3 = {th: _sb3_learn(steps, th) for th in (1, 2)}
    for th, r in sb3.items():
        row(f"SB3 TD3 ({th} torch thread{'s' * (th > 1)}), env steps/s", f"{r:.1f}",
            f"our TD3 is {rates['td3'] / r:.2f}x")
    best = max(sb3.values())
    for schedule in ("sequential", "parallel"):
        row(f"TERL n=5 {schedule} / best SB3 TD3", f"{rates[schedule] / best:.2f}x", "target >= 1.5x")


# --------------------------------------------------------------------------- memory


def memory() -> None:
    print("peak memory (RSS: VmHWM of each process)", flush=True)
    import ray

    from terl_ray.service.actors import BufferActor
    from terl_ray.run import init_ray

    init_ray(None, 2)
    buf = BufferActor.remote(OBS, ACT, 1_000_000)
    rng = np.random.default_rng(0)
    base = ray.get(buf.peak_rss_mib.remote())
    for _ in range(100):  # 1e6 transitions in episodes of 10,000
        n = 10_000
        ray.get(buf.add_episode.remote({
            "obs": rng.standard_normal((n, OBS), dtype=np.float32),
            "act": rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
            "rew": rng.standard_normal((n, 1), dtype=np.float32),
            "next_obs": rng.standard_normal((n, OBS), dtype=np.float32),
            "term": np.zeros((n, 1), np.float32)}))
    ray.get(buf.sample_many.remote(1000, B, 0))
    row("buffer actor, 1e6 Hopper transitions", f"{ray.get(buf.peak_rss_mib.remote()):.0f} MiB",
        f"empty: {base:.0f} MiB; arrays alone {4 * (2 * OBS + ACT + 2) * 1e6 / 2**20:.0f} MiB")
    ray.shutdown()
    if RUN_RSS:
        ind = RUN_RSS["individuals"]
        row("one individual actor (TERL parallel run above)", f"{max(ind):.0f} MiB",
            f"all {len(ind)}: {', '.join(f'{x:.0f}' for x in ind)}")
        row("buffer actor (TERL run above, its transitions)", f"{RUN_RSS['buffer']:.0f} MiB")
        row("coordinator actor (TERL run above)", f"{RUN_RSS['coordinator']:.0f} MiB")
        row("driver, python -m terl_ray.run (TERL run above)", f"{RUN_RSS['driver']:.0f} MiB")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=["update", "e2e", "precision", "memory"])
    p.add_argument("--steps", type=int, default=10_000)
    a = p.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, torch {torch.__version__}", flush=True)
    if a.only in (None, "update"):
        bench_update()
    if a.only in (None, "e2e"):
        e2e(a.steps)
    if a.only in (None, "precision"):
        e2e_precision(a.steps)
    if a.only in (None, "memory"):
        memory()  # (its per-process rows of a real run come from e2e)
    gc.collect()
    print("\n| benchmark | value | note |\n|---|---|---|")
    for name, value, note in ROWS:
        print(f"| {name} | {value} | {note} |")


if __name__ == "__main__":
    main()
