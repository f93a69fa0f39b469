"""``terl_ray.train``: one run from Python, and what it gives back.

::

    import terl_ray

    result = terl_ray.train(env="Pendulum-v1", total_steps=3000, out="runs/x",
                            terl={"pop_size": 2}, td3={"learning_starts": 500})
    result.tests          # the tests as a pandas DataFrame (tests.csv)
    result.summary        # summary.json as a dict
    result.policy(obs)    # the trained actor: obs -> action (numpy)

The run is the CLI's (``python -m terl_ray.run``): the same config rules, the same run
folder, on Ray (a local Ray is started if none is initialised) or, with ``local=True``,
in this process.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from terl_ray.algorithms.registry import sections
from terl_ray.algorithms.config import RunConfig, run_config, validate
from terl_ray.core.config import ConfigError, from_dict, merge, to_dict
from terl_ray.raystart import cluster_address, start_failure

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from terl_ray.core.policy import Policy

#: The config sections that ``train`` takes as one dict each: the shared ones, then each
#: method's (:func:`terl_ray.algorithms.registry.sections`).
SECTIONS = tuple(dict.fromkeys(("td3", "pso", "terl", "resources", *sections())))

ProgressFn = Callable[[int, dict], None]


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        run_dir: the run folder (every file of the run is there).
        config: the config the run used (after the algorithm's rules, e.g. td3's n = 1).
        summary: ``summary.json`` as a dict.
        tests: ``tests.csv`` as a DataFrame: ``t, stage, individual, return_mean,
            return_std, wall_time``, one row per test.
        policy: the final policy (``policy.pt``: the deployed actor at the end), a
            callable ``obs -> action``; None for a run without one (stopped on a
            non-finite number before its first checkpoint; a population run made before
            those wrote policy files).
        policy_best: the best-tested policy (``policy_best.pt``), or None if the run had
            no test.
    """

    run_dir: Path
    config: RunConfig
    summary: dict
    tests: "pd.DataFrame"
    policy: "Policy | None"
    policy_best: "Policy | None"


def _ray_started() -> bool:
    """Whether this process is already connected to a Ray (then ``train`` uses it as it is)."""
    import ray

    return ray.is_initialized()


def _build_config(config: RunConfig | Mapping[str, Any] | None, preset: str | None,
                  fields_given: dict[str, Any]) -> tuple[RunConfig, bool]:
    """The validated config and whether the schedule was chosen (see ``apply_algo``)."""
    from terl_ray.service.driver import PRESETS

    given = {k: v for k, v in fields_given.items() if v is not None}
    if config is not None:
        if given or preset is not None:
            names = ", ".join(f"{k}=" for k in [*given, *(["preset"] if preset is not None else [])])
            raise ConfigError(f"config= and {names} both given: put every field in the config, "
                              "or pass keywords without config=")
        if isinstance(config, RunConfig):
            # A RunConfig built by hand has not been through validate(); the schedule is
            # its own (there is no telling a default from a choice).
            return validate(from_dict(RunConfig, to_dict(config))), True
        if isinstance(config, Mapping):
            return run_config(dict(config)), "schedule" in config
        raise ConfigError(f"config = {type(config).__name__} is invalid: give a terl_ray.algorithms.config.RunConfig "
                          "or a dict of its fields")
    if preset is not None and preset not in PRESETS:
        raise ConfigError(f"preset = {preset!r} is invalid: choose one of {', '.join(sorted(PRESETS))}")
    base = dict(PRESETS[preset]) if preset is not None else {}
    for name in SECTIONS:
        if name in given and not isinstance(given[name], Mapping):
            raise ConfigError(f"{name} = {given[name]!r} is invalid: give a dict of {name}.* fields, "
                              f"e.g. {name}={{...}}")
    data = merge(base, {k: (dict(v) if k in SECTIONS else v) for k, v in given.items()})
    cfg = run_config(data)
    from terl_ray.algorithms.registry import method

    for key, fixed in method(cfg.algo).fixed.items():  # what the method fixes may not be asked otherwise
        section, name = key.split(".", 1)
        asked = (given.get(section) or {}).get(name, fixed)
        if asked != fixed:
            raise ConfigError(f"algo = {cfg.algo!r} fixes {key} = {fixed!r}, but {section}= asks for {asked!r}: "
                              f"leave {name} out of {section}=")
    return cfg, "schedule" in data


def train(
    env: str | None = None,
    *,
    total_steps: int | None = None,
    seed: int | None = None,
    algo: str | None = None,
    schedule: str | None = None,
    checkpoint_every: int | None = None,
    keep_checkpoints: int | None = None,
    terl: Mapping[str, Any] | None = None,
    td3: Mapping[str, Any] | None = None,
    pso: Mapping[str, Any] | None = None,
    resources: Mapping[str, Any] | None = None,
    rllib: Mapping[str, Any] | None = None,
    erl: Mapping[str, Any] | None = None,
    cemrl: Mapping[str, Any] | None = None,
    pderl: Mapping[str, Any] | None = None,
    erl_re2: Mapping[str, Any] | None = None,
    config: RunConfig | Mapping[str, Any] | None = None,
    preset: str | None = None,
    out: str | Path | None = None,
    local: bool = False,
    progress: ProgressFn | None = None,
    verbose: bool = True,
    address: str | None = None,
    num_cpus: int = 2,
) -> TrainResult:
    """Run TERL (or the TD3 baseline) once and return its result.

    Every value is checked before any work starts: a bad field, an unknown environment or
    an ``out`` folder that already holds a run raises :class:`terl_ray.core.config.ConfigError`
    (one line naming the field and the fix), before Ray starts or any file is written.

    Args:
        env: gymnasium id with a Box action space (default: the config's, Pendulum-v1).
        total_steps, seed, algo, schedule, checkpoint_every, keep_checkpoints: the
            top-level fields of :class:`~terl_ray.algorithms.config.RunConfig`.
        terl, td3, pso, resources, rllib, erl, cemrl, pderl, erl_re2: one dict per config
            section (``erl_re2`` for ``algo='erl-re2'``), e.g.
            ``td3={"learning_starts": 500, "hidden_sizes": [64, 64]}``.
        config: instead of the keywords above, a whole ``RunConfig`` (or a dict in the
            YAML layout); giving both is an error.
        preset: start from a CLI preset ('quick' or 'paper') instead of the defaults
            (the defaults are the paper's protocol: 1M steps, n = 5).
        out: the run folder; it must not hold a run (default
            ``runs/<env>-<algo>-s<seed>-<time>`` under the current directory).
        local: run in this process, without Ray (``Coordinator`` on a
            ``LocalPopulation``): the same run folder, one process. It sets torch's
            thread count of this process to ``td3.torch_threads``.
        progress: called as ``progress(t, metrics)`` after every test, with ``t`` the
            step count and ``metrics`` the namespaced metrics of the test
            (``test/return_mean``, ``controller/stage``, ``pso/updates``,
            ``perf/env_steps_per_s``, ...: the run's TensorBoard tags).
        verbose: show progress (a bar on a terminal, else a rounded line per test, at
            most one per 30 s) and the summary line.
        address: Ray address to join when Ray is not initialised yet ('auto',
            'host:port'; default ``$RAY_ADDRESS``, else a local Ray with ``num_cpus``).
        num_cpus: CPUs of the local Ray that is started when none is initialised.

    Returns:
        A :class:`TrainResult` (run folder, config, summary, tests, policies).

    Raises:
        ConfigError: invalid input (nothing was started or written).
        KeyboardInterrupt: the run was stopped (Ctrl-C, or the notebook's interrupt); it
            wrote a checkpoint and ``policy.pt`` first, and ``python -m terl_ray.run
            --resume RUN_DIR`` continues it.
    """
    from terl_ray.core.envs import check_env
    from terl_ray.service.driver import (Prepared, apply_algo, check_gpu, check_precision, default_out, execute,
                                         init_ray, new_run_dir, no_update_note)

    cfg, schedule_given = _build_config(config, preset, {
        "env": env, "total_steps": total_steps, "seed": seed, "algo": algo, "schedule": schedule,
        "checkpoint_every": checkpoint_every, "keep_checkpoints": keep_checkpoints,
        "terl": terl, "td3": td3, "pso": pso, "resources": resources, "rllib": rllib,
        "erl": erl, "cemrl": cemrl, "pderl": pderl, "erl_re2": erl_re2,
    })
    cfg = apply_algo(cfg, schedule_given)
    spec = check_env(cfg.env)
    check_precision(cfg)
    if local or not (cluster_address(address) or _ray_started()):
        check_gpu(cfg)  # in this process, or on a local Ray it starts: this machine's GPUs
    elif _ray_started():
        import ray

        check_gpu(cfg, gpus=float(ray.cluster_resources().get("GPU", 0)))  # the Ray it will use
    note = no_update_note(cfg)
    if note and verbose:
        print(note, file=sys.stderr)
    if progress is not None and not callable(progress):
        raise ConfigError(f"progress = {progress!r} is invalid: give a function progress(t, metrics), or None")
    run_dir = new_run_dir(Path(out) if out is not None else default_out(cfg), flag="out")
    if not local:
        try:
            init_ray(address, num_cpus)
        except Exception as exc:  # noqa: BLE001 - e.g. a node that timed out during startup
            if not any(run_dir.iterdir()):
                run_dir.rmdir()  # nothing was written: leave no empty run folder behind
            raise RuntimeError(start_failure(exc, "retry, pass address= of a running cluster, "
                                                "or train(..., local=True)")) from exc

    on_events = None
    if progress is not None:
        from terl_ray.core.outputs import metrics_of_test

        seen: list[dict] = []

        def on_events(new: list[dict], _run_dir: Path) -> None:
            seen.extend(new)
            for e in new:
                if e.get("kind") == "test":
                    m = metrics_of_test(e, seen)
                    progress(m.pop("t"), m)

    summary = execute(Prepared(cfg, run_dir, None, 0, spec=spec), progress="bar" if sys.stderr.isatty() else "lines",
                      on_events=on_events, local=local, quiet=not verbose)
    if summary is None:
        raise KeyboardInterrupt(f"the run was stopped; it wrote a checkpoint and policy.pt in {run_dir}; "
                                f"continue it with: python -m terl_ray.run --resume {run_dir}")
    return result_of(run_dir)


def result_of(run_dir: str | Path) -> TrainResult:
    """The :class:`TrainResult` of a finished run folder (any run, however it was made)."""
    import json

    import pandas as pd
    import yaml

    from terl_ray.algorithms.policies import load_policy
    from terl_ray.core.policy import policy_path

    run_dir = Path(run_dir)
    if not (run_dir / "summary.json").is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} holds no summary.json: the run has not finished")
    cfg = from_dict(RunConfig, yaml.safe_load((run_dir / "config.yaml").read_text()))
    best = policy_path(run_dir, "best")
    final = policy_path(run_dir, "final")
    return TrainResult(
        run_dir=run_dir,
        config=cfg,
        summary=json.loads((run_dir / "summary.json").read_text()),
        tests=pd.read_csv(run_dir / "tests.csv"),
        policy=load_policy(run_dir, "final") if final.is_file() else None,
        policy_best=load_policy(run_dir, "best") if best.is_file() else None,
    )
