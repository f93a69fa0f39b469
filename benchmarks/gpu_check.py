"""The TD3 learner on a GPU: correctness on CUDA, then one table of update times.

    python benchmarks/gpu_check.py                         # about a minute on a GPU machine
    python benchmarks/gpu_check.py --rounds 3 --updates 50  # quicker, noisier

Needs torch and numpy only, from a copy of the repository (nothing to install): it
imports ``terl_ray.core.td3`` and the float64 reference ``tests/unit/td3_reference.py``, and
neither imports Ray, gymnasium, PyYAML, matplotlib or pytest.

1. Correctness, on every device present (the CPU; CUDA eager; CUDA graphs): two updates
   against the float64 reference at Hopper sizes and at the small reference cases. On
   CUDA also: eager vs graphs over several calls (both step kinds, ``set_actor_flat``, a
   second batch size); a state round trip through bytes, after which the graphs are
   recaptured; and the host syncs of one ``updates`` call (one, whatever k).
2. Timing of one TD3 update, Hopper-v5 sizes (obs 11, act 3), 256-256 networks, at batch
   256 and 1024: CUDA eager and CUDA graphs, each in float32 and bf16, and the same eager
   update on this machine's CPU (``--cpu-threads`` torch threads, default 1 as
   ``td3.torch_threads``) for the ratio. Each row is the median over ``--rounds`` rounds
   of (wall time of one ``updates`` call of k batches) / k, the rows interleaved round by
   round so that they share the machine's state. A call takes numpy batches as the
   buffer hands them over (their copy to the device is part of it) and ends by reading
   the losses, which waits for the device; ``torch.cuda.synchronize()`` brackets each
   timed call besides. The first call of each row (graph captures, cuBLAS set-up) is not
   timed.

Without a CUDA device it says so in one line, runs the CPU part and exits 0. The exit
status is 1 if a correctness check failed.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this copy of the repository, whatever is installed

from terl_ray.core.td3 import TD3Learner, cpu_bf16_units  # noqa: E402
from tests.unit import td3_reference as ref  # noqa: E402

BATCHES = (256, 1024)


@dataclass(frozen=True)
class BenchConfig:
    """The fields ``TD3Learner`` reads, at ``TD3Config``'s defaults: ``terl_ray.core.config``
    needs PyYAML, which the GPU machine may lack (``tests/unit/test_td3_gpu.py`` checks
    that these equal ``TD3Config``'s)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    device: str = "cpu"
    precision: str = "float32"
    cuda_graphs: bool = False


# --------------------------------------------------------------------------- correctness


def correctness(cuda: bool) -> list[str]:
    """Run every check, print one line each. Returns the names of those that failed."""
    modes = [("cpu", False)] + ([("cuda", False), ("cuda", True)] if cuda else [])
    checks = []
    for dev, graphs in modes:
        base = BenchConfig(device=dev, cuda_graphs=graphs)
        where = f"{dev}{' graphs' if graphs else ''}"

        def hopper(base=base):
            _, differ = ref.run_two_updates(base, 4, ref.HOPPER)
            assert differ <= ref.FLIP_LIMIT_HOPPER, f"{differ} flipped Adam steps"
            return f"{differ} ill-conditioned entries"

        def small(base=base):
            flips = 0
            for _, cfg, seed in ref.small_cases(base):
                _, differ = ref.run_two_updates(cfg, seed)
                assert differ <= ref.FLIP_LIMIT_SMALL, f"{differ} flipped Adam steps"
                flips += differ
            return f"4 cases, {flips} ill-conditioned entries"

        checks.append((f"{where}: two updates = float64 reference, Hopper sizes", hopper))
        checks.append((f"{where}: two updates = float64 reference, small cases", small))
    if cuda:
        base = BenchConfig(device="cuda")

        def eager_vs_graphs():
            s = ref.check_graphs_match_eager(base)
            return f"{'bit for bit' if s['bitwise'] else 'max rel. difference %.1e' % s['max_rel']}"

        def round_trip():
            ref.check_round_trip_with_graphs(base)
            return "graphs recaptured after load_state_dict"

        checks.append(("cuda: eager = graphs over 5 calls (k = 3, 1, 4, batch 128)", eager_vs_graphs))
        checks.append(("cuda: state round trip with graphs", round_trip))
        for graphs in (False, True):
            cfg = replace(base, cuda_graphs=graphs)
            checks.append((f"cuda{' graphs' if graphs else ''}: host syncs per updates() call, k = 1 and 8",
                           lambda cfg=cfg: "%d and %d" % ref.check_host_syncs(cfg)))
    failed = []
    for name, fn in checks:
        try:
            detail = fn()
            print(f"  ok    {name}: {detail}")
        except Exception as exc:  # report every check, then fail at the end
            failed.append(name)
            last = traceback.format_exception_only(type(exc), exc)[-1].strip()
            print(f"  FAIL  {name}: {last[:400]}")
    return failed


# --------------------------------------------------------------------------- timing


def timed_call(lrn: TD3Learner, batches: dict) -> float:
    """Seconds per update of one ``updates`` call, the device synchronised around it."""
    cuda = lrn.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize(lrn.device)
    t = time.perf_counter()
    k = lrn.updates(batches)
    if cuda:
        torch.cuda.synchronize(lrn.device)
    return (time.perf_counter() - t) / k


def timing(cuda: bool, rounds: int, k_cuda: int, k_cpu: int, threads: int) -> tuple[list, dict]:
    """Rows (label, device, graphs, precision) and their median seconds per update by batch."""
    rows = []
    if cuda:
        precisions = ["float32"] + (["bf16"] if torch.cuda.is_bf16_supported() else [])
        for precision in precisions:
            for graphs in (False, True):
                rows.append((f"CUDA {'graphs' if graphs else 'eager'}, {precision}", "cuda", graphs, precision))
    # bf16 on the CPU only where AMX is (elsewhere it is refused: emulated, slower than float32).
    for precision in ("float32", "bf16") if cpu_bf16_units()[0] else ("float32",):
        rows.append((f"CPU eager, {precision}, {threads} thread{'s' if threads > 1 else ''}", "cpu", False,
                     precision))
    learners, data, times = {}, {}, {}
    for label, dev, graphs, precision in rows:
        k = k_cuda if dev == "cuda" else k_cpu
        for n in BATCHES:
            sp = replace(ref.HOPPER, batch=n)
            if (n, k) not in data:
                data[(n, k)] = ref.make_batch(sp, seed=n + k, k=k)
            lrn = sp.learner(BenchConfig(device=dev, cuda_graphs=graphs, precision=precision, batch_size=n), 0)
            lrn.updates(data[(n, k)])  # not timed: captures, cuBLAS and autocast set-up, first-touch memory
            learners[(label, n)] = (lrn, data[(n, k)])
            times[(label, n)] = []
    for _ in range(rounds):
        for key, (lrn, b) in learners.items():
            times[key].append(timed_call(lrn, b))
    return rows, {key: statistics.median(ts) for key, ts in times.items()}


def fmt(s: float) -> str:
    ms = s * 1e3
    return f"{ms:.3f} ms" if ms < 1 else f"{ms:.2f} ms" if ms < 100 else f"{ms:.0f} ms"


def table(rows, med, threads: int) -> str:
    cpu = f"CPU eager, float32, {threads} thread{'s' if threads > 1 else ''}"
    out = ["| one TD3 update, Hopper-v5 sizes (obs 11, act 3), 256-256 nets | batch 256 | batch 1024 |",
           "|---|---|---|"]
    for label, *_ in rows:
        cells = []
        for n in BATCHES:
            t = med[(label, n)]
            ratio = med[(cpu, n)] / t
            cells.append(fmt(t) if label == cpu else f"{fmt(t)} ({ratio:.1f}x)")
        out.append(f"| {label} | {' | '.join(cells)} |")
    out.append(f"(in brackets: the '{cpu}' time over the row's, i.e. its speed-up over the CPU)")
    return "\n".join(out)


# --------------------------------------------------------------------------- main


def machine(cuda: bool) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    lines = [f"torch {torch.__version__} (CUDA {torch.version.cuda}), python {platform.python_version()}, "
             f"float32 matmul precision {torch.get_float32_matmul_precision()!r}",
             f"CPU: {cpu}, {os.cpu_count()} logical cores"]
    if cuda:
        p = torch.cuda.get_device_properties(0)
        lines.append(f"GPU: {p.name}, compute capability {p.major}.{p.minor}, {p.total_memory / 2**30:.0f} GiB")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=7, help="timed rounds per row (median); default 7")
    p.add_argument("--updates", type=int, default=200, help="updates per timed call on CUDA; default 200")
    p.add_argument("--cpu-updates", type=int, default=10, help="updates per timed call on the CPU; default 10")
    p.add_argument("--cpu-threads", type=int, default=1, help="torch threads of the CPU rows; default 1")
    a = p.parse_args(argv)
    torch.set_num_threads(a.cpu_threads)
    cuda = torch.cuda.is_available()
    start = time.perf_counter()
    print(machine(cuda))
    if not cuda:
        print("no CUDA device (torch.cuda.is_available() is False): CPU rows only; "
              "the CUDA rows and checks need a machine with an NVIDIA GPU")
    print("correctness:")
    failed = correctness(cuda)
    print(f"timing: median of {a.rounds} rounds, {a.updates} updates per call on CUDA, "
          f"{a.cpu_updates} on the CPU")
    rows, med = timing(cuda, a.rounds, a.updates, a.cpu_updates, a.cpu_threads)
    print(table(rows, med, a.cpu_threads))
    print(f"total {time.perf_counter() - start:.0f} s")
    if failed:
        print(f"{len(failed)} correctness check(s) FAILED: {'; '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
