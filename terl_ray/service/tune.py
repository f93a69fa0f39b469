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
``checkpoint_every`` steps); an interrupted experiment resumes from those
(``--resume``: finished trials stay finished, unfinished and errored ones continue from
their latest Tune checkpoint; a grid stopped before every trial finished prints that
command and exits with 130). Each trial also writes ``commit.txt``: the commit of the
tree that started it, then one line per start and the finish.

``--export DIR`` runs nothing: it copies every finished trial's small files into
``DIR/<env>/<variant>-s<seed>/`` (``config.yaml``, ``tests.csv``, ``summary.json``, the
event log gzipped as ``events.jsonl.gz``, ``learning_curve.png``, ``commit.txt``), the
layout of the studies' ``results/`` folders (:func:`export_results`).

``--skip-exported DIR`` starts the grid without the trials whose results are already in
``DIR`` (a finished run of the same config at ``DIR/<env>/<variant>-s<seed>/``), so a grid
whose experiment folder is gone (a new machine) runs only what is left; the skipped trials
are recorded in the experiment folder (``skipped_trials.json``) and stay out of
``--resume``, ``--export`` and the count of unfinished trials (:func:`exported_trials`); a
note names skipped results made at another commit whose ``terl_ray/`` differs
(:func:`skipped_commit_note`).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from terl_ray.algorithms.registry import runs_on
from terl_ray.algorithms.config import RunConfig, validate
from terl_ray.core.config import ConfigError, from_dict, to_dict
from terl_ray.core.envs import check_env
from terl_ray.raystart import cluster_address
from terl_ray.service.experiment import Experiment, load_experiment, trial_name
from terl_ray.service.trials import restore_trial, trial_bundles, trial_reporter

DEFAULT_STORAGE = "runs/tune"


def terl_trainable(config: dict) -> None:
    """The Tune function trainable: one TERL (or TD3, ERL, CEM-RL) run per trial."""
    import ray
    from ray import tune
    from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

    from terl_ray.service.driver import Prepared, execute

    cfg = validate(from_dict(RunConfig, config["run"]))
    run_dir = Path(tune.get_context().get_trial_dir())
    run_dir.mkdir(parents=True, exist_ok=True)
    resume_from, kept = _restore_held(run_dir, "coordinator.json")
    pg = ray.util.get_current_placement_group()
    scheduling = PlacementGroupSchedulingStrategy(pg, placement_group_capture_child_tasks=True) if pg else None
    note_commit(run_dir, "started")
    summary = execute(Prepared(cfg, run_dir, resume_from, kept), progress=False,
                      on_events=trial_reporter(), scheduling=scheduling)
    if summary is None:
        raise RuntimeError("the run was stopped before it finished")
    note_commit(run_dir, "finished")


#: How long a restored trial waits for its folder to be let go by the attempt before it (a
#: process Tune has given up on may take a moment to die).
RESTORE_WAIT_S = 60.0


def _restore_held(run_dir: Path, state_file: str) -> tuple[Path | None, int]:
    """:func:`~terl_ray.service.trials.restore_trial` with the trial folder held (the
    run's own lock, :func:`~terl_ray.core.outputs.hold_run_dir`), so that nothing is copied
    into or set aside in a folder another process still writes; the run holds it again
    as it starts."""
    from terl_ray.core.outputs import hold_run_dir

    lock = hold_run_dir(run_dir, wait_s=RESTORE_WAIT_S)
    try:
        return restore_trial(run_dir, state_file)
    finally:
        os.close(lock)


#: The checkout ``terl_ray`` is imported from.
_TREE = Path(__file__).resolve().parents[2]


def _git(root: Path, *argv: str) -> str | None:
    """The output of ``git -C root ARGV``, or None where git is missing or fails."""
    try:
        out = subprocess.run(["git", "-C", str(root), *argv], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def source_commit() -> str:
    """The commit of the tree ``terl_ray`` is imported from, ``+dirty`` when terl_ray/ has
    uncommitted changes, or ``unknown`` outside a git checkout."""
    head = (_git(_TREE, "rev-parse", "HEAD") or "").strip()
    dirty = _git(_TREE, "status", "--porcelain", "--", "terl_ray")
    if not head or dirty is None:
        return "unknown"
    return head + ("+dirty" if dirty.strip() else "")


def note_commit(run_dir: Path, what: str) -> None:
    """Append to the trial's ``commit.txt`` (first line: the commit that started it; then
    one line per start and the finish, with the time and the load, as the study script
    writes it). A start from another commit says so on its line."""
    path = Path(run_dir) / "commit.txt"
    commit = source_commit()
    first = path.read_text().splitlines()[0] if path.is_file() and path.stat().st_size else None
    try:
        load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        load = "unknown"
    line = f"{what} {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}, load {load}"
    if first is not None and commit != first:
        line += f", commit {commit}"
    with open(path, "a") as fh:
        if first is None:
            fh.write(commit + "\n")
        fh.write(line + "\n")


# --------------------------------------------------------------------------- export

#: The files of a finished trial that :func:`export_results` copies (the event log goes
#: gzipped; the optional ones are copied where they exist).
EXPORT_FILES = ("config.yaml", "tests.csv", "summary.json")
EXPORT_OPTIONAL = ("learning_curve.png", "commit.txt")


def read_summary(folder: Path) -> dict | None:
    """``folder/summary.json`` (a trial's or an exported result's), or None where it is
    missing or unreadable (cut off mid-write, not a JSON mapping)."""
    try:
        data = json.loads((Path(folder) / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def trial_finished(trial_dir: Path) -> bool:
    """The trial in ``trial_dir`` ran to its budget: its summary.json exists and does not
    say the run stopped (on an error, or a Ctrl-C before its end)."""
    summary = read_summary(trial_dir)
    return summary is not None and not summary.get("stopped")


def unfinished_trials(exp: Experiment, exp_dir: str | Path) -> list[str]:
    """The grid's trials (by name) that have not finished under ``exp_dir``."""
    return [trial_name(c) for c in exp.trials if not trial_finished(Path(exp_dir) / trial_name(c))]


def resume_command(args: argparse.Namespace) -> str:
    """The command that continues this experiment: the same grid file and storage (and
    ``--smoke`` / ``--address`` / ``--num-cpus`` where given), with ``--resume``."""
    cmd = ["python", "-m", "terl_ray.tune", args.config]
    if args.smoke:
        cmd.append("--smoke")
    if args.storage:
        cmd += ["--storage", args.storage]
    if args.address:
        cmd += ["--address", args.address]
    if args.num_cpus != 2:
        cmd += ["--num-cpus", str(args.num_cpus)]
    return " ".join(shlex.quote(c) for c in cmd + ["--resume"])


def resume_hint(args: argparse.Namespace, exp: Experiment, exp_dir: str | Path) -> str | None:
    """``N of M trials not finished; continue with: <command>``, or None when every trial
    of the grid has finished."""
    left = unfinished_trials(exp, exp_dir)
    if not left:
        return None
    return f"{len(left)} of {len(exp.trials)} trials not finished; continue with: {resume_command(args)}"


def _same_run(trial_cfg: RunConfig, grid_cfg: RunConfig) -> bool:
    """The trial ran the grid's config (where it runs, ``resources``, may differ)."""
    a, b = to_dict(trial_cfg), to_dict(grid_cfg)
    a.pop("resources"), b.pop("resources")
    return a == b


def _ran_the_grid_config(folder: Path, cfg: RunConfig) -> bool:
    """``folder/config.yaml`` (a trial's or an exported result's) is the grid's ``cfg``."""
    from terl_ray.core.config import load_yaml

    return _same_run(validate(from_dict(RunConfig, load_yaml(folder / "config.yaml"))), cfg)


#: In an experiment folder started with ``--skip-exported``: the trials it left out.
SKIPPED_FILE = "skipped_trials.json"


def exported_trials(exp: Experiment, dest: str | Path) -> list[tuple[str, str]]:
    """The grid's trials whose results are already in ``dest`` (``--skip-exported``):
    ``(trial name, "<env>/<variant>-s<seed>")`` for each ``dest/<env>/<variant>-s<seed>/``
    holding a finished run of the trial's config.

    Raises ConfigError, before anything runs, when ``dest`` is not a folder or holds no
    result of the grid (a wrong folder would rerun the whole grid), or a result folder there
    holds a run that stopped before its end, an unreadable file, or a run of another config
    (the grid file, or ``--smoke``, changed it): skipping it would leave a hole, running it
    would meet a conflict at ``--export``.
    """
    dest = Path(dest)
    if not dest.is_dir():
        raise ConfigError(f"--skip-exported: no folder {dest}: pass the folder that --export wrote to")
    found = []
    for cfg, rname in zip(exp.trials, exp.result_names()):
        dst = dest / cfg.env / rname
        if not (dst / "summary.json").is_file():
            continue
        summary = read_summary(dst)
        if summary is None:
            raise ConfigError(f"--skip-exported: {dst}/summary.json is unreadable: restore it, "
                              "or move the folder away to run that trial again")
        if summary.get("stopped"):
            raise ConfigError(f"--skip-exported: {dst} holds a run that stopped before its end: "
                              "move it away to run that trial again")
        try:
            same = _ran_the_grid_config(dst, cfg)
        except ConfigError as exc:
            raise ConfigError(f"--skip-exported: {dst}: {exc}") from None
        if not same:
            raise ConfigError(f"--skip-exported: {dst}/config.yaml is not the grid's config for {trial_name(cfg)}: "
                              "the grid file (or --smoke) changed it since that run (restore the file, "
                              "or use another results folder)")
        found.append((trial_name(cfg), f"{cfg.env}/{rname}"))
    if not found:
        raise ConfigError(f"--skip-exported: {dest} holds no result of this grid (expected "
                          f"{dest}/<env>/<variant>-s<seed>/summary.json): check the folder, "
                          "or run without --skip-exported to start every trial")
    return found


def skipped_commit_note(dest: str | Path, skipped: list[tuple[str, str]], here: str | None = None,
                        root: str | Path | None = None) -> str | None:
    """A one-line note when results that ``--skip-exported`` leaves out were made at another
    commit than the tree about to run the rest (``here``, by default :func:`source_commit`;
    ``root`` the git checkout to compare in): the commits, and the files of ``terl_ray/``
    that differ between them (``git diff --name-only``), so that the user can check that
    the learner and controller are the skipped runs' (a grid mixing two learners measures
    neither). None when every result is from this commit or ``terl_ray/`` is the same in both.
    """
    here = here or source_commit()
    root = Path(root) if root is not None else _TREE
    by_commit: dict[str, int] = {}
    for _, result in skipped:
        path = Path(dest) / result / "commit.txt"
        try:
            first = path.read_text().splitlines()[0].strip() if path.is_file() else ""
        except (OSError, IndexError):
            first = ""
        by_commit[first or "unknown"] = by_commit.get(first or "unknown", 0) + 1
    head, here_dirty = here.removesuffix("+dirty"), here.endswith("+dirty")
    parts = []
    for commit, n in sorted(by_commit.items()):
        if commit == "unknown":
            parts.append(f"{n} without a commit.txt naming their commit")
            continue
        if commit == here:
            continue
        dirty = commit.endswith("+dirty")
        what = f"{n} at {commit[:7]}" + (" (with uncommitted terl_ray/ changes)" if dirty else "")
        if head != "unknown":
            out = _git(root, "diff", "--name-only", commit.removesuffix("+dirty"), head, "--", "terl_ray")
            if out is None:
                what += ", a commit this repository does not have"
            elif files := [f.removeprefix("terl_ray/") for f in out.split()]:
                what += (f", terl_ray/ differing in {len(files)} files ({', '.join(files[:6])}"
                         f"{', ...' if len(files) > 6 else ''}; git diff {commit[:7]} {head[:7]} -- terl_ray/)")
            elif not (dirty or here_dirty):
                continue  # the same terl_ray/: the same learner and controller
        parts.append(what)
    if not parts:
        return None
    return (f"note: skipped results made at another commit than this tree's ({head[:7]}"
            f"{'+dirty' if here_dirty else ''}): " + "; ".join(parts)
            + ": check that their learner and controller are this tree's")


def drop_trials(exp: Experiment, names: set[str]) -> None:
    """Remove the trials named in ``names`` from ``exp`` (its trials and their variants)."""
    variants = exp.variants or [None] * len(exp.trials)
    kept = [(c, v) for c, v in zip(exp.trials, variants) if trial_name(c) not in names]
    exp.trials = [c for c, _ in kept]
    if exp.variants:
        exp.variants = [v for _, v in kept]


def recorded_skips(exp_dir: str | Path) -> list[tuple[str, str]]:
    """The trials an experiment started with ``--skip-exported`` left out (none for one
    started without it)."""
    path = Path(exp_dir) / SKIPPED_FILE
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
        return [(d["trial"], d["result"]) for d in data["skipped"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is unreadable ({exc}): it lists the trials this experiment skipped; "
                          "restore it or start the grid afresh elsewhere") from exc


def tune_started(exp_dir: str | Path) -> bool:
    """The experiment folder holds more than a skip record: Tune started in it (a start
    that failed before Ray or Tune ran leaves only :data:`SKIPPED_FILE`)."""
    exp_dir = Path(exp_dir)
    return exp_dir.is_dir() and any(p.name != SKIPPED_FILE for p in exp_dir.iterdir())


def record_skips(exp_dir: Path, skipped: list[tuple[str, str]], dest: str | Path) -> None:
    exp_dir.mkdir(parents=True, exist_ok=True)
    data = {"from": str(dest), "skipped": [{"trial": t, "result": r} for t, r in skipped]}
    tmp = exp_dir / f".{SKIPPED_FILE}.tmp"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, exp_dir / SKIPPED_FILE)


def export_results(exp: Experiment, exp_dir: str | Path, dest: str | Path) -> dict[str, list[str]]:
    """Copy every finished trial of ``exp`` (run under ``exp_dir``) to
    ``dest/<env>/<variant>-s<seed>/``: config.yaml, tests.csv, summary.json, the event log
    as events.jsonl.gz, and learning_curve.png and commit.txt where the trial has them.

    A trial is finished when its folder holds a summary.json that does not say the run
    stopped. Raises ConfigError, before copying anything, when a trial folder's config is
    not the grid's (the grid file changed since the experiment started) or a result
    folder already holds a different run. Returns the trials by what happened to them:
    ``exported``, ``unchanged`` (already there, identical), ``unfinished`` (no result yet).
    """
    exp_dir, dest = Path(exp_dir), Path(dest)
    if not exp_dir.is_dir():
        raise ConfigError(f"--export: no experiment at {exp_dir}: run the grid first (or pass its --storage)")
    plan, out = [], {"exported": [], "unchanged": [], "unfinished": []}
    for cfg, rname in zip(exp.trials, exp.result_names()):
        src, dst = exp_dir / trial_name(cfg), dest / cfg.env / rname
        summary = src / "summary.json"
        if not trial_finished(src):
            out["unfinished"].append(trial_name(cfg))
            continue
        if not _ran_the_grid_config(src, cfg):
            raise ConfigError(f"--export: {src}/config.yaml is not the grid's config for {trial_name(cfg)}: "
                              "the grid file changed since the experiment ran")
        if (dst / "summary.json").is_file():
            if (dst / "summary.json").read_bytes() == summary.read_bytes():
                out["unchanged"].append(f"{cfg.env}/{rname}")
                continue
            raise ConfigError(f"--export: {dst} already holds another run (its summary.json differs): "
                              "move it away or export elsewhere")
        plan.append((src, dst, f"{cfg.env}/{rname}"))
    for src, dst, label in plan:
        tmp = dst.with_name(f".{dst.name}.tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for name in EXPORT_FILES:
            shutil.copy2(src / name, tmp / name)
        for name in EXPORT_OPTIONAL:
            if (src / name).is_file():
                shutil.copy2(src / name, tmp / name)
        with open(src / "events.jsonl", "rb") as fin, gzip.GzipFile(tmp / "events.jsonl.gz", "wb", 9, mtime=0) as fout:
            shutil.copyfileobj(fin, fout)
        shutil.rmtree(dst, ignore_errors=True)  # a partial folder of an earlier export (no summary.json)
        os.replace(tmp, dst)
        out["exported"].append(label)
    return out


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
    p.add_argument("--export", metavar="DIR", default=None,
                   help="run nothing: copy the finished trials' result files to DIR/<env>/<variant>-s<seed>/")
    p.add_argument("--skip-exported", metavar="DIR", default=None,
                   help="start without the trials whose results are already in DIR (what --export wrote there)")
    return p


def check_trials(where: str, trials: list[RunConfig], local_ray: bool = True, dry_run: bool = False) -> list[str]:
    """What ``python -m terl_ray.run`` checks of a config before Ray starts, for every trial:
    its environment (:func:`~terl_ray.core.envs.check_env`, once per distinct env and
    method family: a known, versioned id with a continuous action space; an RLlib trial's
    refusal in the RLlib baseline's words), its ``td3.precision`` on this machine
    (:func:`~terl_ray.service.driver.check_precision`) and, for a local Ray (``local_ray``),
    a GPU it asks for (:func:`~terl_ray.service.driver.check_gpu`). Raises ConfigError naming
    the trial. With ``dry_run`` the last two are only returned as warnings (a grid meant for
    GPU or AMX machines can be listed anywhere)."""
    from terl_ray.baselines.rllib import check_rllib_env
    from terl_ray.service.driver import check_gpu, check_precision

    seen: set[tuple[str, bool]] = set()
    refused: dict[str, list[str]] = {}  # with dry_run: each refusal, and the trials it meets
    for c in trials:
        rllib = runs_on(c.algo, "rllib")
        try:
            if (c.env, rllib) not in seen:
                if rllib:
                    check_rllib_env(c.env, c.algo)
                else:
                    check_env(c.env)
                seen.add((c.env, rllib))
        except ConfigError as exc:
            raise ConfigError(f"{where}: trial {trial_name(c)}: {exc}") from None
        try:
            check_precision(c)
            if local_ray:
                check_gpu(c)
        except ConfigError as exc:
            if not dry_run:
                raise ConfigError(f"{where}: trial {trial_name(c)}: {exc}") from None
            refused.setdefault(str(exc), []).append(trial_name(c))
    return [f"warning: {where}: {len(names)} trial(s) ({names[0]}{', ...' if len(names) > 1 else ''}): {msg} "
            "(a start here would refuse them)" for msg, names in refused.items()]


def prepare(argv: list[str] | None) -> tuple[argparse.Namespace, Experiment, Path]:
    args = build_parser().parse_args(argv)
    if args.num_cpus < 1:
        raise ConfigError(f"--num-cpus {args.num_cpus} is invalid: give at least 1 CPU for the local Ray")
    exp = load_experiment(args.config, smoke=args.smoke)
    default_cpi = float(exp.tune.get("cpus_per_individual", 1.0))
    trials = []
    for c in exp.trials:
        if runs_on(c.algo, "rllib"):
            trials.append(c)
            continue
        if c.resources.cpus_per_individual is None:
            c = from_dict(RunConfig, {**to_dict(c), "resources": {**to_dict(c.resources),
                                                                  "cpus_per_individual": default_cpi}})
        trials.append(validate(c))
    exp.trials = trials
    storage = Path(args.storage or exp.tune.get("storage_path") or DEFAULT_STORAGE).expanduser().resolve()
    exp_dir = storage / exp.name
    started = tune_started(exp_dir)
    args.skipped = []
    if args.skip_exported is not None:
        if args.resume or args.export is not None:
            raise ConfigError("--skip-exported chooses the trials of a new experiment: drop --resume/--export "
                              "(a resumed experiment keeps the trials it skipped out)")
        if started:
            raise ConfigError(f"experiment folder {exp_dir} already exists: --skip-exported starts a new one; "
                              "pass --resume to continue it (it keeps out what it skipped), or --storage elsewhere")
        args.skipped = exported_trials(exp, args.skip_exported)
    elif started and (args.resume or args.export is not None or args.dry_run):
        args.skipped = recorded_skips(exp_dir)  # an experiment started with --skip-exported: the rest
    drop_trials(exp, {t for t, _ in args.skipped})
    if args.export is not None:
        if args.resume or args.dry_run:
            raise ConfigError("--export runs nothing: drop --resume/--dry-run")
        if not exp_dir.is_dir():
            raise ConfigError(f"--export: no experiment at {exp_dir}: run the grid first (or pass its --storage)")
        return args, exp, storage
    # --export runs nothing (above): results stay exportable where the env or bf16 is not.
    for line in check_trials(Path(args.config).name, exp.trials, dry_run=args.dry_run,
                             local_ray=cluster_address(args.address) is None):
        print(line, file=sys.stderr)
    if args.resume and not started:
        raise ConfigError(f"--resume: no experiment at {exp_dir}: run without --resume to start it")
    if not args.resume and not args.dry_run and started:
        raise ConfigError(f"experiment folder {exp_dir} already exists: pass --resume to continue it, "
                          "or --storage elsewhere")
    return args, exp, storage


def rllib_trainable(config: dict) -> None:
    """The Tune function trainable of a ppo/sac trial (the RLlib driver, :func:`terl_ray.baselines.rllib.run_rllib`, in a trial): ``config["run"]`` is a RunConfig dict.

    Writes our run files (and ``commit.txt``, as :func:`terl_trainable`) into the trial folder, reports TERL's metric names
    (``terl_ray.core.outputs.metrics_of_test``) at every test, and attaches a Tune checkpoint (our
    checkpoint folder, hard-linked) whenever the run wrote one; a restored trial resumes
    from the latest.
    """
    from ray import tune

    from terl_ray.baselines.rllib import STATE_FILE, run_rllib

    cfg = validate(from_dict(RunConfig, config["run"]))
    run_dir = Path(tune.get_context().get_trial_dir())
    run_dir.mkdir(parents=True, exist_ok=True)
    resume_from, kept = _restore_held(run_dir, STATE_FILE)
    note_commit(run_dir, "started")
    # Trusted: a trial is restored only by resuming its Tune experiment, which reads Tune's
    # own pickled state from the same storage first (docs/fault-tolerance.md).
    if run_rllib(cfg, run_dir, resume_from=resume_from, kept_events=kept, on_events=trial_reporter(),
                 trust_checkpoint=True) is None:
        raise RuntimeError("the run was stopped before it finished")
    note_commit(run_dir, "finished")


def trial_trainable(config: dict) -> None:
    """The Tune function trainable of every grid, chosen per trial by ``config["run"]["algo"]``:
    terl/td3/erl/cemrl/pderl/erl-re2 trials run :func:`terl_trainable`, ppo/sac trials the RLlib baseline
    (:func:`rllib_trainable`). So one grid may mix them."""
    if runs_on(config["run"].get("algo"), "rllib"):
        return rllib_trainable(config)
    return terl_trainable(config)


def trial_resources(run: dict, cpus_driver: float = 0.1) -> list[dict[str, float]]:
    """Placement-group bundles of one trial, chosen per trial like :func:`trial_trainable`."""
    if runs_on(run.get("algo"), "rllib"):
        from terl_ray.baselines.rllib import rllib_bundles

        return rllib_bundles(run)
    return trial_bundles(run, cpus_driver)


def _trainable_for(exp: Experiment):
    from ray import tune

    cpus_driver = float(exp.tune.get("cpus_driver", 0.1))
    return tune.with_resources(
        trial_trainable, lambda spec: tune.PlacementGroupFactory(trial_resources(spec["run"], cpus_driver))
    )


def run_experiment(args: argparse.Namespace, exp: Experiment, storage: Path):
    from ray import tune

    from terl_ray.service.driver import init_ray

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
    hint = resume_hint(args, exp, exp_dir)
    if hint:  # Ray prints its own ``Tuner.restore(...)`` hint above; this is the CLI's
        print(hint, flush=True)
    return results


def main(argv: list[str] | None = None) -> int:
    try:
        args, exp, storage = prepare(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        lines = [f"{exp.name}: {len(exp.trials)} trials -> {storage / exp.name}"]
        lines += [f"  {trial_name(c)}  total_steps={c.total_steps}  exports to {c.env}/{r}"
                  for c, r in zip(exp.trials, exp.result_names())]
        lines += [f"  skipped: {t} (its results are in {r})" for t, r in args.skipped]
        note = skipped_commit_note(args.skip_exported, args.skipped) if args.skip_exported is not None else None
        lines += [note] if note else []
        try:
            print("\n".join(lines), flush=True)
        except BrokenPipeError:  # `--dry-run | head`: the reader has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    if args.export is not None:
        try:
            done = export_results(exp, storage / exp.name, args.export)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        skipped = f", {len(args.skipped)} skipped (exported before it started)" if args.skipped else ""
        print(f"{exp.name}: {len(done['exported'])} exported, {len(done['unchanged'])} already there, "
              f"{len(done['unfinished'])} not finished{skipped} -> {args.export}")
        for k in ("exported", "unfinished"):
            for name in done[k]:
                print(f"  {k}: {name}")
        return 0
    if args.skip_exported is not None:
        print(f"{exp.name}: {len(args.skipped)} trials already in {args.skip_exported}, skipped; "
              f"{len(exp.trials)} to run", flush=True)
        note = skipped_commit_note(args.skip_exported, args.skipped)
        if note:
            print(note, flush=True)
        if not exp.trials:
            return 0
        record_skips(storage / exp.name, args.skipped, args.skip_exported)
    elif not args.resume:  # a fresh start: a record left by a start that failed early is stale
        (storage / exp.name / SKIPPED_FILE).unlink(missing_ok=True)
    import ray

    results = run_experiment(args, exp, storage)
    ray.shutdown()
    if any(r.error for r in results):
        return 1
    # Stopped (Ctrl-C) before every trial finished: 130, as ``python -m terl_ray.run`` does.
    return 130 if unfinished_trials(exp, storage / exp.name) else 0


if __name__ == "__main__":
    sys.exit(main())
