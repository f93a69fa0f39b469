"""The run as its driver sees it, for every method: :class:`CoordinatorService`.

It wraps the method's loop (TERL's :class:`~terl_ray.loops.coordinator.Coordinator`, or the
:class:`~terl_ray.loops.generations.GenerationLoop` of ERL / CEM-RL, chosen by
:func:`~terl_ray.loops.generations.make_driver`) with the event log, the checkpoint rule and
the policy files. In its own module so that the loops do not import it back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from terl_ray.algorithms.config import RunConfig
from terl_ray.loops.coordinator import Event, Population
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.loops.generations import make_driver


def precisions_of(infos: list[dict]) -> str:
    """The precision the run's learners ran, e.g. 'float32', or 'bf16+float32' if they differ."""
    return "+".join(sorted({i.get("precision", "float32") for i in infos}))


class CoordinatorService:
    """A run as its driver sees it: the coordinator, its event log, its checkpoints and
    its policy files, behind a few coarse calls (:meth:`run_iteration`, :meth:`checkpoint`,
    :meth:`progress`, :meth:`perf`, :meth:`close_log`).

    The coordinator writes ``events.jsonl`` itself, as each event is emitted, and syncs
    it before every checkpoint: the log and the checkpoints come from one process, in
    order, so whatever stops the driver (a signal in the middle of an iteration, SIGKILL,
    a lost head), the last checkpoint counts only events that are in the log. The same
    process writes the policy files (:mod:`terl_ray.core.policy`): ``policy.pt`` (the
    deployed actor: TERL's b, ERL's champion, CEM-RL's mean, ...) after every checkpoint,
    ``policy_best.pt`` after an iteration with a new best test.

    The Ray service is :class:`terl_ray.service.actors.CoordinatorActor` (this class on a
    :class:`~terl_ray.service.actors.RayPopulation`); ``terl_ray.train(local=True)`` uses it
    directly on a :class:`LocalPopulation`.

    Args:
        cfg: validated run config.
        population: the individuals and the buffer.
        run_dir: the run folder.
        resume_from: a checkpoint folder to continue from.
        sinks: more event subscribers (e.g. :mod:`terl_ray.core.faults`).
    """

    def __init__(self, cfg: RunConfig, population: Population, run_dir: str | Path,
                 resume_from: str | Path | None = None, sinks: Sequence[Any] = (), spec: EnvSpec | None = None):
        from terl_ray.core.outputs import EventLog

        self.cfg = cfg
        self.run_dir = str(run_dir)
        self.spec = spec if spec is not None else check_env(cfg.env)
        self.pop = population
        self.log = EventLog(Path(run_dir) / "events.jsonl")
        self.coord = make_driver(cfg, population, sinks=[self.log, *sinks], spec=self.spec)
        self._best_written = 0
        if resume_from is not None:
            self.coord.load_checkpoint(resume_from)
            # The log is cut back to the checkpoint: so are the policy files (a best test
            # after it was set aside with the events that recorded it; a Tune trial
            # restored on another node has only the checkpoint folder).
            self._write_best(force=True)
            self._write_final()

    # ------------------------------------------------------------------ driver calls

    def run_iteration(self) -> list[Event]:
        """One iteration, then a checkpoint if one is due; at the end, the final test
        and the last checkpoint."""
        ev: list[Event] = []
        if not self.coord.done:
            ev.extend(self.coord.run_iteration())
            self._write_best()
            if self.coord.checkpoint_due() and not self.coord.done:
                ev.extend(self.checkpoint())
        if self.coord.done and self.coord.stopped is None:
            ev.extend(self.coord.finish())
            self._write_best()
            ev.extend(self.checkpoint())
        return ev

    def checkpoint(self) -> list[Event]:
        """A checkpoint now (at the end of the current iteration), then ``policy.pt``;
        none once the run stopped on an error, so the last one keeps the last good state."""
        if self.coord.stopped is not None:
            return []
        ev = self.coord.checkpoint(self.run_dir)
        self._write_final()
        return ev

    def progress(self) -> dict:
        return self.coord.progress()

    def perf(self) -> dict:
        """Where the wall time went (see README, "Performance"); ``individuals``: each
        one's ``info()``."""
        from terl_ray.core.procinfo import peak_rss_mib

        # pop.gather, not the coordinator's: this wait is no part of the run's timing.
        infos = self.pop.gather([self.pop.submit(i, "info") for i in range(self.pop.n)])
        # In one process there is no Ray share to measure, and one process holds it all.
        return {"active_s": round(self.coord.timing["active_s"], 3), "stage2_threads": getattr(self.coord, "b_threads", None),
                "precision": precisions_of(infos),
                "individual_precision": [i.get("precision", "float32") for i in infos], "peak_rss_mib": {"process": peak_rss_mib()}, "individuals": infos,
                "restores": 0}

    def close_log(self) -> None:
        """Sync and close ``events.jsonl`` (the driver reads it next)."""
        self.log.close()

    # ------------------------------------------------------------------ policy files

    def _write_final(self) -> None:
        """``policy.pt``: the driver's deployed actor now (``final_policy``), and the test
        it last had (if nothing changed since)."""
        from terl_ray.algorithms.policies import run_policy_record
        from terl_ray.core.policy import POLICY_FILES, write_policy

        got = self.coord.final_policy()
        if got is None:  # nothing to deploy yet (no generation has run)
            return
        flat, meta = got
        write_policy(Path(self.run_dir) / POLICY_FILES["final"], run_policy_record(self.cfg, self.spec, flat, **meta))

    def _write_best(self, force: bool = False) -> None:
        """``policy_best.pt`` after a new best test (or, with ``force``, whatever the
        driver holds: none removes a stale file)."""
        from terl_ray.algorithms.policies import run_policy_record
        from terl_ray.core.policy import POLICY_FILES, write_policy

        best = self.coord.best
        if not force and best.version == self._best_written:
            return
        self._best_written = best.version
        path = Path(self.run_dir) / POLICY_FILES["best"]
        if best.actor is None:
            path.unlink(missing_ok=True)
            return
        bt = best.test
        meta = {"deployed": bt["actor"]} if "actor" in bt else {}  # which actor of a population method
        write_policy(path, run_policy_record(self.cfg, self.spec, best.actor, which="best", t=int(bt["t"]),
                                             individual=int(bt["individual"]),
                                             return_mean=float(bt["return_mean"]), **meta))


# The checkpoint folder of any driver of a population (this coordinator, the generation
# loop of terl_ray.loops.generations): individuals/<i>.pt, buffer.npz, coordinator.json (the
# driver's state, with "num_events"), config.json, plus the driver's own files.
