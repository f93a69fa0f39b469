"""Fault drills for ERL, CEM-RL, PDERL and ERL-Re2 (TERL's are in test_service.py and
test_failures.py): a member's process killed in the middle of a generation under Ray, and
SIGKILL of the driver followed by --resume. Each resumed or restored run is compared with
what it must equal: in process (the driver SIGKILL) the same events and final weights as a
straight run of the same seed; under Ray (where the members' episodes reach the buffer in
the order they finish) a log the method's checker replays, with nothing counted twice."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.tiers import one_fast
import yaml

from terl_ray.algorithms.config import run_config
from terl_ray.core.config import to_dict
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.core.outputs import read_events

from .test_erl_family import TINY, replay

ROOT = Path(__file__).resolve().parents[2]
ALGOS = ["erl", "cemrl", "pderl", "erl-re2"]


def _algo_events(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events
            if e["kind"] not in ("checkpoint", "resumed", "restore")]


@pytest.mark.parametrize("algo", one_fast(ALGOS, "erl"))
def test_member_killed_mid_generation_is_restored(ray_session, tmp_path, algo):
    """Individual 1 (a member in every method) dies inside its next rollout, after the
    first checkpoint: it is restored from that checkpoint, the rollout is launched again,
    its episode reaches the buffer once, and the log replays."""
    import ray

    from terl_ray.service.actors import start_coordinator

    cfg = run_config({**TINY, "algo": algo})
    out = tmp_path / "run"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = []
    while "checkpoint" not in [e["kind"] for e in events]:
        events.extend(ray.get(coord.run_iteration.remote()))
    ckpt_t = [e for e in events if e["kind"] == "checkpoint"][-1]["t"]

    def die_in_rollout(ind):
        # Ray dispatches a remote call to the class's method, so the rollout itself cannot be
        # swapped; the buffer write it makes after playing its episodes (an instance lookup)
        # can: the process dies mid-generation, its episodes played but not yet stored.
        ind._store = lambda *a, **k: os._exit(1)

    def arm(actor):
        ray.get(actor.pop.actors[1].__ray_call__.remote(die_in_rollout))

    ray.get(coord.__ray_call__.remote(arm))
    while not ray.get(coord.progress.remote())["done"]:
        events.extend(ray.get(coord.run_iteration.remote()))
    restores = [e for e in events if e["kind"] == "restore"]
    assert [r["individual"] for r in restores] == [1], restores
    assert restores[0]["restored_from_t"] == ckpt_t and restores[0]["retried_call"] == "rollout"
    assert restores[0]["retried_steps"] > 0

    def buffer_size(actor):
        return ray.get(actor.buffer.length.remote())

    t = ray.get(coord.progress.remote())["t"]
    assert ray.get(coord.__ray_call__.remote(buffer_size)) == t  # the retried episode is in it once
    replay(events, cfg)
    gens = [e["generation"] for e in events if e["kind"] == "generation"]
    assert gens == list(range(len(gens)))
    ray.get(coord.shutdown.remote())


_KILL_SCRIPT = """
import os, signal, sys
from terl_ray.run import execute, prepare

class KillAfterCheckpoint:
    # SIGKILL at the first generation record after the first checkpoint: mid-iteration
    # (that generation's test and checkpoint are still to come).
    def __init__(self):
        self.saved = False
    def __call__(self, rec):
        if rec["kind"] == "checkpoint":
            self.saved = True
        elif rec["kind"] == "generation" and self.saved:
            os.kill(os.getpid(), signal.SIGKILL)

args, prep = prepare(["--config", sys.argv[1], "--out", sys.argv[2]])
execute(prep, progress=False, local=True, quiet=True, coordinator_sinks=[KillAfterCheckpoint()])
"""


@pytest.mark.parametrize("algo", one_fast(ALGOS, "pderl"))
def test_sigkill_of_the_driver_then_resume_equals_a_straight_run(tmp_path, algo):
    """SIGKILL of an in-process run in the middle of an iteration (at the record of the
    first generation after the first checkpoint, before its test and any checkpoint):
    --resume continues from that checkpoint, redoes those steps, and ends with the events and final weights of
    a straight run of the same seed; the log replays."""
    import numpy as np

    from terl_ray.core.checkpoints import load_npz
    from terl_ray.run import Prepared, execute, prepare

    # A checkpoint at the end of the first generation past 400 steps; ERL-Re2 trains far
    # more per step: a shorter run.
    cfg = run_config({**TINY, "algo": algo, "checkpoint_every": 400, "total_steps": 1200 if algo == "erl-re2" else 2400})
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(to_dict(cfg)))
    out = tmp_path / "killed"
    r = subprocess.run([sys.executable, "-c", _KILL_SCRIPT, str(p), str(out)],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    logged = read_events(out / "events.jsonl")
    ckpt = list_checkpoints(out)[-1]
    counted = json.loads((ckpt / "coordinator.json").read_text())["num_events"]
    assert counted < len(logged) and logged[-1]["kind"] == "generation"  # it died past its last checkpoint
    _, prep = prepare(["--resume", str(out)])
    assert prep.resume_from == ckpt and prep.redone == logged[-1]["t"] - int(ckpt.name.split("_")[1]) > 0
    assert execute(prep, progress="off", local=True, quiet=True) is not None
    events = read_events(out / "events.jsonl")
    replay(events, cfg)
    straight = tmp_path / "straight"
    straight.mkdir()
    assert execute(Prepared(cfg, straight, None, 0), progress="off", local=True, quiet=True) is not None
    assert _algo_events(events) == _algo_events(read_events(straight / "events.jsonl"))
    a, b = list_checkpoints(out)[-1], list_checkpoints(straight)[-1]
    for name in ("method.npz", "buffer.npz"):
        x, y = load_npz(a / name), load_npz(b / name)
        assert x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x), name
    import torch

    for f in sorted((a / "individuals").glob("*.pt")):
        x = torch.load(f, weights_only=True)["learner"]
        y = torch.load(b / "individuals" / f.name, weights_only=True)["learner"]
        for key in ("actor", "encoder", "head"):
            for k, v in (x.get(key) or {}).items():
                assert torch.equal(v, y[key][k]), (f.name, key, k)
