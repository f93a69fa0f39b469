"""Behaviour fixtures: one short, in-process run of each method, recorded and compared.

A refactoring that moves code must not change one number a run computes. This module runs
six short Pendulum-v1 runs (terl, td3, erl, cemrl, pderl, erl-re2: sequential schedule,
fixed seed, 32-32 nets, ``execute(..., local=True)`` so no Ray scheduling enters) and
reduces each to what the run computed:

- ``events``: every event of ``events.jsonl`` except wall-clock times and the service's
  ``checkpoint``/``resumed``/``restore`` records;
- ``state``: a sha256 per file of the last checkpoint (every tensor of every individual:
  nets, Adam moments, RNG states, counters; the buffer, the method's arrays) and of
  ``policy.pt``.

``tests/unit/test_behaviour_fixtures.py`` runs them again and compares with the recorded
fixtures under ``tests/fixtures/behaviour/<machine key>/``. Float32 sums may round
differently on another CPU kind or torch build, so the fixtures are keyed by torch's
version, the CPU's vector capability and its vendor; on a machine with no fixtures of its own the
test skips and says how to record them (record on the commit you trust, then refactor)::

    python -m tests.behaviour --record            # writes tests/fixtures/behaviour/<key>/
    python -m tests.behaviour                     # compares, prints one line per method
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent / "fixtures" / "behaviour"

_NETS = {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000,
         "torch_threads": 1}
_TEST = {"test_every": 600, "test_episodes": 2}
CONFIGS: dict[str, dict] = {
    "terl": {"algo": "terl", "seed": 3, "terl": {"pop_size": 3, **_TEST}},
    "td3": {"algo": "td3", "seed": 4, "terl": _TEST},
    "erl": {"algo": "erl", "seed": 2, "terl": _TEST, "erl": {"pop_size": 3, "synch_period": 2}},
    "cemrl": {"algo": "cemrl", "seed": 2, "terl": _TEST, "cemrl": {"pop_size": 4}},
    "pderl": {"algo": "pderl", "seed": 2, "terl": _TEST,
              "pderl": {"pop_size": 3, "synch_period": 2, "genetic_memory": 600, "distil_epochs": 2}},
    "erl-re2": {"algo": "erl-re2", "seed": 2, "terl": _TEST,
                "erl_re2": {"pop_size": 4, "encoder_sizes": [32, 24], "critic_sizes": [32, 32],
                            "pevfa_sizes": [32, 32], "pr": 8, "batch_size": 32, "train_min_buffer": 500,
                            "time_steps": 50, "synch_period": 2}},
}
_COMMON = {"env": "Pendulum-v1", "total_steps": 2400, "checkpoint_every": 1200, "schedule": "sequential",
           "td3": _NETS}
_SERVICE_KINDS = ("checkpoint", "resumed", "restore")


def cpu_vendor() -> str:
    """``intel``, ``amd`` or another lower-case vendor id (``unknown`` where none is read):
    the math libraries pick their float32 kernels by vendor as well as by ISA (an AMD
    EPYC with AVX-512 rounds differently from the Intel Xeon with AVX-512)."""
    import platform

    vendor = ""
    try:
        with open("/proc/cpuinfo") as f:
            vendor = next((line.split(":", 1)[1].strip() for line in f if line.startswith("vendor_id")), "")
    except OSError:
        pass
    vendor = vendor or platform.processor() or "unknown"
    named = {"GenuineIntel": "intel", "AuthenticAMD": "amd"}
    return named.get(vendor, "".join(c for c in vendor.lower() if c.isalnum()) or "unknown")


def machine_key() -> str:
    """Where float32 results are reproducible bit for bit: torch's build, the CPU's ISA and
    its vendor."""
    import torch

    cap = torch.backends.cpu.get_cpu_capability()
    return f"torch-{torch.__version__.replace('+', '_')}-{cap.lower()}-{cpu_vendor()}"


def config(method: str) -> dict:
    cfg = json.loads(json.dumps(_COMMON))
    for k, v in CONFIGS[method].items():
        cfg[k] = {**cfg.get(k, {}), **v} if isinstance(v, dict) else v
    return cfg


def _digest_obj(h, obj) -> None:
    import numpy as np
    import torch

    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, np.ndarray):
        h.update(f"A{obj.dtype}{obj.shape}".encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, dict):
        for k in sorted(obj, key=str):
            h.update(f"K{k!s}".encode())
            _digest_obj(h, obj[k])
    elif isinstance(obj, (list, tuple)):
        h.update(f"L{len(obj)}".encode())
        for x in obj:
            _digest_obj(h, x)
    else:
        h.update(repr(obj).encode())


def _file_digest(path: Path) -> str:
    import torch

    from terl_ray.core.checkpoints import load_npz

    h = hashlib.sha256()
    if path.suffix == ".npz":
        _digest_obj(h, load_npz(path))
    elif path.suffix == ".pt":
        _digest_obj(h, torch.load(io.BytesIO(path.read_bytes()), weights_only=True))
    else:
        h.update(path.read_bytes())
    return h.hexdigest()[:20]


def state_digest(run_dir: Path) -> dict[str, str]:
    """sha256 (20 hex) of each tensor/array file of the last checkpoint, and of policy.pt."""
    from terl_ray.core.checkpoints import list_checkpoints

    ckpt = list_checkpoints(run_dir)[-1]
    out = {"checkpoint": ckpt.name}
    for p in sorted(ckpt.rglob("*")):
        if p.is_file() and p.suffix in (".pt", ".npz"):
            out[str(p.relative_to(ckpt))] = _file_digest(p)
    if (run_dir / "policy.pt").exists():
        out["policy.pt"] = _file_digest(run_dir / "policy.pt")
    return out


def algorithm_events(run_dir: Path) -> list[dict]:
    from terl_ray.core.outputs import read_events

    return [{k: v for k, v in e.items() if k != "wall_time"} for e in read_events(run_dir / "events.jsonl")
            if e["kind"] not in _SERVICE_KINDS]


def run_method(method: str, out: Path) -> dict:
    """Run one method's fixture config in this process; return its events and state digest."""
    import yaml

    from terl_ray.run import execute, prepare

    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / f"{method}.yaml"
    cfg_path.write_text(yaml.safe_dump(config(method)))
    run = out / method
    _, prep = prepare(["--config", str(cfg_path), "--out", str(run)])
    execute(prep, progress="off", local=True, quiet=True)
    return {"method": method, "config": config(method), "events": json.loads(json.dumps(algorithm_events(run))),
            "state": state_digest(run)}


def fixture_path(method: str, key: str | None = None) -> Path:
    return ROOT / (key or machine_key()) / f"{method}.json"


def differences(recorded: dict, now: dict) -> list[str]:
    """What differs between a recorded fixture and a new run, in a few lines."""
    out = []
    if recorded["config"] != now["config"]:
        out.append("the fixture's config is not the one run now (re-record it)")
    a, b = recorded["events"], now["events"]
    if a != b:
        i = next((j for j, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        if i < min(len(a), len(b)):
            x, y = a[i], b[i]
            keys = sorted(k for k in set(x) | set(y) if x.get(k) != y.get(k))
            out.append(f"event {i} ({x.get('kind')} at t={x.get('t')}) differs in {keys}: "
                       f"{ {k: x.get(k) for k in keys} } recorded, { {k: y.get(k) for k in keys} } now")
        else:
            out.append(f"{len(a)} events recorded, {len(b)} now")
    sa, sb = recorded["state"], now["state"]
    for k in sorted(set(sa) | set(sb)):
        if sa.get(k) != sb.get(k):
            out.append(f"state {k}: {sa.get(k)} recorded, {sb.get(k)} now")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--record", action="store_true", help="write the fixtures of this machine key")
    p.add_argument("--methods", default=",".join(CONFIGS))
    args = p.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in CONFIGS]
    if bad:
        p.error(f"unknown method {bad[0]!r}: use {', '.join(CONFIGS)}")
    key = machine_key()
    failed = 0
    with tempfile.TemporaryDirectory(prefix="terl_behaviour_") as tmp:
        for m in methods:
            now = run_method(m, Path(tmp))
            path = fixture_path(m, key)
            if args.record:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(now, indent=None, separators=(",", ":")) + "\n")
                print(f"{m}: recorded {len(now['events'])} events, {len(now['state']) - 1} state files -> {path}")
                continue
            if not path.exists():
                print(f"{m}: no fixture for {key}; record with python -m tests.behaviour --record")
                failed += 1
                continue
            diff = differences(json.loads(path.read_text()), now)
            failed += bool(diff)
            print(f"{m}: " + ("same events and state" if not diff else "DIFFERS: " + "; ".join(diff[:5])))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
