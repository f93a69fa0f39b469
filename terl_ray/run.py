"""``python -m terl_ray.run``: one TERL run as a Ray population service.

Everything the user can get wrong is checked before Ray starts: the config (fields and
values), the environment (known id, Box action space), the output folder (never
overwritten) and the checkpoint to resume from.

With no arguments it runs the ``quick`` preset: Pendulum-v1, 20,000 steps, n = 5,
which learns visibly and finishes in a few minutes on a 2-core laptop.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from terl_ray.algorithms.registry import method, names, runs_on
from terl_ray.algorithms.config import RunConfig, run_config
from terl_ray.core.config import ConfigError, load_yaml, merge, parse_set
from terl_ray.core.progress import DEFAULT_EVERY_S
from terl_ray.raystart import cluster_address, start_failure
# The library this CLI calls, re-exported for scripts and tests that import it from here.
from terl_ray.service.driver import (PRESETS, Prepared, apply_algo, best_test_return, check_gpu, check_precision,
                                     default_out, execute, init_ray, new_run_dir, no_update_note, prepare_new,
                                     prepare_resume, steps_redone)

#: ``--set`` items as overrides (:func:`terl_ray.core.config.parse_set`), under its old name.
_parse_set = parse_set


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m terl_ray.run",
        description="Run TERL (Two-stage Evolutionary RL) or one of the methods it is compared with (td3, erl, cemrl, pderl, erl-re2, RLlib ppo / sac) under one protocol, on Ray or in-process.",
    )
    p.add_argument("--env", help="gymnasium id with a Box action space (quick preset: Pendulum-v1)")
    p.add_argument("--algo", choices=names(cli=True),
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
    sets = parse_set(args.set)
    overrides.update(sets)
    algo = overrides.get("algo", base.get("algo", "terl"))
    if algo in names() and runs_on(algo, "generations") and args.pop_size is not None:
        # --pop-size of a population method is its own population size.
        overrides.pop("terl.pop_size", None)
        overrides.setdefault(f"{method(algo).section}.pop_size", args.pop_size)
    cfg = run_config(merge({}, base), **overrides)
    # What the method fixes (the TD3 baseline: n = 1, ratio 1.0) may not be asked otherwise.
    flag_of = {"terl.pop_size": "--pop-size", "terl.ratio": "--ratio"}
    for key, fixed in method(cfg.algo).fixed.items():
        if key in overrides and overrides[key] != fixed:
            asked = f"--set {key}" if key in sets else flag_of[key]
            raise ConfigError(f"--algo {cfg.algo} fixes {key} = {fixed!r}, but {asked} asks for "
                              f"{overrides[key]!r}: drop {asked}")
    return apply_algo(cfg, schedule_given="schedule" in overrides or "schedule" in base)


def prepare(argv: list[str] | None = None) -> tuple[argparse.Namespace, Prepared]:
    """Parse and check everything; create (or reopen) the run folder. No Ray yet."""
    args = build_parser().parse_args(argv)
    if args.num_cpus < 1:
        raise ConfigError(f"--num-cpus {args.num_cpus} is invalid: give at least 1 CPU for the local Ray")
    if not args.progress_every >= 0:
        raise ConfigError(f"--progress-every {args.progress_every} is invalid: give a number of seconds >= 0")
    if args.trust_checkpoint and not args.resume:
        raise ConfigError("--trust-checkpoint only applies to --resume DIR: drop it, or add --resume")
    if args.resume:
        clash = [f"--{k.replace('_', '-')}" for k in ("env", "algo", "total_steps", "pop_size", "seed", "ratio",
                                                      "schedule", "config", "preset", "out")
                 if getattr(args, k) is not None]
        sets = parse_set(args.set)
        # Where a run executes (CPUs, threads, placement) may change on resume; what it
        # computes may not.
        clash += [f"--set {k}" for k in sets if not k.startswith("resources.")]
        if clash:
            raise ConfigError(f"--resume continues a run with its own config: drop {', '.join(clash)} "
                              "(only --set resources.* may change on resume)")
        prep = prepare_resume(Path(args.resume), sets, trust=args.trust_checkpoint)
        if cluster_address(args.address) is None:
            check_gpu(prep.cfg, resuming=True)
        return args, prep
    cfg = resolve_config(args)
    if cluster_address(args.address) is None:
        check_gpu(cfg)  # a local Ray: this machine's GPUs are all the run gets
    return args, prepare_new(cfg, Path(args.out) if args.out else None)


def main(argv: list[str] | None = None) -> int:
    try:
        args, prep = prepare(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    note = no_update_note(prep.cfg)
    if note:
        print(note, file=sys.stderr)
    try:
        init_ray(args.address, args.num_cpus)
    except Exception as exc:  # noqa: BLE001 - e.g. a node that timed out during startup
        if prep.resume_from is None and prep.run_dir.is_dir() and not any(prep.run_dir.iterdir()):
            prep.run_dir.rmdir()  # nothing was written: leave no empty run folder behind
        print(f"error: {start_failure(exc)}", file=sys.stderr)
        return 3
    try:
        summary = execute(prep, progress=not args.no_progress and sys.stderr.isatty(),
                          progress_every_s=args.progress_every)
    except ConfigError as exc:  # the run folder taken by another process since prepare
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if summary is None:
        return 130
    return 1 if summary.get("stopped") else 0


__all__ = ["PRESETS", "Prepared", "apply_algo", "best_test_return", "build_parser", "check_precision", "default_out",
           "execute", "init_ray", "main", "new_run_dir", "prepare", "resolve_config", "steps_redone"]


if __name__ == "__main__":
    sys.exit(main())
