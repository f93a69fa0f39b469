"""The coordinator: drives the controller, the individuals, the buffer, PSO and tests.

It reaches the population through one small interface, :class:`Population`:
``submit(target, method, *args)`` launches a call on individual ``target`` (or on
``"buffer"``) and returns a handle; ``gather(handles)`` waits for results. Handles may be
passed as arguments of later calls (the copy of an actor into ``b`` never passes through
the coordinator). :class:`LocalPopulation` runs calls in this process; the Ray service
(``terl_ray.service.actors``) plugs in actor handles. The coordinator never imports Ray.

Events (``TERL-SPEC.md``, "The event log") are returned by :meth:`Coordinator.run_iteration`
and passed to every subscriber given at construction.
:class:`terl_ray.loops.coordinator_service.CoordinatorService` adds what a driver needs
around it (the event log, the checkpoint rule, the policy files), for TERL's loop and the
generation loop alike; the Ray coordinator actor is that service on Ray actors.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Protocol, Sequence

import numpy as np

from terl_ray.core.buffer import ReplayBuffer
from terl_ray.core.checkpoints import load_npz
from terl_ray.algorithms.terl import TwoStageController, outcome_event, pso_population
from terl_ray.algorithms.config import RunConfig
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.loops.base import Event, PopulationLoop, Sink, load_population, save_population
from terl_ray.loops.individual import Individual

__all__ = ["Coordinator", "Event", "LocalPopulation", "Population", "Sink", "load_population", "run_local",
           "save_population"]

class Population(Protocol):
    """How the coordinator reaches individuals and the buffer."""

    n: int

    def submit(self, target: int | str, method: str, *args: Any) -> Any: ...

    def gather(self, handles: Sequence[Any]) -> list[Any]: ...

    def set_restore_point(self, index: int, state: bytes, t: int) -> None: ...

    def restored(self) -> list[dict]: ...

    def give_cpus_to(self, index: int) -> int:
        """``index`` is now the only individual that trains (b in stage 2): let it use the
        CPUs the population holds beside it (``resources.stage2_threads``). Returns its
        torch thread count."""
        ...


class _Done:
    __slots__ = ("value",)

    def __init__(self, value: Any):
        self.value = value


class LocalPopulation:
    """Individuals and the buffer as objects in this process (tests, debugging)."""

    def __init__(self, cfg: RunConfig, spec: EnvSpec | None = None):
        self.cfg = cfg
        spec = spec if spec is not None else check_env(cfg.env)
        self.buffer = ReplayBuffer(spec.obs_dim, spec.act_dim, cfg.td3.buffer_capacity)
        self.individuals = [Individual(i, cfg, self.buffer, spec) for i in range(cfg.terl.pop_size)]
        self.n = len(self.individuals)

    def submit(self, target: int | str, method: str, *args: Any) -> _Done:
        obj = self.buffer if target == "buffer" else self.individuals[int(target)]
        args = tuple(a.value if isinstance(a, _Done) else a for a in args)
        return _Done(getattr(obj, method)(*args))

    def gather(self, handles: Sequence[_Done]) -> list[Any]:
        return [h.value for h in handles]

    def set_restore_point(self, index: int, state: bytes, t: int) -> None:  # nothing to restore in-process
        pass

    def restored(self) -> list[dict]:
        return []

    def give_cpus_to(self, index: int) -> int:
        # One process: torch's thread count is the process's; only b trains from now on.
        return self.individuals[index].set_threads(
            self.cfg.resources.stage2_threads or self.cfg.td3.torch_threads)


def _finite(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isinf(x)) else x


class Coordinator(PopulationLoop):
    """Runs TERL (Algorithm 1) over a :class:`Population`.

    What every loop does (events, the failure rule, checkpoints, the loop's counters) is
    :class:`~terl_ray.loops.base.PopulationLoop`'s; this class is Algorithm 1's iteration,
    PSO, TERL's test of b and its own part of a checkpoint (the controller, PSO's RNG and
    velocities, each individual's update count).

    Args:
        cfg: validated run config.
        population: in-process or Ray population.
        sinks: callables receiving every event as it is emitted.
        spec: the run's resolved environment (None: resolved here from ``cfg.env``).
    """

    def __init__(self, cfg: RunConfig, population: Population, sinks: Iterable[Sink] = (),
                 spec: EnvSpec | None = None):
        self.cfg = cfg
        c = cfg.terl
        self.ctrl = TwoStageController(
            pop_size=c.pop_size,
            total_steps=cfg.total_steps,
            ratio=c.ratio,
            learning_starts=cfg.td3.learning_starts,
            pso_interval_stage1=cfg.pso.interval_stage1,
            pso_interval_stage2=cfg.pso.interval_stage2,
            test_every=c.test_every,
            copy_rule=c.copy_rule,
        )
        PopulationLoop.__init__(self, population, sinks)
        self.pso_rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x50_53_4F]))
        self.velocities: list[np.ndarray] | None = None  # created at the first PSO update
        self.max_episode_steps = (spec if spec is not None else check_env(cfg.env)).max_episode_steps
        # Updates each individual made, and as of its restore point (for `restore` events).
        self.updates_by = [0] * cfg.terl.pop_size
        self.updates_at_restore_point = [0] * cfg.terl.pop_size
        # The latest test ({t, return_mean, individual}).
        self.last_test: dict | None = None

    @property
    def t(self) -> int:
        """Environment steps so far (the controller's ``t``)."""
        return self.ctrl.t

    # ------------------------------------------------------------------ events

    def _count(self, rec: Event) -> None:
        if rec["kind"] == "evaluation" and rec.get("trained") is not None:
            self.updates_by[rec["trained"]] += int(rec["updates"])

    def restore_record(self, r: dict) -> Event:
        # Counted now, before this call's own updates are booked: the updates the lost
        # individual had made since its restore point.
        i = r["individual"]
        lost = self.updates_by[i] - self.updates_at_restore_point[i]
        return {"kind": "restore", "t": self.ctrl.t, **r, "lost_updates": lost}

    # ------------------------------------------------------------------ run

    @property
    def done(self) -> bool:
        """The budget is spent, or the run stopped (:attr:`stopped` says why)."""
        return self.ctrl.done or self.stopped is not None

    def _iteration(self, ev: list[Event]) -> None:
        self._flush(ev)
        if self.pop.n == 1 and self.b_threads is None:
            # One individual (the TD3 baseline) is the only one that ever trains: it takes
            # the CPUs it holds from the start, as b does in stage 2.
            self.b_threads = self.pop.give_cpus_to(0)
        rec = self.ctrl.begin_iteration()
        entered = rec.pop("entered_stage2")
        if entered:
            # Spec: in stage 2 b never changes; the others stop training and free their critics.
            self.emit({"kind": "stage", "t": self.ctrl.t, "stage": 2}, ev)
            self._gather([self.pop.submit(i, "release_critic") for i in range(self.pop.n) if i != self.ctrl.b])
            self.b_threads = self.pop.give_cpus_to(self.ctrl.b)
        self.emit(rec, ev)
        if self._parallel_ok():
            self._iteration_parallel(ev)
        else:
            self._iteration_sequential(ev)
        self.ctrl.end_iteration()  # lines 26-27
        self._flush_restores(ev)

    def _parallel_ok(self) -> bool:
        """The parallel schedule runs a whole stage-1 iteration at once, as long as the
        remaining budget cannot end mid-iteration (else it falls back to slot by slot,
        so that the run stops at exactly the same rule as the sequential schedule)."""
        if self.cfg.schedule != "parallel" or self.ctrl.stage != 1:
            return False
        if self.max_episode_steps is None:
            return False
        worst = len(self.ctrl.index_list) * self.max_episode_steps
        return self.ctrl.t + worst < self.ctrl.total_steps

    def _iteration_sequential(self, ev: list[Event]) -> None:
        """Algorithm 1 lines 9-25, one evaluation at a time, exactly as written."""
        ctrl = self.ctrl
        while ctrl.has_next():
            i = ctrl.next_individual()
            random = ctrl.t < self.cfg.td3.random_steps
            key = (ctrl.iteration, ctrl.slot)  # names the episode: a retried call never adds it twice
            fitness, steps = self._call(i, "evaluate", random, key)  # line 10
            out = ctrl.record(fitness, steps)  # lines 11-19, 22-25 bookkeeping
            if out.copied_to_best:  # line 21: copy P_i's actor into P_b (no trip through here)
                self._gather([self.pop.submit(out.b, "set_actor", self.pop.submit(i, "get_actor"))])
            if out.trained is not None:  # lines 23 / 25
                self._call(out.trained, "train", out.updates)
            self.emit(outcome_event(out), ev)
            if out.pso_due:  # line 28, checked after every evaluation (spec)
                self._pso(ev)
            if out.test_points:  # one test, at the step it runs, for every point crossed
                self._test(ev, due=out.test_points)
            if out.done:
                break

    def _iteration_parallel(self, ev: list[Event]) -> None:
        """A stage-1 iteration with every slot launched at once.

        Each slot is ``run_slot`` on its individual (evaluate, then train itself on the
        same number of steps). Calls to one individual run in index_list order; different
        individuals run at the same time. The bookkeeping is then applied in index_list
        order, so B, L, e, b follow exactly the sequential rules. Differences from the
        sequential schedule (documented in the README):

        - an individual samples from the buffer as it is when it trains, which may hold
          episodes of slots that come later in index_list, or miss earlier ones;
        - whether a slot trains depends on the buffer's size when it trains;
        - PSO (at most one) and the test due in the iteration run after the iteration; the
          test is recorded at the step count when it runs (``t``), with the test points it
          stands for in ``due_t``.
        """
        ctrl = self.ctrl
        t0 = ctrl.t
        random = t0 < self.cfg.td3.random_steps
        handles = [self.pop.submit(i, "run_slot", True, self.cfg.td3.learning_starts, t0 if not random else -1,
                                   (ctrl.iteration, k))
                   for k, i in enumerate(ctrl.index_list)]
        results = self._gather(handles)
        pso_due, test_points = False, []
        for res in results:
            i = ctrl.next_individual()
            out = ctrl.record(res["fitness"], res["steps"])
            rec = outcome_event(out)
            rec["trained"] = i if res["updates"] else None
            rec["updates"] = int(res["updates"])
            self.emit(rec, ev)
            pso_due |= out.pso_due
            test_points += out.test_points
        if pso_due:
            self._pso(ev)
        if test_points:  # one test after the iteration, recorded at the step it ran
            self._test(ev, due=test_points)

    # ------------------------------------------------------------------ PSO and tests

    def _pso(self, ev: list[Event]) -> None:
        """Move every actor but b a random fraction toward gBest (spec, "PSO")."""
        if self.pop.n == 1: return  # noqa: E701 - one individual (TD3 baseline): no PSO, no event
        n, b = self.pop.n, self.ctrl.b
        xs = self._gather([self.pop.submit(i, "get_actor") for i in range(n)])  # each refuses non-finite weights
        if self.velocities is None:
            self.velocities = [np.zeros_like(x) for x in xs]
        p = self.cfg.pso
        new_x, self.velocities = pso_population(xs, self.velocities, b, self.pso_rng, w=p.w, c1=p.c1, c2=p.c2)
        self._gather([self.pop.submit(i, "set_actor", new_x[i]) for i in range(n) if i != b])
        self.emit({"kind": "pso", "t": self.ctrl.t, "stage": self.ctrl.stage, "gbest": b}, ev)

    def _test(self, ev: list[Event], final: bool = False, due: Sequence[int] = ()) -> None:
        """Test b with noise-free episodes; steps do not count toward t (spec).

        The record's ``t`` is always the step count when the test ran, for every schedule
        and algorithm, so curves compare at equal steps. ``due`` are the test points
        (multiples of ``test_every``) it stands for, recorded as ``due_t``: one point in the
        sequential schedule, possibly more at the end of a parallel iteration (an
        iteration can cross several points; b is tested once, when it is over).
        """
        b = self.ctrl.b
        returns = [float(x) for x in self._call(b, "test", self.cfg.terl.test_episodes)]
        rec = self.test_record(self.ctrl.stage, b, returns, due=due, final=final)
        self.last_test = {"t": int(rec["t"]), "return_mean": rec["return_mean"], "individual": b}
        # A new best keeps the actor it tested, fetched now while b still holds those
        # weights: one vector per new best, never per step.
        self.best.offer(self.last_test, lambda: self._call(b, "get_actor"))
        self.tested(rec, ev)

    def final_policy(self) -> tuple[np.ndarray, dict] | None:
        """What ``policy.pt`` holds now: b's actor, with ``which``, ``t``, ``individual``
        and, when nothing trained since b's last test (the final test at the end of a
        run), that test's ``return_mean``."""
        b = self.ctrl.b
        meta: dict = {"which": "final", "t": int(self.ctrl.t), "individual": int(b)}
        lt = self.last_test
        if lt is not None and lt["t"] == self.ctrl.t and lt["individual"] == b:
            meta["return_mean"] = float(lt["return_mean"])
        return self._call(b, "get_actor"), meta

    # ------------------------------------------------------------------ checkpoints

    def own_state(self) -> dict:
        return {"controller": self.ctrl.state(), "pso_rng": self.pso_rng.bit_generator.state,
                "updates_by": self.updates_by, "last_test": self.last_test}

    def after_restore_point(self) -> None:
        self.updates_at_restore_point = list(self.updates_by)

    def save_own(self, tmp: Path) -> None:
        if self.velocities is not None:
            np.savez(tmp / "velocities.npz", *self.velocities)

    def load_own(self, st: dict, ckpt: Path) -> None:
        self.ctrl.load_state(st["controller"])
        self.pso_rng.bit_generator.state = st["pso_rng"]
        self.updates_by = list(st["updates_by"])
        self.updates_at_restore_point = list(self.updates_by)
        self.last_test = st.get("last_test")
        vel = ckpt / "velocities.npz"
        if vel.exists():
            z = load_npz(vel)
            self.velocities = [z[f"arr_{i}"] for i in range(len(z))]

    def after_load(self) -> None:
        if self.ctrl.stage == 2:
            self.b_threads = self.pop.give_cpus_to(self.ctrl.b)

    def progress(self) -> dict:
        c = self.ctrl
        return {"t": c.t, "stage": c.stage, "b": c.b, "e": c.e, "iteration": c.iteration,
                "B": [_finite(x) for x in c.B], "done": self.done, "stopped": self.stopped}


def run_local(cfg: RunConfig, sinks: Iterable[Sink] = (), until_t: int | None = None) -> tuple[Coordinator, list[Event]]:
    """Run TERL fully in this process (no Ray). Returns the coordinator and all events."""
    coord = Coordinator(cfg, LocalPopulation(cfg), sinks)
    return coord, coord.run(until_t=until_t)
