"""Failure paths of the Ray service: non-finite numbers, a lost buffer actor, a slot lost
after its episode reached the buffer, a restored individual. Each test fails without the
handling it checks."""

from __future__ import annotations

import pytest

import math
import os


from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.core.outputs import read_events

from .test_service import check_log, write_yaml


def _kinds(events):
    return [e["kind"] for e in events]


def test_diverging_learning_rate_stops_the_run_with_its_last_good_checkpoint(ray_session, tmp_path, tiny_cfg, capsys):
    from terl_ray.run import execute, prepare

    # Learning starts at t = 1,400, after the first checkpoint (t = 1,200); lr 1e30 overflows the
    # networks in the first training block.
    cfg = tiny_cfg(**{"td3.learning_starts": 1400, "td3.critic_lr": 1e30, "td3.actor_lr": 1e30,
                      "checkpoint_every": 600, "total_steps": 3600, "schedule": "sequential"})
    out = tmp_path / "nan"
    _, prep = prepare(["--config", str(write_yaml(tmp_path, cfg)), "--out", str(out)])
    summary = execute(prep, progress=False)
    err = capsys.readouterr().err
    events = read_events(out / "events.jsonl")
    (stop,) = [e for e in events if e["kind"] == "stopped"]
    assert summary["stopped"] == stop["reason"] and summary["stopped"].startswith("non-finite ")
    assert f"individual {stop['individual']}" in stop["reason"] and f"t={stop['t']}" in stop["reason"]
    assert stop["quantity"] in ("critic_loss", "actor_loss", "actor weights")
    line = [x for x in err.splitlines() if x.startswith("error: the run stopped")]
    assert len(line) == 1 and "--resume" in line[0]
    # No checkpoint after the stop: the last one is from before any training.
    ckpts = list_checkpoints(out)
    last_t = int(ckpts[-1].name.split("_")[1])
    assert last_t <= 1200 < stop["t"] and _kinds(events)[-1] == "stopped"
    # No non-finite transition entered the buffer; nothing non-finite reached the log.
    assert all(e["kind"] != "test" or all(math.isfinite(x) for x in e["returns"]) for e in events)
    # The stopped run may be continued from that checkpoint (after a fix).
    _, again = prepare(["--resume", str(out)])
    assert again.resume_from == ckpts[-1]


def test_lost_buffer_actor_stops_instead_of_retrying_forever(ray_session, tmp_path, tiny_cfg):
    import ray

    from terl_ray.service.actors import start_coordinator

    cfg = tiny_cfg(schedule="sequential", total_steps=3600)
    out = tmp_path / "buf"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = []
    while "checkpoint" not in _kinds(events):
        events.extend(ray.get(coord.run_iteration.remote()))
    before = list_checkpoints(out)

    def kill_buffer(actor):
        ray.kill(actor.buffer, no_restart=True)

    ray.get(coord.__ray_call__.remote(kill_buffer))
    events.extend(ray.get(coord.run_iteration.remote(), timeout=300))  # used to loop here for ever
    (stop,) = [e for e in events if e["kind"] == "stopped"]
    assert "replay-buffer actor died" in stop["reason"]
    state = ray.get(coord.progress.remote())
    assert state["done"] and state["stopped"] == stop["reason"]
    assert ray.get(coord.checkpoint.remote()) == [] and list_checkpoints(out) == before  # last one intact
    ray.get(coord.shutdown.remote())


@pytest.mark.slow
def test_slot_lost_after_its_episode_reached_the_buffer_adds_it_once(ray_session, tmp_path, tiny_cfg):
    """Individual 1's process dies inside run_slot, after its episode went to the buffer
    and before the slot returned: the retried slot must not add a second episode."""
    import ray

    from terl_ray.service.actors import start_coordinator

    cfg = tiny_cfg(schedule="parallel", total_steps=6000, **{"terl.ratio": 1.0, "checkpoint_every": 1200})
    out = tmp_path / "slot"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = list(ray.get(coord.run_iteration.remote()))  # iteration 0, then a checkpoint

    def die_in_training(ind):
        ind.train = lambda n: os._exit(1)  # after evaluate() has added the episode

    def arm(actor):
        ray.get(actor.pop.actors[1].__ray_call__.remote(die_in_training))

    ray.get(coord.__ray_call__.remote(arm))
    events.extend(ray.get(coord.run_iteration.remote()))
    restores = [e for e in events if e["kind"] == "restore"]
    assert restores and restores[0]["individual"] == 1

    def buffer_size(actor):
        return ray.get(actor.buffer.length.remote())

    t = ray.get(coord.progress.remote())["t"]
    assert ray.get(coord.__ray_call__.remote(buffer_size)) == t
    while not ray.get(coord.progress.remote())["done"]:
        events.extend(ray.get(coord.run_iteration.remote()))
    assert ray.get(coord.__ray_call__.remote(buffer_size)) == ray.get(coord.progress.remote())["t"]
    check_log(events, cfg, exact=False)
    ray.get(coord.shutdown.remote())


@pytest.mark.slow
def test_restored_individual_has_its_checkpoint_weights_and_the_controller_keeps_b(ray_session, tmp_path,
                                                                                      tiny_cfg):
    """What a restore means (README, Fault tolerance): the individual's weights are exactly
    those of its last checkpoint; the controller's B, L, e, b are left as they were (B is
    the best fitness ever seen, not the fitness of the current weights)."""
    import numpy as np
    import ray

    from terl_ray.service.actors import start_coordinator
    from terl_ray.loops.individual import Individual

    cfg = tiny_cfg(schedule="sequential", total_steps=6000, checkpoint_every=2400)
    out = tmp_path / "restore"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = []
    while "checkpoint" not in _kinds(events):
        events.extend(ray.get(coord.run_iteration.remote()))
    ckpt = list_checkpoints(out)[-1]
    events.extend(ray.get(coord.run_iteration.remote()))  # it trains on past the checkpoint
    state_before = ray.get(coord.progress.remote())
    pid = ray.get(coord.individual_pids.remote())[2]

    def kill_and_restore(actor, pid=pid):
        os.kill(pid, 9)
        import time

        time.sleep(1.0)
        actor.pop.gather([actor.pop.submit(2, "ping")])  # detects the loss, restores
        return actor.pop.gather([actor.pop.submit(2, "get_actor")])[0], actor.coord.progress()

    actor_after, state_after = ray.get(coord.__ray_call__.remote(kill_and_restore))
    saved = Individual(2, cfg, None)
    saved.set_state((ckpt / "individuals" / "2.pt").read_bytes())
    np.testing.assert_array_equal(actor_after, saved.get_actor())
    assert not np.array_equal(actor_after, ray.get(coord.__ray_call__.remote(
        lambda a: a.pop.gather([a.pop.submit(0, "get_actor")])[0])))  # (a real comparison)
    assert {k: state_after[k] for k in ("B", "e", "b", "t")} == {k: state_before[k] for k in ("B", "e", "b", "t")}
    ray.get(coord.shutdown.remote())
