"""``python -m terl_ray.tune tune_configs/NAME.yaml [--smoke] [--resume]``: grids on Ray Tune.

Each Tune trial is one complete TERL run: the trial's function starts the run's
coordinator actor, which starts the buffer and the population, all inside the trial's
placement group. The group counts the whole population (one bundle per individual plus
one for the trial's driver), so trials share a cluster correctly.

The trial folder holds our run files (``config.yaml``, ``events.jsonl``, ``tests.csv``,
``learning_curve.png``, ``summary.json``, ``policy.pt``, ``policy_best.pt``, ``tb/``,
``checkpoints/``) beside Tune's own
(``result.json``, ``progress.csv``, TensorBoard ``events.out.tfevents.*``, Tune's
``checkpoint_*``). A metric dict is reported at every test (every ``terl.test_every``
steps), with a Tune checkpoint attached whenever the run wrote one (every
``checkpoint_every`` steps); an interrupted experiment resumes from those.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from .config import ConfigError, RunConfig, from_dict, to_dict, validate
from .experiment import Experiment, load_experiment, trial_name
# The metric names of a trial are the run folder's TensorBoard tags too: one mapping.
from .outputs import metrics_of_test as _metrics

DEFAULT_STORAGE = "runs/tune"


def trial_bundles(run: dict, cpus_driver: float = 0.1) -> list[dict[str, float]]:
    """Placement-group bundles of one trial: its driver, then one per individual (a
    population method's count: generations.population_size)."""
    from .generations import population_size

    cfg = from_dict(RunConfig, run)
    ind: dict[str, float] = {"CPU": float(cfg.resources.cpus_per_individual or 1.0)}
    if cfg.resources.gpus_per_individual:
        ind["GPU"] = float(cfg.resources.gpus_per_individual)
    driver = {"CPU": float(cpus_driver) + float(cfg.resources.cpus_buffer)}
    return [driver] + [dict(ind) for _ in range(population_size(cfg))]


def _tune_checkpoint(run_dir: Path, step_dir: Path):
    """A Tune checkpoint holding our checkpoint folder and the files up to it.

    Files are hard-linked where possible (no copy of the buffer); Tune persists them.
    """
    from ray import tune

    tmp = Path(tempfile.mkdtemp(prefix="terl_tune_ckpt_"))
    dst = tmp / "checkpoints" / step_dir.name
    try:
        shutil.copytree(step_dir, dst, copy_function=os.link)
    except OSError:
        shutil.copytree(step_dir, dst)
    for name in ("events.jsonl", "config.yaml", "tests.csv"):
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, tmp / name)
    return tune.Checkpoint.from_directory(str(tmp))


def restore_trial(run_dir: Path, state_file: str) -> tuple[Path | None, int]:
    """Inside a trial: unpack the Tune checkpoint being restored, if any, into the trial
    folder (its latest step folder, and the run files up to it where the folder lacks
    them). Returns (checkpoint folder to resume from, events to keep), or (None, 0) for a
    fresh trial. ``state_file`` is the checkpoint's JSON that records ``num_events``."""
    from ray import tune

    ckpt = tune.get_checkpoint()
    if ckpt is None:
        return None, 0
    with ckpt.as_directory() as d:
        src = Path(d)
        step = sorted((src / "checkpoints").iterdir())[-1]
        dst = run_dir / "checkpoints" / step.name
        if not dst.exists():
            shutil.copytree(step, dst)
        for name in ("events.jsonl", "config.yaml", "tests.csv"):
            if not (run_dir / name).exists() and (src / name).exists():
                shutil.copy2(src / name, run_dir / name)
    return dst, int(json.loads((dst / state_file).read_text())["num_events"])


def trial_reporter():
    """An ``on_events`` callback for a trial: ``tune.report`` at every test (TERL's metric
    names, :func:`terl_ray.outputs.metrics_of_test`), with a Tune checkpoint attached to the
    last report of a batch of events that wrote a run checkpoint (reported alone when no
    test came with it)."""
    from ray import tune

    seen: list[dict] = []

    def report(new: list[dict], rd: Path) -> None:
        seen.extend(new)
        tests = [e for e in new if e["kind"] == "test"]
        ckpts = [e for e in new if e["kind"] == "checkpoint"]
        for j, e in enumerate(tests):
            last = j == len(tests) - 1
            checkpoint = _tune_checkpoint(rd, rd / ckpts[-1]["path"]) if (last and ckpts) else None
            tune.report(_metrics(e, seen), checkpoint=checkpoint)
        if ckpts and not tests:
            last_test = next((e for e in reversed(seen) if e["kind"] == "test"), None)
            m = _metrics(last_test, seen) if last_test else {"t": int(ckpts[-1]["t"])}
            tune.report(m, checkpoint=_tune_checkpoint(rd, rd / ckpts[-1]["path"]))

    return report


def terl_trainable(config: dict) -> None:
    """The Tune function trainable: one TERL (or TD3, ERL, CEM-RL) run per trial."""
    import ray
    from ray import tune
    from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

    from .run import Prepared, execute

    cfg = validate(from_dict(RunConfig, config["run"]))
    run_dir = Path(tune.get_context().get_trial_dir())
    run_dir.mkdir(parents=True, exist_ok=True)
    resume_from, kept = restore_trial(run_dir, "coordinator.json")
    pg = ray.util.get_current_placement_group()
    scheduling = PlacementGroupSchedulingStrategy(pg, placement_group_capture_child_tasks=True) if pg else None
    summary = execute(Prepared(cfg, run_dir, resume_from, kept), progress=False,
                      on_events=trial_reporter(), scheduling=scheduling)
    if summary is None:
        raise RuntimeError("the run was stopped before it finished")


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m terl_ray.tune", description="Run a TERL experiment grid on Ray Tune.")
    p.add_argument("config", help="grid file, e.g. tune_configs/smoke.yaml")
    p.add_argument("--smoke", action="store_true", help="shrink every trial to a short budget (a quick check)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted experiment of the same name")
    p.add_argument("--storage", default=None, help=f"where experiments go (default {DEFAULT_STORAGE})")
    p.add_argument("--address", help="Ray address ('auto' joins a cluster; default $RAY_ADDRESS, else local)")
    p.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray (default 2)")
    p.add_argument("--dry-run", action="store_true", help="validate and list the trials, run nothing")
    return p


def prepare(argv: list[str] | None) -> tuple[argparse.Namespace, Experiment, Path]:
    args = build_parser().parse_args(argv)
    exp = load_experiment(args.config, smoke=args.smoke)
    default_cpi = float(exp.tune.get("cpus_per_individual", 1.0))
    trials = []
    for c in exp.trials:
        if c.algo in ("ppo", "sac"):
            trials.append(c)
            continue
        if c.resources.cpus_per_individual is None:
            c = from_dict(RunConfig, {**to_dict(c), "resources": {**to_dict(c.resources),
                                                                  "cpus_per_individual": default_cpi}})
        trials.append(validate(c))
    exp.trials = trials
    storage = Path(args.storage or exp.tune.get("storage_path") or DEFAULT_STORAGE).resolve()
    exp_dir = storage / exp.name
    if args.resume and not exp_dir.is_dir():
        raise ConfigError(f"--resume: no experiment at {exp_dir}: run without --resume to start it")
    if not args.resume and exp_dir.exists() and any(exp_dir.iterdir()):
        raise ConfigError(f"experiment folder {exp_dir} already exists: pass --resume to continue it, "
                          "or --storage elsewhere")
    return args, exp, storage


def trial_trainable(config: dict) -> None:
    """The Tune function trainable of every grid, chosen per trial by ``config["run"]["algo"]``:
    terl/td3/erl/cemrl trials run :func:`terl_trainable`, ppo/sac trials the RLlib baseline
    (:func:`terl_ray.baselines.rllib.rllib_trainable`). So one grid may mix them."""
    from .baselines import RLLIB_ALGOS

    if config["run"].get("algo") in RLLIB_ALGOS:
        from .baselines.rllib import rllib_trainable

        return rllib_trainable(config)
    return terl_trainable(config)


def trial_resources(run: dict, cpus_driver: float = 0.1) -> list[dict[str, float]]:
    """Placement-group bundles of one trial, chosen per trial like :func:`trial_trainable`."""
    from .baselines import RLLIB_ALGOS

    if run.get("algo") in RLLIB_ALGOS:
        from .baselines.rllib import rllib_bundles

        return rllib_bundles(run)
    return trial_bundles(run, cpus_driver)


def _trainable_for(exp: Experiment):
    from ray import tune

    cpus_driver = float(exp.tune.get("cpus_driver", 0.1))
    return tune.with_resources(
        trial_trainable, lambda spec: tune.PlacementGroupFactory(trial_resources(spec["run"], cpus_driver))
    )


def run_experiment(args: argparse.Namespace, exp: Experiment, storage: Path):
    import ray
    from ray import tune

    from .run import init_ray

    init_ray(args.address, args.num_cpus)
    trainable = _trainable_for(exp)
    exp_dir = storage / exp.name
    if args.resume:
        tuner = tune.Tuner.restore(str(exp_dir), trainable=trainable, resume_unfinished=True,
                                   resume_errored=True)
    else:
        by_name = {trial_name(c): c for c in exp.trials}

        def _name(trial) -> str:
            return trial_name(from_dict(RunConfig, trial.config["run"]))

        tuner = tune.Tuner(
            trainable,
            param_space={"run": tune.grid_search([to_dict(c) for c in by_name.values()])},
            tune_config=tune.TuneConfig(
                max_concurrent_trials=exp.tune.get("max_concurrent_trials"),
                trial_name_creator=_name,
                trial_dirname_creator=_name,
            ),
            run_config=tune.RunConfig(
                name=exp.name,
                storage_path=str(storage),
                checkpoint_config=tune.CheckpointConfig(num_to_keep=int(exp.tune.get("num_to_keep", 2))),
                failure_config=tune.FailureConfig(max_failures=2),
                # Our run files are written in the trial's node-local folder: sync them to
                # storage too (Tune syncs only its own files by default on multi-node).
                sync_config=tune.SyncConfig(sync_artifacts=True),
                verbose=1,
            ),
        )
    results = tuner.fit()
    errors = [r for r in results if r.error]
    rows = []
    for r in results:
        m = r.metrics or {}
        rows.append((Path(r.path).name, m.get("t"), m.get("test/return_mean")))
    print(f"experiment {exp.name}: {len(results)} trials, {len(errors)} errored; results in {exp_dir}")
    for name, t, ret in sorted(rows):
        print(f"  {name:48s} t={t} test/return_mean={ret}")
    return results


def main(argv: list[str] | None = None) -> int:
    try:
        args, exp, storage = prepare(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        print(f"{exp.name}: {len(exp.trials)} trials -> {storage / exp.name}")
        for c in exp.trials:
            print(f"  {trial_name(c)}  total_steps={c.total_steps}")
        return 0
    import ray

    results = run_experiment(args, exp, storage)
    ray.shutdown()
    return 1 if any(r.error for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
