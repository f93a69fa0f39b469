"""What every Tune trainable shares, TERL's and the RLlib baselines' alike: the trial's
placement bundles, its Tune checkpoints, restoring one, and the reporter that turns
events into ``tune.report`` calls. Both :mod:`terl_ray.service.tune` and
:mod:`terl_ray.baselines.rllib` import it, so neither imports the other.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from terl_ray.algorithms.config import RunConfig
from terl_ray.core.config import from_dict
# The metric names of a trial are the run folder's TensorBoard tags too: one mapping.
from terl_ray.core.outputs import metrics_of_test as _metrics


def trial_bundles(run: dict, cpus_driver: float = 0.1) -> list[dict[str, float]]:
    """Placement-group bundles of one trial: its driver, then one per individual (a
    population method's count: generations.population_size)."""
    from terl_ray.loops.generations import population_size

    cfg = from_dict(RunConfig, run)
    ind: dict[str, float] = {"CPU": float(cfg.resources.cpus_per_individual or 1.0)}
    if cfg.resources.gpus_per_individual:
        ind["GPU"] = float(cfg.resources.gpus_per_individual)
    driver = {"CPU": float(cpus_driver) + float(cfg.resources.cpus_buffer)}
    return [driver] + [dict(ind) for _ in range(population_size(cfg))]


#: The run files a Tune checkpoint carries beside the checkpoint folder, restored where the
#: trial folder lacks them: a trial restored on a fresh folder (Tune does that) keeps its log,
#: its tests and the ``commit.txt`` lines of its earlier starts.
CHECKPOINTED_RUN_FILES = ("events.jsonl", "config.yaml", "tests.csv", "commit.txt")


@contextmanager
def _tune_checkpoint(run_dir: Path, step_dir: Path):
    """A Tune checkpoint holding our checkpoint folder and the files up to it, in a
    staging folder that is removed on exit: ``tune.report`` inside the ``with`` persists
    the files to the trial's storage before it returns.

    Files are hard-linked where possible (no copy of the buffer). Removing the staging
    folder matters: a hard link left behind would keep every rotated-out buffer on the
    disk, ~100 MB per checkpoint of a MuJoCo run.
    """
    from ray import tune

    tmp = Path(tempfile.mkdtemp(prefix="terl_tune_ckpt_"))
    try:
        dst = tmp / "checkpoints" / step_dir.name
        try:
            shutil.copytree(step_dir, dst, copy_function=os.link)
        except OSError:
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(step_dir, dst)
        for name in CHECKPOINTED_RUN_FILES:
            if (run_dir / name).exists():
                shutil.copy2(run_dir / name, tmp / name)
        yield tune.Checkpoint.from_directory(str(tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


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
        for name in CHECKPOINTED_RUN_FILES:
            if not (run_dir / name).exists() and (src / name).exists():
                shutil.copy2(src / name, run_dir / name)
    # The newest checkpoint of the trial folder that matches its manifest (a damaged one is
    # reported and set aside). Trusted as to format: resuming a Tune experiment has already
    # read Tune's own pickled state from this storage; TERL's files are still read with
    # loaders that build no object (terl_ray.core.checkpoints).
    from terl_ray.core.checkpoints import choose, probe, set_aside

    choice = choose(run_dir, trust=True, state_file=state_file, flag="restoring trial")
    for line in choice.lines():
        print(line, flush=True)
    set_aside(choice.damaged)
    if state_file == "coordinator.json":
        probe(choice.ckpt)
    return choice.ckpt, int(json.loads((choice.ckpt / state_file).read_text())["num_events"])


def trial_reporter():
    """An ``on_events`` callback for a trial: ``tune.report`` at every test (TERL's metric
    names, :func:`terl_ray.core.outputs.metrics_of_test`), with a Tune checkpoint attached to the
    last report of a batch of events that wrote a run checkpoint (reported alone when no
    test came with it)."""
    from ray import tune

    seen: list[dict] = []

    def report(new: list[dict], rd: Path) -> None:
        seen.extend(new)
        tests = [e for e in new if e["kind"] == "test"]
        ckpts = [e for e in new if e["kind"] == "checkpoint"]
        for j, e in enumerate(tests):
            if j == len(tests) - 1 and ckpts:
                with _tune_checkpoint(rd, rd / ckpts[-1]["path"]) as checkpoint:
                    tune.report(_metrics(e, seen), checkpoint=checkpoint)
            else:
                tune.report(_metrics(e, seen))
        if ckpts and not tests:
            last_test = next((e for e in reversed(seen) if e["kind"] == "test"), None)
            m = _metrics(last_test, seen) if last_test else {"t": int(ckpts[-1]["t"])}
            with _tune_checkpoint(rd, rd / ckpts[-1]["path"]) as checkpoint:
                tune.report(m, checkpoint=checkpoint)

    return report
