"""The driver of one run: everything checked before Ray starts, then the run itself, on
the Ray coordinator actor or in this process, writing the run folder's outputs as its
events arrive.

Shared by the CLI (``python -m terl_ray.run``, a thin parser over this module),
``terl_ray.train`` (:mod:`terl_ray.api`) and the Tune trainable (:mod:`.tune`):

- :func:`prepare_new` / :func:`prepare_resume`: a :class:`Prepared` run (config, run
  folder, checkpoint to resume from), every check done before Ray;
- :func:`apply_algo`: what the chosen algorithm fixes in a validated config;
- :func:`execute`: run (or resume) and write the outputs (after
  :func:`terl_ray.raystart.init_ray`, re-exported here).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from terl_ray.algorithms.registry import method, runs_on
from terl_ray.algorithms.config import RunConfig, run_config
from terl_ray.core.config import ConfigError, to_dict
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.core.outputs import default_out
from terl_ray.core.progress import DEFAULT_EVERY_S
from terl_ray.raystart import init_ray

#: Presets the CLI and ``terl_ray.train`` start from when no config is given (flags override them).
PRESETS: dict[str, dict[str, Any]] = {
    # Short demo: learns Pendulum from about -1200 (random) to about -200 in minutes.
    "quick": {
        "env": "Pendulum-v1",
        "total_steps": 20_000,
        "checkpoint_every": 5_000,
        "td3": {"learning_starts": 1_000},
        "terl": {"test_every": 1_000},
    },
    # The paper's protocol: every default of TERL-SPEC.md (1M steps, n = 5, ...).
    "paper": {},
}



def apply_algo(cfg: RunConfig, schedule_given: bool) -> RunConfig:
    """What the chosen algorithm fixes in a validated config (the CLI and
    ``terl_ray.train`` alike). Raises ConfigError for an algorithm this driver cannot run.

    Args:
        cfg: the validated config.
        schedule_given: whether the user chose the schedule (else td3 runs sequential).
    """
    m = method(cfg.algo)
    if not m.on_cli:
        raise ConfigError(f"algo = {cfg.algo!r} runs through Ray Tune (RLlib): use "
                          "python -m terl_ray.tune tune_configs/baselines_smoke.yaml")
    # What the method fixes (the TD3 baseline: n = 1, ratio 1.0, sequential unless asked).
    fixed = dict(m.fixed)
    if m.sequential_unless_given and not schedule_given:
        fixed["schedule"] = "sequential"
    if fixed:
        cfg = run_config(to_dict(cfg), **fixed)
    return cfg


def _stopped_on_error(run_dir: Path) -> bool:
    """The run's summary says it stopped on an error: it may continue from its last
    (good) checkpoint, e.g. after a fix."""
    import json

    try:
        return bool(json.loads((run_dir / "summary.json").read_text()).get("stopped"))
    except (OSError, ValueError):
        return False


def new_run_dir(run_dir: Path, flag: str = "--out") -> Path:
    """Create a fresh run folder; an existing one that holds anything is refused
    (ConfigError naming ``flag``): a run folder is never overwritten."""
    from terl_ray.core.outputs import check_new_run_dir

    check_new_run_dir(run_dir, flag)
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError(
            f"{flag} {str(run_dir)!r} already holds a run: pass --resume {run_dir} to continue it, or a fresh {flag}"
            if flag == "--out" else
            f"{flag}={str(run_dir)!r} already holds a run: give a fresh folder, or continue that run with "
            f"python -m terl_ray.run --resume {run_dir}"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


class Prepared:
    """Everything checked and decided before Ray starts."""

    def __init__(self, cfg: RunConfig, run_dir: Path, resume_from: Path | None, kept_events: int,
                 damaged: list | None = None, notes: list[str] | None = None, spec: EnvSpec | None = None):
        self.cfg, self.run_dir, self.resume_from, self.kept_events = cfg, run_dir, resume_from, kept_events
        #: The run's environment, resolved once (check_env) and passed down to every layer
        #: (None: execute resolves it).
        self.spec = spec
        #: Newer checkpoints found damaged on --resume, (folder, reason): set aside by execute.
        self.damaged = list(damaged or [])
        #: Lines execute prints before it resumes (damage found, steps redone).
        self.notes = list(notes or [])
        #: Environment steps the log had reached past the checkpoint (None: not known).
        self.redone: int | None = None


def steps_redone(run_dir: Path, ckpt: Path, ckpt_t: int) -> int:
    """Environment steps the run had reached past ``ckpt`` (in its log): what a resume
    from it collects again."""
    from terl_ray.core.outputs import read_events

    last = max((int(e["t"]) for e in read_events(run_dir / "events.jsonl") if isinstance(e.get("t"), int)), default=0)
    return max(0, last - int(ckpt_t))


def prepare_resume(run_dir: Path, sets: dict[str, Any], trust: bool = False) -> Prepared:
    """A resume of ``run_dir`` checked before Ray starts: its newest checkpoint that matches
    its manifest (damaged newer ones reported), every file of it readable without
    unpickling any object, its config with ``sets`` (``resources.*`` only: the caller
    checks) applied. Raises ConfigError (or CheckpointError) naming the fix."""
    import json

    from terl_ray.core.checkpoints import checkpoint_config, choose, probe, step_of

    from terl_ray.core.outputs import hold_run_dir

    if not run_dir.is_dir():
        raise ConfigError(f"--resume {str(run_dir)!r}: no such run folder" if not run_dir.exists() else
                          f"--resume {str(run_dir)!r} is a file: give the run folder (it holds checkpoints/)")
    os.close(hold_run_dir(run_dir))  # refused while another process writes it (execute holds it again)
    if (run_dir / "summary.json").exists() and not _stopped_on_error(run_dir):
        raise ConfigError(f"--resume {str(run_dir)!r}: the run is already complete (summary.json exists)")
    choice = choose(run_dir, trust=trust)
    ckpt = choice.ckpt
    probe(ckpt)
    cfg = checkpoint_config(ckpt, RunConfig)
    if sets:
        cfg = run_config(to_dict(cfg), **sets)
    spec = check_env(cfg.env)
    check_precision(cfg)
    st = json.loads((ckpt / "coordinator.json").read_text())
    kept = st["num_events"]
    notes = choice.lines()
    redone = steps_redone(run_dir, ckpt, step_of(ckpt))
    if choice.damaged:
        notes.append(f"resuming from the older checkpoint {ckpt.name} instead: {redone} steps since it are redone")
    prep = Prepared(cfg, run_dir, ckpt, kept, damaged=choice.damaged, notes=notes, spec=spec)
    prep.redone = redone
    return prep


def prepare_new(cfg: RunConfig, out: Path | None) -> Prepared:
    """A new run of the validated ``cfg`` checked before Ray starts: its environment, its
    precision on this machine, and a fresh run folder (``out``, else
    :func:`~terl_ray.core.outputs.default_out`). Raises ConfigError."""
    spec = check_env(cfg.env)
    check_precision(cfg)
    run_dir = new_run_dir(out if out is not None else default_out(cfg))
    return Prepared(cfg, run_dir, None, 0, spec=spec)


def no_update_note(cfg: RunConfig) -> str | None:
    """A warning for a run that can make few or no gradient updates (``td3.learning_starts``
    past ``total_steps``; an individual trains once the buffer holds that many steps, its
    episode's included, and the parallel schedule may run a little past the budget):
    allowed (a smoke test of the plumbing may want it), said aloud."""
    if runs_on(cfg.algo, "rllib") or cfg.td3.learning_starts <= cfg.total_steps:
        return None
    return (f"warning: td3.learning_starts = {cfg.td3.learning_starts} is above total_steps = "
            f"{cfg.total_steps}: this run makes few or no gradient updates (lower td3.learning_starts to train)")


def check_gpu(cfg: RunConfig, gpus: float | None = None, resuming: bool = False) -> None:
    """A GPU the config asks for (``td3.device: cuda``, ``resources.gpus_per_individual >
    0``) where the run would find none: on this machine (``gpus`` None: in this process or
    on a local Ray it starts; a cluster's workers may have GPUs the driver lacks, so a run
    that joins one is not checked), or on the Ray already connected (``gpus``: its GPU
    count). Raises ConfigError before the run starts, instead of a learner that fails on its
    worker or a Ray that waits for a GPU forever; ``resuming`` words the fix for a resume
    (whose config may not change)."""
    if runs_on(cfg.algo, "rllib"):
        return
    wants = cfg.td3.device.startswith("cuda") or cfg.resources.gpus_per_individual > 0
    if not wants:
        return
    if gpus is None:
        import torch

        if torch.cuda.is_available():
            return
        where = "this machine has none (torch sees no CUDA device)"
    elif gpus > 0:
        return
    else:
        where = "the Ray this process is connected to has none"
    field, value = (("td3.device", cfg.td3.device) if cfg.td3.device.startswith("cuda")
                    else ("resources.gpus_per_individual", cfg.resources.gpus_per_individual))
    fix = ("the run was made for a GPU: resume it where there is one (or join a cluster with GPUs, --address)"
           if resuming else
           "run on the CPU (td3.device: cpu, resources.gpus_per_individual: 0), or join a cluster with GPUs "
           "(--address)")
    raise ConfigError(f"{field} = {value!r} asks for a GPU, but {where}: {fix}")


def check_precision(cfg: RunConfig) -> None:
    """``td3.precision`` as this machine would run it: 'bf16' on a CPU without AMX is
    refused here, before Ray starts (the learner checks again where it runs)."""
    if runs_on(cfg.algo, "rllib") or cfg.td3.precision == "float32":
        return
    from terl_ray.core.td3 import resolve_device, resolve_precision

    try:
        resolve_precision(cfg.td3.precision, resolve_device(cfg.td3.device))
    except (ValueError, RuntimeError) as exc:
        raise ConfigError(str(exc)) from None


def execute(prep: Prepared, progress: bool | str | None = True, stop_after_iterations: int | None = None,
            on_events: Any = None, scheduling: Any = None, coordinator_sinks: Any = (),
            local: bool = False, progress_every_s: float = DEFAULT_EVERY_S, quiet: bool = False) -> dict | None:
    """Run (or resume) on the current Ray, or in this process; write outputs as events arrive.

    Args:
        prep: from :func:`prepare` (or built directly: config, run folder, checkpoint).
        progress: ``True`` or ``"bar"`` draws a progress bar; ``False`` or ``"lines"``
            prints a rounded line per test, at most one per ``progress_every_s``
            (:mod:`terl_ray.core.progress`); ``None`` or ``"off"`` prints no progress.
        stop_after_iterations: stop (with a checkpoint) after this many iterations.
        on_events: called as ``on_events(new_events, run_dir)`` after every iteration
            (the Tune trainable and ``terl_ray.train(progress=...)`` report through it).
        scheduling: a Ray scheduling strategy for all the run's actors (a Tune trial's
            placement group); default: coordinator and buffer on this node, individuals
            spread over the cluster.
        coordinator_sinks: picklable event subscribers run inside the coordinator
            (fault drills: :mod:`terl_ray.core.faults`).
        local: run the coordinator and the population in this process (no Ray at all):
            :class:`~terl_ray.loops.coordinator_service.CoordinatorService` on a
            :class:`~terl_ray.loops.coordinator.LocalPopulation`. The run folder is the same.
        progress_every_s: shortest interval between two progress lines, in seconds.
        quiet: no progress and no summary line (what a stop or a resume does is still
            printed).

    The coordinator writes ``events.jsonl`` (see
    :class:`~terl_ray.loops.coordinator_service.CoordinatorService`) and the policy files; this function
    only reads the events, and writes the test table, TensorBoard files (``tb/``), the
    curve and the summary from them, so stopping the driver at any moment loses no event.

    Returns the summary, or None if stopped early (Ctrl-C / SIGTERM /
    ``stop_after_iterations``), in which case a checkpoint has been written and
    ``--resume`` continues the run.
    """
    from terl_ray.core.outputs import hold_run_dir

    mode = "off" if quiet else {True: "bar", False: "lines", None: "off"}.get(progress, progress)  # type: ignore[arg-type]
    if mode not in ("bar", "lines", "off"):
        raise ValueError(f"progress = {progress!r} is invalid: use True/'bar', False/'lines' or None/'off'")
    cfg, run_dir = prep.cfg, prep.run_dir
    spec = prep.spec if prep.spec is not None else check_env(cfg.env)  # resolved once, passed down
    lock = hold_run_dir(run_dir)  # one writer per run folder, for as long as this call runs
    try:
        return _execute(prep, cfg, run_dir, spec, mode, stop_after_iterations, on_events, scheduling,
                        coordinator_sinks, local, progress_every_s, quiet)
    finally:
        os.close(lock)


def _execute(prep: Prepared, cfg: RunConfig, run_dir: Path, spec: EnvSpec, mode: str,
             stop_after_iterations: int | None, on_events: Any, scheduling: Any, coordinator_sinks: Any,
             local: bool, progress_every_s: float, quiet: bool) -> dict | None:
    """The body of :func:`execute`, with the run folder held."""
    import threading

    from terl_ray.core.outputs import (RunOutputs, finish_run, plot_learning_curve, read_events,
                                       remove_partial_checkpoints, truncate_events, write_config)
    from terl_ray.core.procinfo import peak_rss_mib
    from terl_ray.core.progress import LineProgress

    events_path = run_dir / "events.jsonl"
    if prep.resume_from is not None:
        from terl_ray.core.checkpoints import set_aside

        for line in prep.notes:
            print(line, file=sys.stderr, flush=True)
        set_aside(prep.damaged)  # damaged.step_<t>: kept for a look, never resumed from or pruned
        moved = truncate_events(events_path, prep.kept_events)
        remove_partial_checkpoints(run_dir)
        if (run_dir / "summary.json").exists():  # it stopped on an error: keep that summary aside
            os.replace(run_dir / "summary.json", run_dir / f"summary.stopped.{int(time.time())}.json")
        redone = "" if prep.redone is None else f", {prep.redone} steps redone"
        print(f"resuming {run_dir} from {prep.resume_from.name} ({moved} later events set aside{redone})", flush=True)
    write_config(run_dir, cfg)  # on resume: the checkpoint's config, with any new resources
    events = read_events(events_path)
    if local:
        from terl_ray.loops.coordinator import LocalPopulation
        from terl_ray.loops.coordinator_service import CoordinatorService
        from terl_ray.loops.generations import population_config

        # population_config: a population method's own number of individuals (TERL's cfg as is)
        service = CoordinatorService(cfg, LocalPopulation(population_config(cfg), spec), run_dir, prep.resume_from,
                                     coordinator_sinks, spec=spec)

        def call(method: str) -> Any:
            return getattr(service, method)()
    else:
        import ray

        from terl_ray.service.actors import start_coordinator

        coord = start_coordinator(cfg, run_dir, prep.resume_from, scheduling, coordinator_sinks, spec)

        def call(method: str) -> Any:
            return ray.get(getattr(coord, method).remote())
    t_start = time.perf_counter()
    state = call("progress")
    bar = lines = None
    if mode == "bar":
        from tqdm import tqdm

        bar = tqdm(total=cfg.total_steps, initial=min(state["t"], cfg.total_steps), unit="step",
                   dynamic_ncols=True, desc=f"{cfg.algo} {cfg.env}")
    elif mode == "lines":
        lines = LineProgress(cfg.total_steps, t0=state["t"], every_s=progress_every_s, history=events)
    outputs = RunOutputs(run_dir, history=events)
    best_test = best_test_return(events)
    stopped = False
    iterations = 0
    signals: list[int] = []

    def _sigterm(*_):  # ray job stop sends SIGTERM: stop like Ctrl-C
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    old: dict[int, Any] = {}
    if main_thread:
        if local:
            # In this process the iteration itself would be interrupted half-done: a
            # signal only asks to stop after it (checked between iterations).
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, lambda signum, frame: signals.append(signum))
        else:
            # Both stop like Ctrl-C, whatever handler the caller had installed for SIGINT.
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, _sigterm)
    try:
        done = state["done"]
        # A resumed run always logs its `resumed` record, even one that had finished all its
        # steps (killed before writing its summary): that call only writes the record.
        pending = prep.resume_from is not None
        while not done or pending:
            pending = False
            new = call("run_iteration")
            iterations += 1
            if not quiet:
                for e in new:  # a population method's start: how often its RL actor joins the population
                    if e.get("kind") == "algorithm" and e.get("injection_period") is not None:
                        print(f"{e['algo']}: the RL actor is injected into the population every "
                              f"{e['injection_period']} generation(s)", flush=True)
            if outputs.add(new):
                best_test = best_test_return(outputs.events)
            if on_events is not None:
                on_events(new, run_dir)
            state = call("progress")
            done = state["done"]
            if bar is not None:
                bar.n = min(state["t"], cfg.total_steps)
                bar.set_postfix(stage=state["stage"], best_test=None if best_test is None else round(best_test, 1))
                bar.refresh()
            elif lines is not None:
                lines.update(new, state["t"], state["stage"], done=done)
            if not done and (signals or (stop_after_iterations is not None and iterations >= stop_after_iterations)):
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        stopped = True
        if bar is not None:
            bar.close()
        try:
            print("\nstopping: writing a checkpoint ...", flush=True)
            # Queued behind the iteration the coordinator may still be running: that iteration
            # finishes, its events are logged, then the checkpoint counts them.
            call("checkpoint")
            print(f"stopped at t={call('progress')['t']}; continue with: "
                  f"python -m terl_ray.run --resume {run_dir}", flush=True)
        except BaseException:
            # A second Ctrl-C (or an error) on the way out: the checkpoint is atomic (the last
            # complete one stays), and the TensorBoard files are closed.
            outputs.close()
            raise
    except BaseException:
        outputs.close()
        raise
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if bar is not None and not stopped:
            bar.close()
    call("close_log")
    events = read_events(events_path)  # the log as the coordinator wrote it: the whole truth
    outputs.finish(events)
    plot_learning_curve(run_dir, events, f"{cfg.algo.upper()} on {cfg.env} (seed {cfg.seed})")
    perf = call("perf")
    perf["peak_rss_mib"]["driver"] = peak_rss_mib()
    if not local:
        ray.get(coord.shutdown.remote())
        ray.kill(coord)
    if stopped:
        return None
    wall = events[-1].get("wall_time", time.perf_counter() - t_start) if events else 0.0
    extra: dict[str, Any] = {}
    if state.get("stopped"):
        # Stopped on an error (a non-finite number, a lost buffer): no checkpoint was taken
        # after it, so the last one holds the last good state.
        from terl_ray.core.checkpoints import list_checkpoints

        ckpts = list_checkpoints(run_dir)
        last = f"{ckpts[-1].name} is intact" if ckpts else "none was written yet"
        print(f"error: the run stopped: {state['stopped']}; its last checkpoint ({last}): after a fix, "
              f"continue with python -m terl_ray.run --resume {run_dir}", file=sys.stderr, flush=True)
        extra["stopped"] = state["stopped"]
    return finish_run(run_dir, cfg, events, wall, echo=not quiet,
                      perf={k: v for k, v in perf.items() if k != "individuals"}, **extra)


def best_test_return(events: list[dict]) -> float | None:
    """The highest finite test return_mean of a log (None if there is none)."""
    import math

    vals = [e.get("return_mean") for e in events if e.get("kind") == "test"]
    vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    return max(vals, default=None)


__all__ = ["PRESETS", "Prepared", "apply_algo", "best_test_return", "check_gpu", "check_precision", "default_out",
           "execute", "init_ray", "new_run_dir", "no_update_note", "prepare_new", "prepare_resume", "steps_redone"]
