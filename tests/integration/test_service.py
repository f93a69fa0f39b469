"""The Ray population service end to end, on one session-wide ray.init(num_cpus=2)."""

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

from terl_ray.core.config import to_dict
from terl_ray.loops.coordinator import Coordinator, LocalPopulation
from terl_ray.core.checkpoints import list_checkpoints
from terl_ray.core.outputs import read_events


try:  # the independent replay checker of Algorithm 1 (tests/unit/replay.py)
    from tests.unit.replay import check_event_log
except ImportError:  # pragma: no cover
    check_event_log = None


def strip(events):
    return [{k: v for k, v in e.items() if k != "wall_time"} for e in events]


def algo_events(events):
    """Events of the algorithm itself (not checkpoints/restores, which depend on the service)."""
    return [e for e in strip(events) if e["kind"] not in ("checkpoint", "restore", "resumed")]


def check_log(events, cfg, exact):
    assert check_event_log is not None, "tests/unit/replay.py is missing"
    check_event_log(
        events,
        pop_size=cfg.terl.pop_size,
        total_steps=cfg.total_steps,
        ratio=cfg.terl.ratio,
        learning_starts=cfg.td3.learning_starts,
        pso_intervals=(cfg.pso.interval_stage1, cfg.pso.interval_stage2),
        test_every=cfg.terl.test_every,
        exact_training=exact,
        copy_rule=cfg.terl.copy_rule,
    )


def write_yaml(tmp_path, cfg) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(to_dict(cfg)))
    return p


def test_cli_end_to_end(ray_session, tmp_path, tiny_cfg):
    from terl_ray.run import main

    cfg = tiny_cfg()
    out = tmp_path / "run"
    rc = main(["--config", str(write_yaml(tmp_path, cfg)), "--out", str(out), "--no-progress"])
    assert rc == 0
    for name in ("config.yaml", "events.jsonl", "tests.csv", "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    assert list_checkpoints(out), "no checkpoint written"
    events = read_events(out / "events.jsonl")
    tests = [e for e in events if e["kind"] == "test"]
    # Parallel stage-1 iteration 0 (t 0-1200) crosses test points 600 and 1200: b is tested
    # once, after it, and the test is recorded at the step when it ran.
    assert (tests[0]["t"], tests[0]["due_t"]) == (1200, [600, 1200])
    assert all(e["t"] >= max(e["due_t"]) for e in tests if not e.get("final"))
    assert max(e["t"] for e in events) == cfg.total_steps
    summary = json.loads((out / "summary.json").read_text())
    assert summary["total_steps"] == cfg.total_steps
    assert summary["final_return"] == pytest.approx(tests[-1]["return_mean"])
    perf = summary["perf"]
    assert 0 <= perf["ray_share"] < 1
    # Stage 2 (from t = 600): b alone trains, with the CPUs of the population's node (auto):
    # 3 individuals each holding min(1, 2 CPUs / 3) on the one node -> round(2.0) = 2.
    assert perf["stage2_threads"] == round(3 * min(1.0, 2 / 3)) == 2
    # The precision each learner resolved (the default float32 here), per individual and for the run.
    assert perf["precision"] == "float32" and perf["individual_precision"] == ["float32"] * 3
    rss = perf["peak_rss_mib"]
    assert set(rss) == {"driver", "coordinator", "buffer", "individuals"} and len(rss["individuals"]) == 3
    # Every process imported numpy at least (> 20 MiB) and none came near this machine's memory.
    assert all(20 < x < 16 * 1024 for x in [rss["driver"], rss["coordinator"], rss["buffer"], *rss["individuals"]])
    check_log(events, cfg, exact=False)
    # The PNG is a real image.
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sequential_equals_in_process(ray_session, tmp_path, tiny_cfg):
    from terl_ray.run import Prepared, execute

    cfg = tiny_cfg(schedule="sequential")
    out = tmp_path / "ray"
    out.mkdir()
    assert execute(Prepared(cfg, out, None, 0), progress=False) is not None
    ray_events = read_events(out / "events.jsonl")
    local_dir = tmp_path / "local"
    local_dir.mkdir()
    coord = Coordinator(cfg, LocalPopulation(cfg))
    local_events = coord.run(run_dir=local_dir)
    assert strip(ray_events) == strip(local_events)
    check_log(ray_events, cfg, exact=True)


def test_parallel_event_log_is_valid(ray_session, tmp_path, tiny_cfg):
    from terl_ray.run import Prepared, execute

    cfg = tiny_cfg(schedule="parallel", total_steps=3000, **{"terl.ratio": 0.6})
    out = tmp_path / "par"
    out.mkdir()
    summary = execute(Prepared(cfg, out, None, 0), progress=False)
    events = read_events(out / "events.jsonl")
    check_log(events, cfg, exact=False)
    stage1 = [e for e in events if e["kind"] == "evaluation" and e["stage"] == 1]
    assert stage1 and any(e["trained"] is not None for e in stage1)
    assert all(e["trained"] in (None, e["individual"]) for e in stage1)
    assert summary["perf"]["parallelism"] > 1.0  # individuals really ran side by side


def test_killed_individual_is_restored(ray_session, tmp_path, tiny_cfg):
    import ray

    from terl_ray.service.actors import start_coordinator

    cfg = tiny_cfg(schedule="sequential", total_steps=3000)
    out = tmp_path / "kill"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = []
    # Run until a checkpoint exists, then kill individual 1's process.
    while not any(e["kind"] == "checkpoint" for e in events):
        events.extend(ray.get(coord.run_iteration.remote()))
    pid = ray.get(coord.individual_pids.remote())[1]
    os.kill(pid, signal.SIGKILL)
    while not ray.get(coord.progress.remote())["done"]:
        events.extend(ray.get(coord.run_iteration.remote()))
    restores = [e for e in events if e["kind"] == "restore"]
    assert len(restores) == 1 and restores[0]["individual"] == 1
    assert restores[0]["restored_from_t"] == events[[e["kind"] for e in events].index("checkpoint")]["t"]
    assert max(e["t"] for e in events) == cfg.total_steps
    check_log(events, cfg, exact=True)
    ray.get(coord.shutdown.remote())


@pytest.mark.slow
def test_restored_b_keeps_its_stage2_threads(ray_session, tmp_path, tiny_cfg):
    """b's process is killed in stage 2: its replacement trains with the population's CPUs
    again, while the others keep td3.torch_threads."""
    import ray

    from terl_ray.service.actors import start_coordinator

    cfg = tiny_cfg(schedule="sequential", total_steps=3000)
    out = tmp_path / "kill_b"
    out.mkdir()
    coord = start_coordinator(cfg, out)
    events = []

    def kinds():
        return [e["kind"] for e in events]

    # Until a checkpoint written in stage 2 (b is restored from it with its critic).
    while not ("stage" in kinds() and "checkpoint" in kinds()[kinds().index("stage"):]):
        events.extend(ray.get(coord.run_iteration.remote()))
    state = ray.get(coord.progress.remote())
    assert state["stage"] == 2 and not state["done"]
    b = state["b"]
    before = ray.get(coord.perf.remote())
    assert [i["torch_threads"] for i in before["individuals"]] == [2 if j == b else 1 for j in range(3)]
    os.kill(ray.get(coord.individual_pids.remote())[b], signal.SIGKILL)
    while not ray.get(coord.progress.remote())["done"]:
        events.extend(ray.get(coord.run_iteration.remote()))
    restores = [e for e in events if e["kind"] == "restore"]
    assert [r["individual"] for r in restores] == [b]
    after = ray.get(coord.perf.remote())
    assert [i["torch_threads"] for i in after["individuals"]] == [2 if j == b else 1 for j in range(3)]
    check_log(events, cfg, exact=True)
    ray.get(coord.shutdown.remote())


@pytest.mark.slow
def test_resume_continues_a_stopped_run(ray_session, tmp_path, tiny_cfg):
    from terl_ray.run import execute, prepare

    cfg = tiny_cfg(schedule="sequential", total_steps=3600)
    out = tmp_path / "res"
    args, prep = prepare(["--config", str(write_yaml(tmp_path, cfg)), "--out", str(out)])
    assert execute(prep, progress=False, stop_after_iterations=2) is None  # stopped early
    stopped = read_events(out / "events.jsonl")
    t_stop = max(e["t"] for e in stopped)
    assert t_stop < cfg.total_steps and not (out / "summary.json").exists()
    # Where it runs may change on resume (here the stage-2 threads), what it computes not.
    _, prep2 = prepare(["--resume", str(out), "--set", "resources.stage2_threads=1"])
    assert prep2.resume_from is not None and prep2.cfg.resources.stage2_threads == 1
    assert execute(prep2, progress=False) is not None
    events = read_events(out / "events.jsonl")
    resumed = [e for e in events if e["kind"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["resources"]["stage2_threads"] == 1
    assert yaml.safe_load((out / "config.yaml").read_text())["resources"]["stage2_threads"] == 1
    # The resumed run continues (no restart from zero) and equals a straight run.
    assert events[: prep2.kept_events] == stopped[: prep2.kept_events]
    straight_dir = tmp_path / "straight"
    straight_dir.mkdir()
    straight = Coordinator(cfg, LocalPopulation(cfg)).run(run_dir=straight_dir)
    assert algo_events(events) == algo_events(straight)
    # Resuming a complete run is refused.
    from terl_ray.core.config import ConfigError

    with pytest.raises(ConfigError, match="already complete"):
        prepare(["--resume", str(out)])
    # A run that finished all its steps but died before its summary: --resume writes it,
    # and logs the resume (nothing else runs again).
    (out / "summary.json").unlink()
    _, prep3 = prepare(["--resume", str(out)])
    assert execute(prep3, progress=False) is not None
    again = read_events(out / "events.jsonl")
    assert again[: prep3.kept_events] == events[: prep3.kept_events]
    new = [e["kind"] for e in again[prep3.kept_events:]]
    assert new[0] == "resumed" and set(new) <= {"resumed", "checkpoint"}
    assert algo_events(again) == algo_events(straight)
    assert (out / "summary.json").exists()


BAD_INPUTS = [
    (["--env", "NoSuchEnv-v9"], "unknown environment"),
    (["--env", "CartPole-v1"], "Discrete action space"),
    (["--ratio", "1.5"], "terl.ratio"),
    (["--pop-size", "0"], "terl.pop_size"),
    (["--config", "/nonexistent/cfg.yaml"], "does not exist"),
    (["--resume", "/nonexistent/run"], "no such run folder"),
    (["--resume", "/nonexistent/run", "--set", "terl.sigma=0.2"], "only --set resources"),
]


@pytest.mark.parametrize("argv,needle", BAD_INPUTS, ids=[a[1] for a in BAD_INPUTS])
def test_bad_input_fails_before_ray(tmp_path, argv, needle):
    r = subprocess.run([sys.executable, "-m", "terl_ray.run", *argv, "--out", str(tmp_path / "x")]
                       if "--resume" not in argv else [sys.executable, "-m", "terl_ray.run", *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert err and err[-1].startswith("error: ") and needle in err[-1]
    assert "Started a local Ray instance" not in r.stderr + r.stdout
    assert not (tmp_path / "x").exists()  # nothing created for a refused run


def test_existing_out_is_never_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "events.jsonl").write_text('{"kind": "x"}\n')
    r = subprocess.run([sys.executable, "-m", "terl_ray.run", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "already holds a run" in r.stderr and "--resume" in r.stderr
    assert (out / "events.jsonl").read_text() == '{"kind": "x"}\n'


@pytest.mark.slow
def test_buffer_actor_process_stays_lean(ray_session):
    """The buffer actor's module imports no torch or gymnasium: its process holds the
    buffer, not a deep-learning stack."""
    import ray

    from terl_ray.service.buffer_actor import BufferActor

    def imported(_buffer, name):
        return name in sys.modules

    buf = BufferActor.remote(3, 1, 1000)
    try:
        assert ray.get(buf.ping.remote()) == 0
        assert not ray.get(buf.__ray_call__.remote(imported, "torch"))
        assert not ray.get(buf.__ray_call__.remote(imported, "gymnasium"))
        assert ray.get(buf.__ray_call__.remote(imported, "numpy"))  # (the check itself works)
    finally:
        ray.kill(buf)


# --------------------------------------------------------------------------- stops


def _straight(cfg, tmp_path):
    d = tmp_path / "straight"
    d.mkdir(exist_ok=True)
    return Coordinator(cfg, LocalPopulation(cfg)).run(run_dir=d)


def _resume_and_compare(out, cfg, tmp_path):
    """--resume the run in ``out`` to the end; its log must replay exactly and equal a
    straight run of the same seed (minus wall times and service records)."""
    from terl_ray.run import execute, prepare

    _, prep = prepare(["--resume", str(out)])
    assert execute(prep, progress=False) is not None
    events = read_events(out / "events.jsonl")
    check_log(events, cfg, exact=True)
    assert algo_events(events) == algo_events(_straight(cfg, tmp_path))
    return events


@pytest.mark.parametrize("signum", one_fast([signal.SIGTERM, signal.SIGINT], signal.SIGINT))
def test_signal_in_the_middle_of_an_iteration_loses_no_event(ray_session, tmp_path, tiny_cfg, signum):
    """The driver gets SIGTERM (ray job stop) / SIGINT (Ctrl-C) while the coordinator is in
    the middle of an iteration: the iteration finishes, the checkpoint after it counts only
    logged events, and the resumed run equals a straight run."""
    from terl_ray.core.faults import SignalOnEvent
    from terl_ray.run import execute, prepare

    cfg = tiny_cfg(schedule="sequential", total_steps=3600)
    out = tmp_path / "sig"
    _, prep = prepare(["--config", str(write_yaml(tmp_path, cfg)), "--out", str(out)])
    # Evaluation 9 is slot 2 of iteration 1 (6 slots of 200 steps per iteration).
    hook = SignalOnEvent(os.getpid(), "evaluation", nth=9, signum=signum)
    assert execute(prep, progress=False, coordinator_sinks=[hook]) is None
    logged = read_events(out / "events.jsonl")
    ckpt = list_checkpoints(out)[-1]
    counted = json.loads((ckpt / "coordinator.json").read_text())["num_events"]
    assert counted <= len(logged), f"the checkpoint counts {counted} events, the log holds {len(logged)}"
    assert [e["kind"] for e in logged].count("evaluation") >= 12  # iteration 1 was finished, not lost
    _resume_and_compare(out, cfg, tmp_path)


_KILL_SCRIPT = """
import os, signal, sys
from terl_ray.core.faults import SignalOnEvent
from terl_ray.run import execute, init_ray, prepare
args, prep = prepare(["--config", sys.argv[1], "--out", sys.argv[2]])
init_ray(None, 2)
execute(prep, progress=False,
        coordinator_sinks=[SignalOnEvent(os.getpid(), sys.argv[3], int(sys.argv[4]), signal.SIGKILL)])
"""


@pytest.mark.parametrize("kind,nth", one_fast([("evaluation", 9), ("checkpoint", 2)], ("checkpoint", 2)))
def test_sigkill_of_the_driver_loses_no_event(ray_session, tmp_path, tiny_cfg, kind, nth):
    """SIGKILL of the driver in the middle of an iteration (evaluation 9, after the
    checkpoint at t = 1,200), or at the very moment the second checkpoint is being written: --resume continues from the last complete checkpoint with
    a log that replays and equals a straight run."""
    cfg = tiny_cfg(schedule="sequential", total_steps=3600)
    out = tmp_path / "killed"
    r = subprocess.run([sys.executable, "-c", _KILL_SCRIPT, str(write_yaml(tmp_path, cfg)), str(out), kind, str(nth)],
                       capture_output=True, text=True, timeout=300, cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert not (out / "summary.json").exists()
    assert list_checkpoints(out), "the checkpoint at t = 1,200 was complete before the kill"
    ckpt = list_checkpoints(out)[-1]
    counted = json.loads((ckpt / "coordinator.json").read_text())["num_events"]
    assert counted <= len(read_events(out / "events.jsonl"))
    _resume_and_compare(out, cfg, tmp_path)
