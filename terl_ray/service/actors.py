"""Ray actors of a run: the individual actors, the coordinator actor, and their restarts.

The Ray edge is ``terl_ray/service/`` (this module, ``buffer_actor.py`` for the shared
replay buffer, ``tune.py`` / ``trials.py`` / ``experiment.py`` for Tune) plus the RLlib
driver (``baselines/rllib.py``) and the CLI's ``ray.init``. The algorithms are the core's:
:class:`RayPopulation` implements the ``Population`` interface on actor handles, so the
same TERL :class:`~terl_ray.loops.coordinator.Coordinator` and the same generation loop of
the population methods run in-process (``LocalPopulation``) or distributed.

Remote calls are coarse: one per evaluation (the episode is pushed to the buffer in one
call), one or two per training block (batches for up to ``td3.sample_chunk`` updates in
one call), one per weight transfer. Actor weights travel as flat numpy arrays.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import ray
from ray.exceptions import GetTimeoutError, ObjectLostError, RayActorError
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from terl_ray.service.buffer_actor import BufferActor
from terl_ray.algorithms.config import RunConfig
from terl_ray.loops.coordinator_service import CoordinatorService, precisions_of
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.core.errors import BufferLostError
from terl_ray.loops.individual import Individual
from terl_ray.core.procinfo import peak_rss_mib


# --------------------------------------------------------------------------- buffer


class BufferClient:
    """What an individual holds: blocking, coarse calls on the buffer actor."""

    def __init__(self, handle: Any):
        self.handle = handle

    def add_episode(self, episode: dict[str, np.ndarray], key: Any = None, fitness: float = 0.0) -> Any:
        return ray.get(self.handle.add_episode.remote(episode, key, fitness))

    def sample_many(self, num_batches: int, batch_size: int, seed: int) -> dict[str, np.ndarray]:
        return ray.get(self.handle.sample_many.remote(num_batches, batch_size, seed))

    def length(self) -> int:
        return ray.get(self.handle.length.remote())


# --------------------------------------------------------------------------- individuals

IndividualActor = ray.remote(max_restarts=0, max_task_retries=0)(Individual)


#: CPUs the auto share gives a population of one (the TD3 baseline), which trains all
#: the time: its updates use them as torch threads (more than 4 stops paying off).
SOLE_TRAINER_MAX_CPUS = 4.0


def individual_cpus(cfg: RunConfig, in_placement_group: bool = False) -> float:
    """CPUs per individual: the configured value, or cluster CPUs / n capped at 1, so a
    population larger than the CPU count still fits (actors then share cores).

    A population of one (``--algo td3``) is capped at :data:`SOLE_TRAINER_MAX_CPUS`
    instead, so the lone learner trains on the cores it holds, except inside a placement
    group (a Tune trial), whose bundles give each individual one CPU: grids run more
    trials side by side instead.
    """
    if cfg.resources.cpus_per_individual is not None:
        return float(cfg.resources.cpus_per_individual)
    total = float(ray.cluster_resources().get("CPU", 1.0))
    share = max(0.0, total - cfg.resources.cpus_buffer) / cfg.terl.pop_size
    cap = SOLE_TRAINER_MAX_CPUS if cfg.terl.pop_size == 1 and not in_placement_group else 1.0
    return float(min(cap, max(0.01, round(share - 1e-3, 3))))


class _Call:
    """A launched call: what was asked (for a retry after a restore) and its ref."""

    __slots__ = ("target", "method", "args", "ref", "relaunches")

    def __init__(self, target: int | str, method: str, args: tuple, ref: Any):
        self.target, self.method, self.args, self.ref = target, method, args, ref
        self.relaunches = 0


#: What a call raises when its individual's process or node is lost: ActorDiedError,
#: ActorUnavailableError (the node is not yet declared dead) and RayTaskError(...) of a
#: call whose argument was such a call all subclass RayActorError; a result (or an
#: argument) held in the object store of a lost node raises an ObjectLostError.
LOST = (RayActorError, ObjectLostError)


class RayPopulation:
    """The coordinator's ``Population`` on Ray actor handles, with restarts.

    A dead individual (its process or its node lost) is recreated from its last restore
    point (the state saved at the last checkpoint, or its seeded initial state) and the
    failed call is launched again. Each restore is reported once through
    :meth:`restored`, which the coordinator turns into a ``restore`` event.

    After a node loss the cluster may have no room left for a replacement's CPU share.
    With the auto share (``resources.cpus_per_individual: null``) the replacement then
    asks for no CPU and shares a core, as a population larger than the cluster does; with
    an explicit share (or GPUs) it waits for a node with room (an autoscaler adds one),
    warning every ``reschedule_wait_s``, and gives up after ``reschedule_timeout_s``.
    """

    #: Seconds a replacement may stay unscheduled before the auto share stops waiting for
    #: room (and between warnings otherwise).
    reschedule_wait_s = 30.0
    #: Seconds to wait for room for a replacement with an explicit share before failing
    #: the run (it can then be continued with --resume).
    reschedule_timeout_s = 1800.0

    def __init__(self, cfg: RunConfig, buffer: Any, scheduling: Any | None = None, max_restores: int = 20,
                 spec: EnvSpec | None = None):
        self.cfg = cfg
        self.spec = spec  # passed to every individual (None: each resolves cfg.env itself)
        self.n = cfg.terl.pop_size
        self.buffer = buffer
        self.cpus = individual_cpus(cfg, in_placement_group=scheduling is not None)
        self.gpus = float(cfg.resources.gpus_per_individual)
        self.scheduling = scheduling if scheduling is not None else (
            "SPREAD" if cfg.resources.placement == "SPREAD" else "DEFAULT"
        )
        self.restore_points: dict[int, tuple[int, bytes]] = {}
        self._restored: list[dict] = []
        self.max_restores = max_restores
        self.num_restores = 0
        self.sole_trainer: int | None = None  # set by give_cpus_to (b in stage 2)
        self.actors = [self._create(i) for i in range(self.n)]
        ray.get([a.ping.remote() for a in self.actors])

    def _create(self, i: int, cpus: float | None = None) -> Any:
        # Torch threads come from td3.torch_threads alone (never from the CPU share), so
        # a Ray run computes exactly what the in-process run computes.
        return IndividualActor.options(
            num_cpus=self.cpus if cpus is None else cpus, num_gpus=self.gpus, scheduling_strategy=self.scheduling
        ).remote(i, self.cfg, BufferClient(self.buffer), self.spec)

    # ------------------------------------------------------------------ Population

    def submit(self, target: int | str, method: str, *args: Any) -> _Call:
        return _Call(target, method, args, self._launch(target, method, args))

    def _launch(self, target: int | str, method: str, args: tuple) -> Any:
        obj = self.buffer if target == "buffer" else self.actors[int(target)]
        ray_args = tuple(a.ref if isinstance(a, _Call) else a for a in args)
        return getattr(obj, method).remote(*ray_args)

    def gather(self, handles: Sequence[_Call]) -> list[Any]:
        try:
            return ray.get([h.ref for h in handles])
        except LOST:
            pass
        out = []
        for h in handles:
            restores: list[dict] = []
            while True:
                try:
                    out.append(ray.get(h.ref))
                    break
                except LOST as exc:
                    restores += self._recover(h, exc)
            if restores:  # env steps the retried call collected again (the lost attempt's episode
                res = out[-1]  # never reached the buffer): at most one episode
                steps = res[1] if h.method == "evaluate" else res["steps"] if h.method in ("run_slot", "rollout") else 0
                restores[0]["retried_steps"] = int(steps)
        return out

    #: Relaunches of one call whose individuals and buffer all answer a ping (a lost
    #: object, say) before the run stops instead of trying again.
    max_relaunches = 3

    def _recover(self, h: _Call, exc: Exception) -> list[dict]:
        """Restore every dead individual the call depends on, then launch it again.
        Returns the records of the restores it made.

        Raises:
            BufferLostError: the buffer actor is gone (its contents since the last
                checkpoint with it): the run must stop and continue with ``--resume``.
            RuntimeError: the call keeps failing although everything it needs is alive.
        """
        if h.target == "buffer" or not self._buffer_alive():
            raise BufferLostError(f"the replay-buffer actor died ({repr(exc).splitlines()[0][:200]})") from exc
        detected_at, before = time.time(), len(self._restored)
        targets = {int(h.target)} | {int(a.target) for a in h.args if isinstance(a, _Call) and a.target != "buffer"}
        dead = [i for i in sorted(targets) if not self._alive(i)]
        for i in dead:
            self._restore(i, repr(exc).splitlines()[0][:300], retried=h.method, detected_at=detected_at)
        if not dead:
            h.relaunches += 1
            if h.relaunches > self.max_relaunches:
                raise RuntimeError(f"{h.method} on individual {h.target} failed {h.relaunches} times although "
                                   f"every actor it needs is alive; last error: {repr(exc)[:300]}") from exc
        for a in h.args:
            if isinstance(a, _Call):
                a.ref = self._launch(a.target, a.method, a.args)
        h.ref = self._launch(h.target, h.method, h.args)
        return self._restored[before:]

    def _buffer_alive(self) -> bool:
        try:
            ray.get(self.buffer.ping.remote(), timeout=60)
            return True
        except (RayActorError, GetTimeoutError):
            return False

    def _alive(self, i: int) -> bool:
        try:
            ray.get(self.actors[i].ping.remote(), timeout=60)
            return True
        except (RayActorError, GetTimeoutError):
            return False

    def _restore(self, i: int, reason: str, retried: str = "", detected_at: float | None = None) -> None:
        self.num_restores += 1
        if self.num_restores > self.max_restores:
            raise RuntimeError(f"gave up after {self.max_restores} actor restores; last: {reason}")
        t0 = time.perf_counter()
        try:
            ray.kill(self.actors[i], no_restart=True)
        except Exception:  # noqa: BLE001 - already gone
            pass
        self.actors[i], cpus = self._replacement(i)
        from_t = 0
        if i in self.restore_points:
            from_t, blob = self.restore_points[i]
            ray.get(self.actors[i].set_state.remote(blob))
        if i == self.sole_trainer:  # a restored b keeps the CPUs of its (new) node
            ray.get(self.actors[i].set_threads.remote(self.stage2_threads(i)))
        ray.get(self.actors[i].ping.remote())
        now = time.time()
        self._restored.append(
            {"individual": i, "restored_from_t": from_t, "reason": reason, "retried_call": retried,
             "recovery_s": round(time.perf_counter() - t0, 3), "cpus": cpus, "retried_steps": 0,
             "detected_at": round(now if detected_at is None else detected_at, 3), "restored_at": round(now, 3)}
        )

    def _replacement(self, i: int) -> tuple[Any, float]:
        """A new actor for individual ``i``, once it runs, and the CPUs it holds (see the
        class docstring for what happens when no node has room for the share)."""
        auto = self.cfg.resources.cpus_per_individual is None
        cpus = self.cpus
        if auto and ray.available_resources().get("CPU", 0.0) < cpus - 1e-6:
            cpus = 0.0  # no room anywhere for the share: share a core at once
        actor = self._create(i, cpus)
        ping, t0, attempts = actor.ping.remote(), time.perf_counter(), 1
        while True:
            ready, _ = ray.wait([ping], timeout=self.reschedule_wait_s)
            if ready:
                try:
                    ray.get(ping)
                    return actor, cpus
                except RayActorError:  # it died at once (e.g. its node was lost too)
                    if attempts >= 3:
                        raise
            elif auto and cpus > 0:
                cpus = 0.0  # still not scheduled: no node has room for the share
            else:
                waited = time.perf_counter() - t0
                if waited >= self.reschedule_timeout_s:
                    raise RuntimeError(
                        f"the replacement of individual {i} found no node with room for it "
                        f"({cpus} CPUs, {self.gpus} GPUs) in {waited:.0f} s: add a node, or "
                        "continue the run with --resume"
                    )
                print(f"terl_ray: the replacement of individual {i} has not started after {waited:.0f} s; "
                      f"it needs a node with {cpus} CPUs and {self.gpus} GPUs free", flush=True)
                continue
            ray.kill(actor, no_restart=True)
            actor = self._create(i, cpus)
            ping, attempts = actor.ping.remote(), attempts + 1

    def set_restore_point(self, index: int, state: bytes, t: int = 0) -> None:
        self.restore_points[index] = (t, state)

    def restored(self) -> list[dict]:
        out, self._restored = self._restored, []
        return out

    def nodes(self) -> list[str]:
        """The node id of every individual."""
        return self.gather([self.submit(i, "__ray_call__", _node_id) for i in range(self.n)])

    def stage2_threads(self, i: int) -> int:
        """``resources.stage2_threads``, or auto: the CPUs the population's individuals
        hold on individual i's node (their share each, also for a replacement that had to
        share a core), rounded, within [td3.torch_threads, 4]."""
        if self.cfg.resources.stage2_threads is not None:
            return int(self.cfg.resources.stage2_threads)
        nodes = self.nodes()
        held = self.cpus * sum(1 for node in nodes if node == nodes[i])
        return max(self.cfg.td3.torch_threads, min(4, round(held)))

    def give_cpus_to(self, i: int) -> int:
        self.sole_trainer = i
        return int(self.gather([self.submit(i, "set_threads", self.stage2_threads(i))])[0])

    def kill(self) -> None:
        for a in self.actors:
            try:
                ray.kill(a, no_restart=True)
            except Exception:  # noqa: BLE001
                pass


# --------------------------------------------------------------------------- coordinator


def _node_id(_self: Any) -> str:
    return ray.get_runtime_context().get_node_id()


def perf_breakdown(coord_timing: dict, infos: list[dict]) -> dict:
    """Where the coordinator's active time went, and the share lost to Ray.

    - ``coordinator_overhead_s``: active time outside ``gather`` (bookkeeping, PSO maths,
      launching calls): no individual computes then;
    - ``parallelism``: mean number of individuals busy while the coordinator waits
      (sum of their busy time / wait time);
    - ``buffer_calls_critical_s``: the individuals' time inside buffer calls (Ray
      transfers), divided by that parallelism to put it on the wall-clock path;
    - ``ray_share``: (overhead + buffer calls on the path) / active time.
    """
    active, wait = coord_timing["active_s"], coord_timing["wait_s"]
    busy = sum(i["timing"]["busy_s"] for i in infos)
    buf = sum(i["timing"]["buffer_s"] for i in infos)
    par = busy / wait if wait > 0 else 1.0
    overhead = max(0.0, active - wait)
    crit = buf / max(par, 1.0)
    return {
        "active_s": round(active, 3),
        "coordinator_wait_s": round(wait, 3),
        "coordinator_overhead_s": round(overhead, 3),
        "individual_busy_s": round(busy, 3),
        "individual_buffer_call_s": round(buf, 3),
        "parallelism": round(par, 3),
        "buffer_calls_critical_s": round(crit, 3),
        "ray_share": round((overhead + crit) / active, 4) if active > 0 else None,
    }



def this_node_strategy(soft: bool = False) -> NodeAffinitySchedulingStrategy:
    """Pin an actor to the node of the caller (the head node under ``ray job submit``)."""
    return NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=soft)


@ray.remote(max_restarts=0)
class CoordinatorActor(CoordinatorService):
    """The :class:`~terl_ray.loops.coordinator_service.CoordinatorService` as a Ray actor, next to the
    buffer; it creates the buffer actor and the :class:`RayPopulation`, and drives TERL's
    coordinator (terl, td3) or the generation loop of a population method (erl, cemrl).

    The driver asks for one iteration at a time (``run_iteration``), draws progress from
    the events it gets back, and can stop cleanly between calls; this actor writes
    ``events.jsonl``, the checkpoints and the policy files (see the base class).

    Args:
        sinks: more event subscribers, run in this actor (e.g. :mod:`terl_ray.core.faults`).
    """

    def __init__(self, cfg: RunConfig, run_dir: str, resume_from: str | None = None,
                 scheduling: Any | None = None, sinks: Sequence[Any] = (), spec: EnvSpec | None = None):
        spec = spec if spec is not None else check_env(cfg.env)
        # The buffer lives on the coordinator's node: losing a worker cannot take it down.
        # (Inside a Tune trial, `scheduling` is the trial's placement group instead.)
        self.buffer = BufferActor.options(
            num_cpus=cfg.resources.cpus_buffer, scheduling_strategy=scheduling or this_node_strategy()
        ).remote(spec.obs_dim, spec.act_dim, cfg.td3.buffer_capacity)
        # The population is counted by generations.population_config (ERL: k + 1 actors).
        from terl_ray.loops.generations import population_config

        super().__init__(cfg, RayPopulation(population_config(cfg), self.buffer, scheduling=scheduling, spec=spec),
                         run_dir, resume_from=resume_from, sinks=sinks, spec=spec)
        self._t0 = time.perf_counter()

    def perf(self) -> dict:
        """Where the wall time went (see README, "Performance")."""
        infos = ray.get([a.info.remote() for a in self.pop.actors])
        try:
            buffer_rss = ray.get(self.buffer.peak_rss_mib.remote(), timeout=30)
        except (RayActorError, GetTimeoutError):  # the buffer was lost (the run stopped)
            buffer_rss = None
        rss = {"coordinator": peak_rss_mib(), "buffer": buffer_rss,
               "individuals": [i["peak_rss_mib"] for i in infos]}
        return perf_breakdown(self.coord.timing, infos) | {
            "stage2_threads": getattr(self.coord, "b_threads", None), "precision": precisions_of(infos),
            "individual_precision": [i.get("precision", "float32") for i in infos], "peak_rss_mib": rss,
            "individuals": infos, "restores": self.pop.num_restores}

    def individual_pids(self) -> list[int]:
        return ray.get([a.__ray_call__.remote(lambda self: __import__("os").getpid()) for a in self.pop.actors])

    def individual_nodes(self) -> list[str]:
        return self.pop.nodes()

    def shutdown(self) -> None:
        self.log.close()
        self.pop.kill()
        ray.kill(self.buffer, no_restart=True)


def start_coordinator(cfg: RunConfig, run_dir: str | Path, resume_from: str | Path | None = None,
                      scheduling: Any | None = None, sinks: Sequence[Any] = (), spec: EnvSpec | None = None) -> Any:
    """Create the coordinator actor on this node (it then creates buffer and population);
    it appends the run's events to ``run_dir/events.jsonl``."""
    return CoordinatorActor.options(num_cpus=0, scheduling_strategy=scheduling or this_node_strategy()).remote(
        cfg, str(run_dir), None if resume_from is None else str(resume_from), scheduling, list(sinks), spec
    )
