"""Checkpoints that can be trusted (issue 29): reading one runs no code, a damaged one is
detected and the next older is used, none valid changes nothing. In process (no Ray):
tiny Pendulum runs of TERL and ERL stopped after two iterations."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from terl_ray.core.checkpoints import MANIFEST, CheckpointError, verify, write_manifest
from terl_ray.algorithms.config import run_config
from terl_ray.loops.coordinator import Coordinator, LocalPopulation
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.core.outputs import read_events

#: n = 2: iterations of 800 steps; checkpoints at 800 and 1,600 (the stop), 2,400 at the end.
TERL = dict(env="Pendulum-v1", total_steps=2400, seed=3, checkpoint_every=800, keep_checkpoints=3,
            schedule="sequential", terl={"pop_size": 2, "test_every": 400, "test_episodes": 2},
            td3={"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32})
#: 4 members + the RL agent: generations of 1,000 steps; checkpoints at 1,000 and 2,000.
ERL = dict(env="Pendulum-v1", algo="erl", total_steps=3000, seed=0, checkpoint_every=1000, keep_checkpoints=3,
           td3={"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000},
           terl={"test_every": 700, "test_episodes": 2}, erl={"pop_size": 4, "synch_period": 2})
CFGS = {"terl": TERL, "erl": ERL}


def _algo_events(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events
            if e["kind"] not in ("checkpoint", "resumed", "restore")]


def _straight(cfg, d):
    from terl_ray.loops.generations import run_generations_local

    d.mkdir()
    if cfg.algo == "terl":
        return Coordinator(cfg, LocalPopulation(cfg)).run(run_dir=d)
    return run_generations_local(cfg, run_dir=d)[1]


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A run of each method stopped after two iterations (two checkpoints), made once."""
    from terl_ray.run import Prepared, execute

    out = {}
    for name, data in CFGS.items():
        cfg = run_config(data)
        d = tmp_path_factory.mktemp(name) / "run"
        d.mkdir()
        assert execute(Prepared(cfg, d, None, 0), progress="off", local=True, stop_after_iterations=2,
                       quiet=True) is None
        assert len(list_checkpoints(d)) == 2
        out[name] = (cfg, d)
    return out


def _copy(stopped, name, tmp_path):
    cfg, d = stopped[name]
    dst = tmp_path / name
    shutil.copytree(d, dst)
    return cfg, dst


def _snapshot(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _one_error_line(capsys, argv):
    from terl_ray.run import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


# --------------------------------------------------------------------------- format


def test_every_checkpoint_has_a_manifest_of_all_its_files(stopped):
    for name, (_, d) in stopped.items():
        for ckpt in list_checkpoints(d):
            doc = json.loads((ckpt / MANIFEST).read_text())
            files = sorted(p.relative_to(ckpt).as_posix() for p in ckpt.rglob("*") if p.is_file() and p.name != MANIFEST)
            assert sorted(doc["files"]) == files and "individuals/0.pt" in files and "buffer.npz" in files
            assert doc["t"] == int(ckpt.name.split("_")[1]) and doc["format"] == 2
            for rel, meta in doc["files"].items():
                data = (ckpt / rel).read_bytes()
                assert meta == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
            assert json.loads((ckpt / "coordinator.json").read_text())["checkpoint_format"] == 2
            assert verify(ckpt) is None


# --------------------------------------------------------------------------- no code runs


class _Marker:
    """Unpickling this creates the marker file: the proof that code ran."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_pickled_object_in_an_individual_file_is_refused_and_never_runs(stopped, tmp_path, capsys):
    import torch

    from terl_ray.loops.individual import Individual

    cfg, d = _copy(stopped, "terl", tmp_path)
    marker = tmp_path / "ran.txt"
    ckpt = list_checkpoints(d)[-1]
    # A forged file with a manifest to match (whoever can write the files can write it).
    state = torch.load(ckpt / "individuals" / "0.pt", weights_only=True)
    state["counters"] = _Marker(marker)
    torch.save(state, ckpt / "individuals" / "0.pt")
    write_manifest(ckpt, 1600)
    # (the same file really runs code when read the old way)
    probe_marker = tmp_path / "control.txt"
    torch.save({"x": _Marker(probe_marker)}, tmp_path / "control.pt")
    torch.load(tmp_path / "control.pt", weights_only=False)
    assert probe_marker.exists()
    before = _snapshot(d)
    line = _one_error_line(capsys, ["--resume", str(d)])
    assert "individuals/0.pt" in line and "refused, nothing in it was run" in line
    assert not marker.exists() and _snapshot(d) == before
    # The loader itself refuses it too (a restore point inside a run reads the same way).
    with pytest.raises(CheckpointError, match="individual 0's state"):
        Individual(0, cfg, None).set_state((ckpt / "individuals" / "0.pt").read_bytes())
    assert not marker.exists()


def test_object_array_in_an_npz_file_is_refused_and_never_runs(stopped, tmp_path, capsys):
    from terl_ray.core.buffer import ReplayBuffer

    cfg, d = _copy(stopped, "erl", tmp_path)
    marker = tmp_path / "ran.txt"
    ckpt = list_checkpoints(d)[-1]
    arrays = dict(np.load(ckpt / "method.npz"))
    arrays["pop_0"] = np.array([_Marker(marker)], dtype=object)
    np.savez(ckpt / "method.npz", **arrays)
    np.savez(ckpt / "buffer.npz", obs=np.array([_Marker(marker)], dtype=object))
    write_manifest(ckpt, 2000)
    line = _one_error_line(capsys, ["--resume", str(d)])
    assert "refused, nothing in it was run" in line and ".npz" in line
    with pytest.raises(CheckpointError, match="pickled objects"):
        ReplayBuffer(3, 1, 100_000).load(ckpt / "buffer.npz")
    assert not marker.exists()


# --------------------------------------------------------------------------- damage


def _truncate(ckpt):
    p = ckpt / "buffer.npz"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return "buffer.npz has"


def _flip(ckpt):
    p = ckpt / "individuals" / "1.pt"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    return "individuals/1.pt does not match its sha256"


def _delete(ckpt):
    (ckpt / "coordinator.json").unlink()
    return "coordinator.json is missing"


def _no_manifest(ckpt):
    (ckpt / MANIFEST).unlink()
    return "manifest.json is missing"


DAMAGE = {"truncated": _truncate, "flipped-byte": _flip, "deleted-file": _delete, "missing-manifest": _no_manifest}


@pytest.mark.parametrize("name", list(CFGS))
@pytest.mark.parametrize("kind", list(DAMAGE))
def test_damaged_newest_checkpoint_is_reported_and_the_older_one_used(stopped, tmp_path, name, kind):
    from terl_ray.run import prepare

    cfg, d = _copy(stopped, name, tmp_path)
    older, newest = list_checkpoints(d)
    why = DAMAGE[kind](newest)
    assert verify(older) is None and why in verify(newest)
    _, prep = prepare(["--resume", str(d)])
    assert prep.resume_from == older
    assert prep.damaged and prep.damaged[0][0] == newest
    step = int(older.name.split("_")[1])
    assert prep.kept_events == json.loads((older / "coordinator.json").read_text())["num_events"]
    (bad,) = [x for x in prep.notes if "is damaged" in x]
    assert newest.name in bad and why in bad
    (redo,) = [x for x in prep.notes if "redone" in x]
    last_t = max(e["t"] for e in read_events(d / "events.jsonl"))
    assert f"older checkpoint {older.name}" in redo and f"{last_t - step} steps since it are redone" in redo


@pytest.mark.parametrize("name", list(CFGS))
def test_resume_from_the_older_checkpoint_equals_a_straight_run(stopped, tmp_path, name, capsys):
    """The newest checkpoint has a flipped byte: the resumed run redoes the steps since the
    older one, sets the damaged folder aside, and its log equals a straight run's."""
    from terl_ray.run import execute, prepare

    cfg, d = _copy(stopped, name, tmp_path)
    older, newest = list_checkpoints(d)
    _flip(newest)
    _, prep = prepare(["--resume", str(d)])
    assert prep.resume_from == older
    assert execute(prep, progress="off", local=True, quiet=True) is not None
    err = capsys.readouterr().err
    assert f"checkpoint {newest.name} is damaged" in err and "steps since it are redone" in err
    assert (d / "checkpoints" / f"damaged.{newest.name}").is_dir()  # kept for a look, not resumed from
    events = read_events(d / "events.jsonl")
    resumed = [e for e in events if e["kind"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["checkpoint"] == older.name
    assert _algo_events(events) == _algo_events(_straight(cfg, tmp_path / "straight"))
    assert all(verify(c) is None for c in list_checkpoints(d))


@pytest.mark.parametrize("name", list(CFGS))
def test_no_valid_checkpoint_is_one_line_and_changes_nothing(stopped, tmp_path, name, capsys):
    _, d = _copy(stopped, name, tmp_path)
    older, newest = list_checkpoints(d)
    _truncate(newest)
    _no_manifest(older)
    before = _snapshot(d)
    line = _one_error_line(capsys, ["--resume", str(d)])
    assert "no valid checkpoint" in line and newest.name in line and older.name in line and "nothing was changed" in line
    assert _snapshot(d) == before


def test_checkpoints_from_before_manifests_need_the_trust_flag(stopped, tmp_path, capsys):
    """A checkpoint of the previous format (no manifest, no checkpoint_format): refused with
    one line naming --trust-checkpoint; with it, the newest is used, unverified."""
    from terl_ray.run import prepare

    _, d = _copy(stopped, "terl", tmp_path)
    for ckpt in list_checkpoints(d):
        (ckpt / MANIFEST).unlink()
        st = json.loads((ckpt / "coordinator.json").read_text())
        del st["checkpoint_format"]
        (ckpt / "coordinator.json").write_text(json.dumps(st))
    before = _snapshot(d)
    line = _one_error_line(capsys, ["--resume", str(d)])
    assert "written before checkpoint manifests" in line and "--trust-checkpoint" in line
    assert _snapshot(d) == before
    _, prep = prepare(["--resume", str(d), "--trust-checkpoint"])
    assert prep.resume_from == list_checkpoints(d)[-1] and not prep.damaged
    assert any("used unverified" in x for x in prep.notes)
    line = _one_error_line(capsys, ["--trust-checkpoint", "--out", str(tmp_path / "x")])
    assert "--trust-checkpoint only applies to --resume" in line


def test_a_second_ctrl_c_during_the_stop_checkpoint_closes_tb_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    """The stop path itself interrupted (a second Ctrl-C while the stop checkpoint is written):
    the interrupt reaches the caller, the TensorBoard files are closed, and the checkpoints
    already complete are untouched."""
    from terl_ray.core import outputs as outputs_mod
    from terl_ray.loops.coordinator_service import CoordinatorService
    from terl_ray.run import Prepared, execute

    closed = []
    real_close = outputs_mod.RunOutputs.close
    monkeypatch.setattr(outputs_mod.RunOutputs, "close", lambda self: (closed.append(True), real_close(self)))
    real_ckpt = CoordinatorService.checkpoint
    calls = []

    def second_ctrl_c(self):
        # calls 1 and 2: the checkpoints each iteration takes (every 800 steps); call 3: the
        # stop checkpoint after stop_after_iterations=2, interrupted
        calls.append(True)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_ckpt(self)

    cfg = run_config(TERL)
    d = tmp_path / "run"
    d.mkdir()
    monkeypatch.setattr(CoordinatorService, "checkpoint", second_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        execute(Prepared(cfg, d, None, 0), progress="off", local=True, stop_after_iterations=2, quiet=True)
    assert closed == [True] and len(calls) == 3
    # the two complete checkpoints (t = 800, 1,600) stay, and verify; no summary was written
    ckpts = list_checkpoints(d)
    assert len(ckpts) == 2 and not (d / "summary.json").exists()
    for c in ckpts:
        assert verify(c) is None


def test_an_interrupt_after_the_stop_checkpoint_also_closes_tb(tmp_path, monkeypatch):
    """Ctrl-C again while the driver reads where it stopped (after the stop checkpoint):
    the TensorBoard files are closed, and the stop checkpoint is complete."""
    from terl_ray.core import outputs as outputs_mod
    from terl_ray.loops.coordinator_service import CoordinatorService
    from terl_ray.run import Prepared, execute

    closed, ckpts = [], []
    real_close, real_ckpt, real_progress = (outputs_mod.RunOutputs.close, CoordinatorService.checkpoint,
                                            CoordinatorService.progress)
    monkeypatch.setattr(outputs_mod.RunOutputs, "close", lambda self: (closed.append(True), real_close(self)))
    monkeypatch.setattr(CoordinatorService, "checkpoint", lambda self: (ckpts.append(True), real_ckpt(self))[1])

    def progress(self):
        if len(ckpts) == 3:  # the stop checkpoint is written: the driver asks where it stopped
            raise KeyboardInterrupt
        return real_progress(self)

    monkeypatch.setattr(CoordinatorService, "progress", progress)
    d = tmp_path / "run"
    d.mkdir()
    with pytest.raises(KeyboardInterrupt):
        execute(Prepared(run_config(TERL), d, None, 0), progress="off", local=True, stop_after_iterations=2,
                quiet=True)
    assert closed == [True] and len(ckpts) == 3
    # the stop checkpoint is at the step of the last iteration's (1,600): it replaced it
    kept = list_checkpoints(d)
    assert [c.name for c in kept] == ["step_0000000800", "step_0000001600"]
    assert all(verify(c) is None for c in kept)
