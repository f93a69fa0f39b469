"""``python -m terl_ray.run``: one TERL run as a Ray population service.

Everything the user can get wrong is checked before Ray starts: the config (fields and
values), the environment (known id, Box action space), the output folder (never
overwritten) and the checkpoint to resume from.

With no arguments it runs the ``quick`` preset: Pendulum-v1, 20,000 steps, n = 5,
which learns visibly and finishes in a few minutes on a 2-core laptop.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from terl_ray.core.config import (GENERATION_ALGOS, ConfigError, RunConfig, load_yaml, merge, run_config, section_of,
                                  to_dict)
from terl_ray.core.envs import check_env
from terl_ray.core.progress import DEFAULT_EVERY_S

#: Presets the CLI starts from when no --config is given (flags override them).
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m terl_ray.run",
        description="Run TERL (Two-stage Evolutionary RL) or one of the methods it is compared with (td3, erl, cemrl, pderl, erl-re2, RLlib ppo / sac) under one protocol, on Ray or in-process.",
    )
    p.add_argument("--env", help="gymnasium id with a Box action space (quick preset: Pendulum-v1)")
    p.add_argument("--algo", choices=["terl", "td3", "erl", "cemrl", "pderl", "erl-re2"],
                   help="terl (default), the td3 single-agent baseline, or the evolutionary baselines "
                        "erl (ERL, TD3 variant), cemrl (CEM-RL), pderl (PDERL, TD3 variant) and erl-re2 (ERL-Re2)")
    p.add_argument("--total-steps", type=int, help="total environment steps of all individuals")
    p.add_argument("--pop-size", type=int, help="population size n (default 5; erl/cemrl/pderl/erl-re2: that "
                   "method's pop_size, default 10, 10, 10, 5)")
    p.add_argument("--seed", type=int, help="master seed (default 0)")
    p.add_argument("--ratio", type=float, help="exploration ratio in [0, 1] (default 0.25)")
    p.add_argument("--schedule", choices=["sequential", "parallel"], help="default parallel")
    p.add_argument("--config", help="YAML file of RunConfig fields (replaces the preset)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="base config when no --config (default quick)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override any config field, e.g. --set td3.batch_size=128 (repeatable)")
    p.add_argument("--out", help="run folder (default runs/<env>-<algo>-s<seed>-<time>); must not exist")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its newest valid checkpoint "
                   "(one that matches its manifest; a damaged one is reported and the next older is used)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="with --resume: also accept a checkpoint written before checkpoint manifests "
                        "(unverified); only for a run folder nobody else could write")
    p.add_argument("--address", help="Ray address: 'auto' or host:port joins a cluster "
                   "(default: $RAY_ADDRESS, else a local Ray with --num-cpus)")
    p.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray (default 2)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar: plain progress lines, as when stderr is not a terminal")
    p.add_argument("--progress-every", type=float, default=DEFAULT_EVERY_S, metavar="SECONDS",
                   help=f"without a bar: at most one progress line per SECONDS (default {DEFAULT_EVERY_S:g})")
    return p


def _parse_set(items: list[str]) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} is invalid: write FIELD=VALUE, e.g. --set td3.batch_size=128")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """The validated config from preset or file, then flags. Raises ConfigError."""
    if args.config:
        base = load_yaml(args.config)
        if args.preset:
            raise ConfigError("--preset and --config both given: use one (the file replaces the preset)")
    else:
        base = PRESETS[args.preset or "quick"]
    flags = {
        "env": args.env,
        "algo": args.algo,
        "total_steps": args.total_steps,
        "seed": args.seed,
        "schedule": args.schedule,
        "terl.pop_size": args.pop_size,
        "terl.ratio": args.ratio,
    }
    overrides = {k: v for k, v in flags.items() if v is not None}
    overrides.update(_parse_set(args.set))
    cfg = run_config(merge({}, base), **overrides)
    if cfg.algo in GENERATION_ALGOS and args.pop_size is not None:
        # --pop-size of a population method is its own population size.
        overrides.pop("terl.pop_size", None)
        overrides.setdefault(f"{section_of(cfg.algo)}.pop_size", args.pop_size)
        cfg = run_config(merge({}, base), **overrides)
    return apply_algo(cfg, schedule_given="schedule" in overrides or "schedule" in base)


def apply_algo(cfg: RunConfig, schedule_given: bool) -> RunConfig:
    """What the chosen algorithm fixes in a validated config (the CLI and
    ``terl_ray.train`` alike). Raises ConfigError for an algorithm this driver cannot run.

    Args:
        cfg: the validated config.
        schedule_given: whether the user chose the schedule (else td3 runs sequential).
    """
    if cfg.algo == "td3":
        # The TD3 baseline is one individual that always trains: n = 1, and ratio 1.0 keeps
        # it in stage 1 (no stage switch in its log), as the Tune grids do. With one
        # individual there is nothing to overlap: the schedule is sequential (a test runs
        # right after the episode that crossed its point) unless one is asked for.
        fixed = {"terl.pop_size": 1, "terl.ratio": 1.0}
        if not schedule_given:
            fixed["schedule"] = "sequential"
        cfg = run_config(to_dict(cfg), **fixed)
    elif cfg.algo in ("ppo", "sac"):
        raise ConfigError(f"algo = {cfg.algo!r} runs through Ray Tune (RLlib): use "
                          "python -m terl_ray.tune tune_configs/baselines_smoke.yaml")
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
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError(
            f"{flag} {str(run_dir)!r} already holds a run: pass --resume {run_dir} to continue it, or a fresh {flag}"
            if flag == "--out" else
            f"{flag}={str(run_dir)!r} already holds a run: give a fresh folder, or continue that run with "
            f"python -m terl_ray.run --resume {run_dir}"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def default_out(cfg: RunConfig) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env}-{cfg.algo}-s{cfg.seed}-{stamp}"


class Prepared:
    """Everything checked and decided before Ray starts."""

    def __init__(self, cfg: RunConfig, run_dir: Path, resume_from: Path | None, kept_events: int,
                 damaged: list | None = None, notes: list[str] | None = None):
        self.cfg, self.run_dir, self.resume_from, self.kept_events = cfg, run_dir, resume_from, kept_events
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


def prepare(argv: list[str] | None = None) -> tuple[argparse.Namespace, Prepared]:
    """Parse and check everything; create (or reopen) the run folder. No Ray yet."""
    from terl_ray.core.checkpoints import choose, probe, step_of
    from terl_ray.core.coordinator import checkpoint_config

    args = build_parser().parse_args(argv)
    if args.trust_checkpoint and not args.resume:
        raise ConfigError("--trust-checkpoint only applies to --resume DIR: drop it, or add --resume")
    if args.resume:
        clash = [f"--{k.replace('_', '-')}" for k in ("env", "algo", "total_steps", "pop_size", "seed", "ratio",
                                                      "schedule", "config", "preset", "out")
                 if getattr(args, k) is not None]
        sets = _parse_set(args.set)
        # Where a run executes (CPUs, threads, placement) may change on resume; what it
        # computes may not.
        clash += [f"--set {k}" for k in sets if not k.startswith("resources.")]
        if clash:
            raise ConfigError(f"--resume continues a run with its own config: drop {', '.join(clash)} "
                              "(only --set resources.* may change on resume)")
        run_dir = Path(args.resume)
        if not run_dir.is_dir():
            raise ConfigError(f"--resume {str(run_dir)!r}: no such run folder")
        if (run_dir / "summary.json").exists() and not _stopped_on_error(run_dir):
            raise ConfigError(f"--resume {str(run_dir)!r}: the run is already complete (summary.json exists)")
        # The newest checkpoint that matches its manifest (damaged newer ones reported);
        # then every file of it is checked to be readable without unpickling any object.
        choice = choose(run_dir, trust=args.trust_checkpoint)
        ckpt = choice.ckpt
        probe(ckpt)
        cfg = checkpoint_config(ckpt)
        if sets:
            cfg = run_config(to_dict(cfg), **sets)
        check_env(cfg.env)
        check_precision(cfg)
        import json

        st = json.loads((ckpt / "coordinator.json").read_text())
        kept = st["num_events"]
        notes = choice.lines()
        redone = steps_redone(run_dir, ckpt, step_of(ckpt))
        if choice.damaged:
            notes.append(f"resuming from the older checkpoint {ckpt.name} instead: {redone} steps since it are redone")
        prep = Prepared(cfg, run_dir, ckpt, kept, damaged=choice.damaged, notes=notes)
        prep.redone = redone
        return args, prep
    cfg = resolve_config(args)
    check_env(cfg.env)
    check_precision(cfg)
    run_dir = new_run_dir(Path(args.out) if args.out else default_out(cfg))
    return args, Prepared(cfg, run_dir, None, 0)


def check_precision(cfg: RunConfig) -> None:
    """``td3.precision`` as this machine would run it: 'bf16' on a CPU without AMX is
    refused here, before Ray starts (the learner checks again where it runs)."""
    if cfg.algo in ("ppo", "sac") or cfg.td3.precision == "float32":
        return
    from terl_ray.core.td3 import resolve_device, resolve_precision

    try:
        resolve_precision(cfg.td3.precision, resolve_device(cfg.td3.device))
    except (ValueError, RuntimeError) as exc:
        raise ConfigError(str(exc)) from None


def init_ray(address: str | None, num_cpus: int) -> None:
    import ray

    address = address or os.environ.get("RAY_ADDRESS")
    if ray.is_initialized():
        return
    if address:
        ray.init(address=address, log_to_driver=True)
    else:
        # address="local": always a fresh local Ray, even if `ray start` left one running.
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=True)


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
            :class:`~terl_ray.core.coordinator_service.CoordinatorService` on a
            :class:`~terl_ray.core.coordinator.LocalPopulation`. The run folder is the same.
        progress_every_s: shortest interval between two progress lines, in seconds.
        quiet: no progress and no summary line (what a stop or a resume does is still
            printed).

    The coordinator writes ``events.jsonl`` (see
    :class:`~terl_ray.core.coordinator_service.CoordinatorService`) and the policy files; this function
    only reads the events, and writes the test table, TensorBoard files (``tb/``), the
    curve and the summary from them, so stopping the driver at any moment loses no event.

    Returns the summary, or None if stopped early (Ctrl-C / SIGTERM /
    ``stop_after_iterations``), in which case a checkpoint has been written and
    ``--resume`` continues the run.
    """
    import threading

    from terl_ray.core.outputs import (TensorBoardLog, finish_run, plot_learning_curve, read_events,
                          remove_partial_checkpoints, truncate_events, write_config, write_tests_csv)
    from terl_ray.core.procinfo import peak_rss_mib
    from terl_ray.core.progress import LineProgress

    mode = "off" if quiet else {True: "bar", False: "lines", None: "off"}.get(progress, progress)  # type: ignore[arg-type]
    if mode not in ("bar", "lines", "off"):
        raise ValueError(f"progress = {progress!r} is invalid: use True/'bar', False/'lines' or None/'off'")
    cfg, run_dir = prep.cfg, prep.run_dir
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
        from terl_ray.core.coordinator import LocalPopulation
        from terl_ray.core.coordinator_service import CoordinatorService
        from terl_ray.core.generations import population_config

        # population_config: a population method's own number of individuals (TERL's cfg as is)
        service = CoordinatorService(cfg, LocalPopulation(population_config(cfg)), run_dir, prep.resume_from,
                                     coordinator_sinks)

        def call(method: str) -> Any:
            return getattr(service, method)()
    else:
        import ray

        from terl_ray.service.actors import start_coordinator

        coord = start_coordinator(cfg, run_dir, prep.resume_from, scheduling, coordinator_sinks)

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
    tb = TensorBoardLog(run_dir, history=events)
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
            events.extend(new)
            tb.add(new)
            if any(e["kind"] == "test" for e in new):
                write_tests_csv(run_dir, events)
                best_test = best_test_return(events)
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
        print("\nstopping: writing a checkpoint ...", flush=True)
        # Queued behind the iteration the coordinator may still be running: that iteration
        # finishes, its events are logged, then the checkpoint counts them.
        call("checkpoint")
        print(f"stopped at t={call('progress')['t']}; continue with: "
              f"python -m terl_ray.run --resume {run_dir}", flush=True)
    except BaseException:
        tb.close()
        raise
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if bar is not None and not stopped:
            bar.close()
    call("close_log")
    events = read_events(events_path)  # the log as the coordinator wrote it: the whole truth
    tb.catch_up(events)
    tb.close()
    write_tests_csv(run_dir, events)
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
        from terl_ray.core.coordinator import list_checkpoints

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


def main(argv: list[str] | None = None) -> int:
    try:
        args, prep = prepare(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        init_ray(args.address, args.num_cpus)
    except Exception as exc:  # noqa: BLE001 - e.g. a node that timed out during startup
        if prep.resume_from is None and prep.run_dir.is_dir() and not any(prep.run_dir.iterdir()):
            prep.run_dir.rmdir()  # nothing was written: leave no empty run folder behind
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        print(f"error: Ray did not start ({first}): retry, or pass --address of a running cluster",
              file=sys.stderr)
        return 3
    summary = execute(prep, progress=not args.no_progress and sys.stderr.isatty(),
                      progress_every_s=args.progress_every)
    if summary is None:
        return 130
    return 1 if summary.get("stopped") else 0


if __name__ == "__main__":
    sys.exit(main())
