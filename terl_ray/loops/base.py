"""What every run loop does, written once: :class:`RunLoop` and :class:`PopulationLoop`.

Three loops drive the project's runs: TERL's iteration loop
(:class:`~terl_ray.loops.coordinator.Coordinator`, which also runs the TD3 baseline), the
generation loop of the ERL family (:class:`~terl_ray.loops.generations.GenerationLoop`)
and the RLlib driver (:class:`terl_ray.baselines.rllib.RLlibRun`). What each one decides is
its own (Algorithm 1's slots, a method's generation, one ``algo.train()``); around that they
do the same things, under the same rules, and those live here:

- **events**: :meth:`RunLoop.emit` stamps ``wall_time`` (the run's own clock, which goes on
  across resumes), counts the record and hands it to every sink (the event log first);
  records queued for later go out first in the next iteration (``resumed``), or at the
  end of the iteration, of the final test and before a ``stopped`` record (``restore``);
- **the step budget and tests**: ``t`` is the run's environment steps; the test points are
  the multiples of ``terl.test_every``; a test record's ``t`` is the step count when it ran
  and ``due_t`` the points it stands for (:meth:`RunLoop.tests_due`,
  :meth:`RunLoop.test_record`); a final test at the last step unless one just ran there;
- **failures**: a non-finite number (``NonFiniteError``) or a lost buffer
  (``BufferLostError``) stops the run with a ``stopped`` record and no further checkpoint,
  so the last one holds the last good state (:meth:`RunLoop.run_iteration`);
- **checkpoints**: every ``checkpoint_every`` steps (at the end of the iteration that
  crosses the mark) and at the end; the ``checkpoint`` record is emitted and the sinks
  that can (the event log) are synced before anything is saved, so a checkpoint never
  counts an event that is not durably written (:meth:`RunLoop.checkpoint`); the loop's
  counters (:meth:`RunLoop.loop_state`) are saved and restored the same way by all three
  (each adds its own state beside them);
- for the loops over a population (:class:`PopulationLoop`): waiting on the population
  (the time blocked, the actors restored meanwhile, as ``restore`` records), the best test
  and the actor it tested (``policy_best.pt``), and the checkpoint folder (every
  individual's state and restore point, the buffer, the loop's state and the method's
  files; :mod:`terl_ray.core.checkpoints`). The RLlib run checkpoints RLlib's own state in
  its own folder layout instead, and has no best-policy file (its policy is in RLlib's
  checkpoint).

No Ray here. A subclass gives its step count ``t``, its next test point ``next_test_t``
(read by :meth:`RunLoop.tests_due`; TERL's controller keeps its own), one iteration
(:meth:`RunLoop._iteration`), its test (:meth:`RunLoop._test`, which books it with
:meth:`RunLoop.tested`) and its own part of a checkpoint.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from terl_ray.core.checkpoints import CHECKPOINT_PREFIX, begin_checkpoint, commit_checkpoint
from terl_ray.core.errors import BufferLostError, NonFiniteError
from terl_ray.core.policy import BestTest

Event = dict[str, Any]
Sink = Callable[[Event], None]


class RunLoop:
    """The part every run loop shares (see the module doc).

    Subclasses set ``cfg`` (the run config, with ``total_steps``, ``checkpoint_every`` and
    ``terl.test_every``) before calling ``RunLoop.__init__``, and define ``t``,
    :meth:`_iteration` and :meth:`save_checkpoint`.

    Args:
        sinks: callables receiving every event as it is emitted.
        timing: the names of the loop's timers beside ``active_s`` (the time inside
            :meth:`run_iteration`; seconds, reported in ``summary.json``).
    """

    cfg: Any

    def __init__(self, sinks: Iterable[Sink] = (), timing: Sequence[str] = ()):
        self.sinks = list(sinks)
        self.num_events = 0
        self.num_tests = 0
        self.last_test_t = -1
        self.next_checkpoint_t = self.cfg.checkpoint_every if self.cfg.checkpoint_every else None
        self.elapsed_before = 0.0
        self._t0 = time.perf_counter()
        self.timing = {k: 0.0 for k in ("active_s", *timing)}
        self._pending: list[Event] = []  # emitted at the start of the next iteration
        self._restores: list[Event] = []  # restore records, emitted at the iteration's end
        # Why the run stopped before its budget (a non-finite number, a lost buffer), or None.
        self.stopped: str | None = None

    t: int  # environment steps of the run so far (a property in a subclass that keeps them elsewhere)
    next_test_t: int  # the next test point (where the subclass uses tests_due)

    # ------------------------------------------------------------------ events

    def wall_time(self) -> float:
        """Seconds of this run, across resumes."""
        return self.elapsed_before + (time.perf_counter() - self._t0)

    def _count(self, rec: Event) -> None:
        """Bookkeeping of a record before it is emitted (TERL counts each one's updates)."""

    def emit(self, rec: Event, out: list[Event]) -> None:
        """Stamp ``wall_time``, count the record, append it to ``out`` and give it to the sinks."""
        rec = dict(rec)
        self._count(rec)
        rec["wall_time"] = round(self.wall_time(), 4)
        self.num_events += 1
        out.append(rec)
        for s in self.sinks:  # the event log: written as emitted, before any checkpoint counts it
            s(rec)

    def _emit_pending(self, ev: list[Event]) -> None:
        for rec in self._pending:
            self.emit(rec, ev)
        self._pending = []

    def _flush_restores(self, ev: list[Event]) -> None:
        for rec in self._restores:
            self.emit(rec, ev)
        self._restores = []

    def _flush(self, ev: list[Event]) -> None:
        """The queued records: ``resumed``, then the ``restore`` records."""
        self._emit_pending(ev)
        self._flush_restores(ev)

    # ------------------------------------------------------------------ tests

    def tests_due(self, limit: int | None = None) -> list[int]:
        """The test points (multiples of ``terl.test_every``) at or below ``t`` not yet
        due, advancing the next one (``limit``: none beyond it)."""
        due = []
        while self.t >= self.next_test_t and (limit is None or self.next_test_t <= limit):
            due.append(self.next_test_t)
            self.next_test_t += self.cfg.terl.test_every
        return due

    def test_record(self, stage: int, individual: int, returns: list[float], due: Sequence[int] = (),
                    final: bool = False, head: dict | None = None, tail: dict | None = None) -> Event:
        """A ``test`` record at the current step: ``kind, t, stage, individual``, the loop's
        ``head`` fields, ``returns, return_mean``, its ``tail`` fields, then ``due_t`` (the
        test points it stands for) and ``final`` where they apply."""
        rec = {"kind": "test", "t": self.t, "stage": stage, "individual": int(individual), **(head or {}),
               "returns": returns, "return_mean": float(np.mean(returns)), **(tail or {})}
        if due:
            rec["due_t"] = [int(x) for x in due]
        if final:
            rec["final"] = True
        return rec

    def tested(self, rec: Event, ev: list[Event]) -> None:
        """Book a test record (one more test, the step it ran at) and emit it."""
        self.num_tests += 1
        self.last_test_t = self.t
        self.emit(rec, ev)

    # ------------------------------------------------------------------ run

    @property
    def done(self) -> bool:
        """The budget is spent, or the run stopped (:attr:`stopped` says why)."""
        return self.t >= self.cfg.total_steps or self.stopped is not None

    def _iteration(self, ev: list[Event]) -> None:
        """One iteration of the loop, emitting into ``ev``."""
        raise NotImplementedError

    def run_iteration(self) -> list[Event]:
        """One iteration (TERL: Algorithm 1's lines 4-28; a population method: one
        generation). Returns the events it emitted. A non-finite number or a lost buffer
        stops the run here (a ``stopped`` record; no checkpoint follows)."""
        t = time.perf_counter()
        ev: list[Event] = []
        try:
            self._iteration(ev)
        except NonFiniteError as exc:
            # Detected where it arose, before it entered the buffer or another actor. No
            # checkpoint follows: the last one holds the last good state.
            # (str() of an error raised in a Ray actor is Ray's whole traceback: use the fields.)
            self._stop(ev, f"non-finite {exc.quantity} in individual {exc.individual} at t={self.t}",
                       individual=exc.individual, quantity=exc.quantity)
        except BufferLostError as exc:
            self._stop(ev, f"{exc.args[0] if exc.args else 'the replay-buffer actor died'} at t={self.t}")
        finally:
            self.timing["active_s"] += time.perf_counter() - t
        return ev

    def _stop(self, ev: list[Event], reason: str, **fields: Any) -> None:
        self.stopped = reason
        self._flush(ev)
        self.emit({"kind": "stopped", "t": self.t, "reason": reason, **fields}, ev)

    def finish(self) -> list[Event]:
        """A final test at the last step, unless one was just taken there (and a pending
        ``resumed`` record, for a finished run that is resumed to write its summary; and
        the ``restore`` records of actors restored during the test)."""
        ev: list[Event] = []
        self._flush(ev)
        if self.last_test_t != self.t and self._can_test():
            self._test(ev, final=True)
        self._flush_restores(ev)
        return ev

    def _can_test(self) -> bool:
        """There is something to test (a population method: not before its first generation)."""
        return True

    def _test(self, ev: list[Event], final: bool = False, due: Sequence[int] = ()) -> None:
        raise NotImplementedError

    def run(self, until_t: int | None = None, run_dir: str | Path | None = None) -> list[Event]:
        """Iterations until the budget (or ``until_t`` total steps) is reached.

        With ``run_dir``, checkpoints are written there every ``checkpoint_every`` steps
        (at the end of the iteration that crosses the mark) and at the end.
        """
        events: list[Event] = []
        while not self.done and (until_t is None or self.t < until_t):
            events.extend(self.run_iteration())
            if run_dir is not None and self.checkpoint_due() and not self.done:
                events.extend(self.checkpoint(run_dir))
        if self.done and self.stopped is None:
            events.extend(self.finish())
            if run_dir is not None:
                events.extend(self.checkpoint(run_dir))
        return events

    # ------------------------------------------------------------------ checkpoints

    def checkpoint_due(self) -> bool:
        return self.next_checkpoint_t is not None and self.t >= self.next_checkpoint_t

    def checkpoint_path(self, run_dir: str | Path) -> Path:
        """The folder of the checkpoint at the current step."""
        return Path(run_dir) / "checkpoints" / f"{CHECKPOINT_PREFIX}{self.t:010d}"

    def checkpoint(self, run_dir: str | Path) -> list[Event]:
        """Emit a ``checkpoint`` event, sync the sinks that can (the event log), then save
        (the saved event count includes the record)."""
        ev: list[Event] = []
        path = self.checkpoint_path(run_dir)
        self.emit({"kind": "checkpoint", "t": self.t, "path": str(path.relative_to(run_dir))}, ev)
        for s in self.sinks:
            if hasattr(s, "sync"):
                s.sync()
        self.save_checkpoint(run_dir)
        return ev

    def save_checkpoint(self, run_dir: str | Path) -> Path:
        raise NotImplementedError

    def advance_checkpoint_mark(self) -> None:
        """The next checkpoint is due at the first multiple of ``checkpoint_every`` after ``t``."""
        while self.next_checkpoint_t is not None and self.next_checkpoint_t <= self.t:
            self.next_checkpoint_t += self.cfg.checkpoint_every

    def loop_state(self) -> dict:
        """The counters every loop checkpoints."""
        return {"num_events": self.num_events, "num_tests": self.num_tests, "last_test_t": self.last_test_t,
                "next_checkpoint_t": self.next_checkpoint_t, "elapsed": self.wall_time()}

    def load_loop_state(self, st: dict) -> None:
        """Restore :meth:`loop_state` (a checkpoint written before ``num_tests`` was kept:
        the count restarts at 0; nothing decides by it)."""
        self.num_events = int(st["num_events"])
        self.num_tests = int(st.get("num_tests", 0))
        self.last_test_t = int(st["last_test_t"])
        self.next_checkpoint_t = st["next_checkpoint_t"]
        self.elapsed_before = float(st["elapsed"])
        self._t0 = time.perf_counter()

    def queue_resumed(self, ckpt: str | Path, **fields: Any) -> None:
        """The ``resumed`` record, emitted first in the next iteration."""
        self._pending.append({"kind": "resumed", "t": self.t, "checkpoint": Path(ckpt).name, **fields})


class PopulationLoop(RunLoop):
    """A run loop over a :class:`~terl_ray.loops.coordinator.Population`: TERL's
    coordinator and the generation loop.

    Subclasses give their own part of a checkpoint: :meth:`own_state` (JSON, in
    ``coordinator.json`` beside :meth:`loop_state`), :meth:`save_own` /
    :meth:`load_own` (their files), and :meth:`after_load`.
    """

    def __init__(self, population: Any, sinks: Iterable[Sink] = ()):
        self.pop = population
        RunLoop.__init__(self, sinks, timing=("wait_s",))  # wait_s: blocked in gather
        # The best test so far and the actor it tested (policy_best.pt).
        self.best = BestTest()
        self.b_threads: int | None = None  # torch threads of TERL's b in stage 2 (give_cpus_to)

    # ------------------------------------------------------------------ the population

    def restore_record(self, r: dict) -> Event:
        """The ``restore`` record of an individual the population restored."""
        return {"kind": "restore", "t": self.t, **r}

    def _gather(self, handles: Sequence[Any]) -> list[Any]:
        t = time.perf_counter()
        res = self.pop.gather(handles)
        self.timing["wait_s"] += time.perf_counter() - t
        for r in self.pop.restored():
            self._restores.append(self.restore_record(r))
        return res

    def _call(self, target: int | str, method: str, *args: Any) -> Any:
        return self._gather([self.pop.submit(target, method, *args)])[0]

    # ------------------------------------------------------------------ checkpoints

    def own_state(self) -> dict:
        raise NotImplementedError

    def state(self) -> dict:
        return {**self.own_state(), **self.loop_state(), **self.best.state()}

    def save_own(self, tmp: Path) -> None:
        """The loop's own files into the checkpoint folder being written."""

    def after_restore_point(self) -> None:
        """Every individual's state was just saved as its restore point."""

    def save_checkpoint(self, run_dir: str | Path) -> Path:
        """The whole run state to ``run_dir/checkpoints/step_<t>/``, atomically: every
        individual (each also its restore point), the buffer, the loop's files, the best
        test's actor, ``coordinator.json`` and ``config.json``. Older checkpoints beyond
        ``keep_checkpoints`` go. Returns the checkpoint folder."""
        t = self.t
        tmp, final = begin_checkpoint(run_dir, t)
        save_population(tmp, self.pop, self._gather, t)
        self.after_restore_point()
        self._call("buffer", "save", str(tmp / "buffer.npz"))
        self.save_own(tmp)
        self.best.save(tmp)
        self.advance_checkpoint_mark()
        return commit_checkpoint(tmp, final, run_dir, self.state(), self.cfg)

    def load_own(self, st: dict, ckpt: Path) -> None:
        raise NotImplementedError

    def after_load(self) -> None:
        """The population holds the checkpoint's state."""

    def load_checkpoint(self, ckpt: str | Path) -> None:
        """Restore a state written by :meth:`save_checkpoint` into this loop and its
        population (which must have been built with the same config)."""
        from terl_ray.core.config import to_dict

        ckpt = Path(ckpt)
        st = json.loads((ckpt / "coordinator.json").read_text())
        self.load_own(st, ckpt)
        self.load_loop_state(st)
        self.best.load(st, ckpt)
        load_population(ckpt, self.pop, self._gather, self.t)
        self.after_load()
        # The resources it resumed with (``--set resources.*`` may change them on resume).
        self.queue_resumed(ckpt, resources=to_dict(self.cfg.resources))


def save_population(tmp: Path, pop: Any, gather: Callable[[Sequence[Any]], list[Any]], t: int) -> None:
    """Every individual's state into ``tmp/individuals/``, each also its restore point."""
    states = gather([pop.submit(i, "get_state") for i in range(pop.n)])
    for i, blob in enumerate(states):
        (tmp / "individuals" / f"{i}.pt").write_bytes(blob)
        pop.set_restore_point(i, blob, t)


def load_population(ckpt: Path, pop: Any, gather: Callable[[Sequence[Any]], list[Any]], t: int) -> None:
    """Load every individual's state and the buffer from a checkpoint (restore points too)."""
    handles = []
    for i in range(pop.n):
        blob = (ckpt / "individuals" / f"{i}.pt").read_bytes()
        handles.append(pop.submit(i, "set_state", blob))
        pop.set_restore_point(i, blob, t)
    handles.append(pop.submit("buffer", "load", str(ckpt / "buffer.npz")))
    gather(handles)


__all__ = ["Event", "PopulationLoop", "RunLoop", "Sink", "load_population", "save_population"]
