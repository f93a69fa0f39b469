"""The generation loop: drives a population method (ERL, CEM-RL, PDERL, ERL-Re2) like the
coordinator drives TERL. No Ray here.

A method (:mod:`terl_ray.algorithms`) decides what happens in a generation; this loop
carries it out through the coordinator's population interface
(:class:`~terl_ray.loops.coordinator.Population`: ``submit``/``gather`` on individuals and on
``"buffer"``), so the same code runs on :class:`~terl_ray.loops.coordinator.LocalPopulation`
in-process and on :class:`~terl_ray.service.actors.RayPopulation`, where the calls of one batch
(e.g. every member's evaluation) run at the same time on their actors. What the method
may ask is :class:`Ops`: rollouts (evaluations), training, actor weights, any other call
on one individual.

The loop owns what every method shares, under the project's protocol
(``ERL-FAMILY-SPEC.md``, "The common protocol"):

- the step count ``t``: every environment step of every rollout, counted as its
  results come back (test episodes are not);
- tests: after a generation that crossed one or more multiples of ``terl.test_every``,
  ``terl.test_episodes`` noise-free episodes of the actor the method deploys (ERL: its
  champion, CEM-RL: its mean), on individual 0's separate test environment, and of the
  RL agent itself where it is not deployed (ERL, PDERL: the record's ``rl_return``,
  never the method's score); the record's
  ``t`` is the step count when the test ran, ``due_t`` the points it stands for; a final
  test at the end (``final``);
- the budget: a run stops at the first episode end at or after ``total_steps``, in the
  middle of a generation if need be (at most one episode over, as TERL's runs). A batch
  of rollouts that cannot reach the budget runs at once, as always; one that could runs
  episode by episode in job order (members, then the RL agent, as their steps are
  counted) and, once ``t >= total_steps``, plays no further episode: it raises
  :class:`BudgetReached` with what it played, the method ends the generation there (no
  operator, training or injection runs after the stop) and says who its current
  champion is (``docs/erl-family.md``, "The budget"). The generation record then has
  ``cut_by_budget: true`` and a ``budget`` record follows it (``mid_generation``: whether the
  generation was cut, ``last_episode_steps``: the steps of the episode that reached the
  budget); then the tests due and the final test;
- checkpoints (every ``checkpoint_every`` steps, at the end of the generation that
  crosses the mark, and at the end) in the folder format of every population loop
  (:class:`~terl_ray.loops.base.PopulationLoop`):
  every individual's state, the buffer, ``coordinator.json`` (this loop's counters with
  the method's state and RNG) and ``method.npz`` (the method's arrays);
- the event log: ``algorithm`` (the resolved settings, once), ``generation`` (the
  method's record), ``budget`` (once, where the budget was reached), ``test``,
  ``checkpoint``, ``resumed``, ``restore``, ``stopped``;
- failures, as the coordinator handles them: every rollout offers its episodes to the
  buffer under a key (generation, job), so a call retried on a restored individual never
  adds them twice; a non-finite number (``NonFiniteError``) or a lost buffer
  (``BufferLostError``) stops the run with a ``stopped`` record and no further
  checkpoint (the last one holds the last good state; ``--resume`` continues from it).

It has the interface the coordinator actor and ``run.py`` use of a
:class:`~terl_ray.loops.coordinator.Coordinator` (``run_iteration`` runs one generation,
``done``, ``finish``, ``checkpoint``, ``checkpoint_due``, ``load_checkpoint``,
``progress``, ``timing``), so everything around it is shared.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from terl_ray.algorithms.interface import PopulationMethod
from terl_ray.algorithms.registry import method, runs_on
from terl_ray.algorithms.operators import run_actor_layout
from terl_ray.core.checkpoints import load_npz
from terl_ray.algorithms.config import RunConfig
from terl_ray.loops.base import PopulationLoop
from terl_ray.loops.coordinator import Coordinator, Event, LocalPopulation, Population, Sink
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.core.errors import BudgetReached

#: The individual whose separate test environment runs every test of a population method.
TEST_INDIVIDUAL = 0


def is_generation_algo(cfg: RunConfig) -> bool:
    """``cfg.algo`` runs on the generation loop (the registry's 'generations' methods)."""
    return runs_on(cfg.algo, "generations")


def population_size(cfg: RunConfig) -> int:
    """Individuals (actors under Ray) a run needs: TERL's n, or the method's count."""
    if is_generation_algo(cfg):
        return int(method(cfg.algo).method_class().num_individuals(cfg))
    return int(cfg.terl.pop_size)


def population_config(cfg: RunConfig) -> RunConfig:
    """The config the population is built from: ``terl.pop_size`` is the number of
    individuals (what ``LocalPopulation`` / ``RayPopulation`` read). Unchanged for TERL."""
    if not is_generation_algo(cfg):
        return cfg
    return replace(cfg, terl=replace(cfg.terl, pop_size=population_size(cfg)))


class Rollout(dict):
    """One evaluation asked by a method: individual, episodes, noise, actor (or None)."""




_ROLLOUT_OPTIONS = ("keep_obs", "max_steps", "discount", "random_actions")


def _rollout_options(job: Rollout) -> tuple:
    """``Individual.rollout``'s optional arguments after ``key``, positionally (Ray actor
    calls take them so too); none when the method asked for none."""
    opts = job.get("options") or {}
    unknown = set(opts) - set(_ROLLOUT_OPTIONS)
    if unknown:
        raise TypeError(f"unknown rollout options {sorted(unknown)}: use {', '.join(_ROLLOUT_OPTIONS)}")
    if not opts:
        return ()
    defaults = {"keep_obs": False, "max_steps": None, "discount": None, "random_actions": False}
    return tuple(opts.get(k, defaults[k]) for k in _ROLLOUT_OPTIONS)


def _merge(job: Rollout, runs: list[dict]) -> dict | None:
    """One job's result from its one-episode rollouts (as ``Individual.rollout`` returns
    for all of them at once; a retried episode's return is its fitness). None if it
    played none."""
    if not runs:
        return None
    returns = [float(r["fitness"]) if r.get("returns") is None else float(r["returns"][0]) for r in runs]
    out: dict[str, Any] = {"fitness": float(np.mean(returns)), "returns": returns,
                           "steps": int(sum(int(r["steps"]) for r in runs)),
                           "episode_steps": [int(r["steps"]) for r in runs],
                           "episodes": len(runs), "complete": len(runs) == int(job["episodes"])}
    if any(r.get("retried") for r in runs):
        out["retried"] = True
    if "obs" in runs[0]:
        out["obs"] = np.concatenate([r["obs"] for r in runs])
    for name in ("cut", "last_obs", "discounted"):
        if name in runs[0]:
            out[name] = [x for r in runs for x in r[name]]
    return out


class Ops:
    """What a method may ask of the population during a generation (see the module doc).

    Every batch of calls is launched at once and then gathered, so under Ray calls on
    different individuals run at the same time.
    """

    def __init__(self, loop: "GenerationLoop"):
        self._loop = loop

    @property
    def t(self) -> int:
        """Environment steps of the run so far (all rollouts)."""
        return self._loop.t

    def buffer_size(self) -> int:
        """Transitions in the shared buffer: every step taken, up to its capacity."""
        return min(self._loop.t, int(self._loop.cfg.td3.buffer_capacity))

    @staticmethod
    def rollout(individual: int, episodes: int, sigma: float = 0.0, actor: np.ndarray | None = None,
                **options: Any) -> Rollout:
        """One evaluation; ``options`` are :meth:`Individual.rollout`'s (``keep_obs``,
        ``max_steps``, ``discount``, ``random_actions``)."""
        return Rollout(individual=int(individual), episodes=int(episodes), sigma=float(sigma), actor=actor,
                       options=options)

    def rollouts(self, jobs: Sequence[Rollout]) -> list[dict]:
        """Run every rollout at once (``Individual.rollout``); their steps count toward t.
        Each offers its episodes under the key (generation, batch, job): a retried call
        never adds them twice.

        A batch whose episodes could together reach ``total_steps`` (at the longest
        episode the environment allows) runs episode by episode instead, in job order,
        and stops at the first episode end at or after the budget.

        Raises:
            BudgetReached: the budget was reached before the batch's last episode; it
                holds what was played (the steps are counted).
        """
        loop, pop = self._loop, self._loop.pop
        batch = loop._batches
        loop._batches += 1
        if not loop._batch_fits(jobs):
            return self._rollouts_to_budget(jobs, batch)
        res = loop._gather([pop.submit(j["individual"], "rollout", j["episodes"], j["sigma"], j["actor"],
                                       ("gen", loop.method.generation, batch, k), *_rollout_options(j))
                            for k, j in enumerate(jobs)])
        self._loop.t += sum(int(r["steps"]) for r in res)
        return res

    def _rollouts_to_budget(self, jobs: Sequence[Rollout], batch: int) -> list[dict]:
        """The batch one episode at a time (key (generation, batch, job, episode)), until
        its end or the first episode end at or after the budget."""
        loop, pop = self._loop, self._loop.pop
        total = int(loop.cfg.total_steps)
        played: list[list[dict]] = [[] for _ in jobs]
        todo = [(k, e) for k, j in enumerate(jobs) for e in range(int(j["episodes"]))]
        for n, (k, e) in enumerate(todo):
            if loop.t >= total:
                raise BudgetReached([_merge(jobs[k2], played[k2]) for k2 in range(len(jobs))], len(todo) - n)
            j = jobs[k]
            r = loop._gather([pop.submit(j["individual"], "rollout", 1, j["sigma"], j["actor"],
                                         ("gen", loop.method.generation, batch, k, e), *_rollout_options(j))])[0]
            loop.t += int(r["steps"])
            loop.last_episode_steps = int(r["steps"])
            played[k].append(r)
        return [_merge(j, p) for j, p in zip(jobs, played)]

    def train(self, individual: int, updates: int) -> int:
        """``updates`` TD3 updates of ``individual``'s learner on the shared buffer."""
        return int(self.call(individual, "train", int(updates)))

    def get_actor(self, individual: int) -> np.ndarray:
        return self.call(individual, "get_actor")

    def get_actors(self, individuals: Iterable[int]) -> list[np.ndarray]:
        return self.call_all(individuals, "get_actor")

    def call(self, individual: int, method: str, *args: Any) -> Any:
        return self._loop._gather([self._loop.pop.submit(int(individual), method, *args)])[0]

    def calls(self, calls: Sequence[tuple]) -> list[Any]:
        """Several calls ``(individual, method, *args)`` launched at once (e.g. PDERL's
        offspring on the members' workers while the RL agent trains), then gathered."""
        pop = self._loop.pop
        return self._loop._gather([pop.submit(int(c[0]), c[1], *c[2:]) for c in calls])

    def call_all(self, individuals: Iterable[int], method: str, *args: Any) -> list[Any]:
        pop = self._loop.pop
        return self._loop._gather([pop.submit(int(i), method, *args) for i in individuals])


class GenerationLoop(PopulationLoop):
    """Runs a population method (a ``generations`` method of :mod:`terl_ray.algorithms.registry`) over a
    :class:`~terl_ray.loops.coordinator.Population` built from :func:`population_config`.

    What every loop does (events, the failure rule, checkpoints, the loop's counters) is
    :class:`~terl_ray.loops.base.PopulationLoop`'s; this class is the generation, the
    budget rule, the tests of the deployed actors and the method's part of a checkpoint.

    Args:
        cfg: validated run config.
        population: in-process or Ray population with :func:`population_size` individuals.
        sinks: callables receiving every event as it is emitted.
        spec: the run's resolved environment (None: resolved here from ``cfg.env``).
    """

    def __init__(self, cfg: RunConfig, population: Population, sinks: Iterable[Sink] = (),
                 spec: EnvSpec | None = None):
        if not is_generation_algo(cfg):
            raise ValueError(f"algo {cfg.algo!r} is not a population method of the generation loop")
        self.cfg = cfg
        if population.n != population_size(cfg):
            raise ValueError(f"{cfg.algo} needs {population_size(cfg)} individuals, the population has {population.n}")
        PopulationLoop.__init__(self, population, sinks)
        spec = spec if spec is not None else check_env(cfg.env)
        cls = method(cfg.algo).method_class()
        self.method: PopulationMethod = cls(cfg, run_actor_layout(cfg, spec.obs_dim, spec.act_dim), spec)
        self.ops = Ops(self)
        self.max_episode_steps = spec.max_episode_steps
        self.last_episode_steps: int | None = None  # of the last episode run one at a time
        self.t = 0
        self.started = False
        self.next_test_t = int(cfg.terl.test_every)
        self._batches = 0  # rollout batches in this generation (part of the episode keys)
        # The last round of tests (one record per deployed actor; the policy files).
        self.last_round: list[dict] = []

    # ------------------------------------------------------------------ run

    def _batch_fits(self, jobs: Sequence[Rollout]) -> bool:
        """Whether a batch cannot reach the budget even if every episode runs as long as
        the environment allows (then it runs at once); the coordinator's rule for
        TERL's parallel iterations."""
        if self.max_episode_steps is None:
            return False
        worst = 0
        for j in jobs:
            cap = int(self.max_episode_steps)
            limit = (j.get("options") or {}).get("max_steps")
            if limit is not None:
                cap = min(cap, int(limit))
            worst += int(j["episodes"]) * cap
        return self.t + worst < int(self.cfg.total_steps)

    def _iteration(self, ev: list[Event]) -> None:
        """One generation (``run_iteration``: the coordinator's name, so the driver runs either)."""
        self._flush(ev)
        self._batches = 0
        if not self.started:
            for rec in self.method.start(self.ops):
                self.emit({**rec, "t": self.t}, ev)
            self.started = True
        rec = self.method.run_generation(self.ops)
        self.emit(rec, ev)
        if self.t >= self.cfg.total_steps:
            # Where and how the budget was reached (once: no generation starts after it).
            self.emit({"kind": "budget", "t": self.t, "total_steps": int(self.cfg.total_steps),
                       "generation": int(rec["generation"]), "mid_generation": bool(rec.get("cut_by_budget", False)),
                       "last_episode_steps": self.last_episode_steps}, ev)
        due = self.tests_due()
        if due:
            self._test(ev, due=due)
        self._flush(ev)

    def _test(self, ev: list[Event], final: bool = False, due: Sequence[int] = ()) -> None:
        """Noise-free episodes of each deployed actor on the test env (steps not counted):
        one ``test`` record per actor the method deploys (ERL and CEM-RL deploy one; a
        method that reports the better of two, like ERL-Re2, deploys both). A method's
        ``also_tested()`` (ERL, PDERL: ``[("rl", k)]``) names actors tested in the same
        round but not deployed: their returns go into every record of the round as
        ``rl_returns``, ``rl_return`` (their mean) and ``rl_individual``."""
        self.last_round = []
        # Actors tested beside the deployed ones but not reported as the method's score
        # (ERL's and PDERL's RL agent): the same noise-free episodes, on the individual's
        # own test env with its own actor (so the deployed actors' test episodes are the
        # ones they were before), as fields <what>_return(s) of this round's records.
        beside: dict[str, Any] = {}
        for what, index in getattr(self.method, "also_tested", lambda: [])():
            got = [float(x) for x in self.ops.call(index, "test", self.cfg.terl.test_episodes)]
            beside.update({f"{what}_returns": got, f"{what}_return": float(np.mean(got)),
                           f"{what}_individual": int(index)})
        for what, index, actor in self.method.deployed():
            returns = [float(x) for x in self.ops.call(TEST_INDIVIDUAL, "test_actor", actor,
                                                       self.cfg.terl.test_episodes)]
            rec = self.test_record(1, index, returns, due=due, final=final,
                                   head={"actor": what, "generation": self.method.generation - 1}, tail=beside)
            summary = {"t": self.t, "return_mean": rec["return_mean"], "individual": int(index), "actor": what}
            self.best.offer(summary, actor)
            self.last_round.append(summary)
            self.tested(rec, ev)

    def final_policy(self) -> tuple[np.ndarray, dict] | None:
        """What ``policy.pt`` holds now: the deployed actor (the method's first, e.g. ERL's
        champion, CEM-RL's mean), or, right after a test round, the actor that tested best
        in it (ERL-Re2 deploys its champion and its RL agent), with that test's
        ``return_mean``. None before the first generation: nothing is deployed yet."""
        if self.method.generation == 0:
            return None
        deployed = self.method.deployed()
        meta: dict = {"which": "final", "t": int(self.t)}
        j = 0
        if self.last_round and self.last_round[0]["t"] == self.t:  # nothing changed since that round
            j = int(np.argmax([r["return_mean"] for r in self.last_round]))
            meta["return_mean"] = float(self.last_round[j]["return_mean"])
        what, index, actor = deployed[j]
        meta.update(individual=int(index), deployed=what)
        return np.asarray(actor, np.float32), meta

    def _can_test(self) -> bool:
        return self.method.generation > 0  # nothing is deployed before the first generation

    # ------------------------------------------------------------------ checkpoints

    def own_state(self) -> dict:
        mst, _ = self.method.state()
        return {"algo": self.cfg.algo, "t": self.t, "started": self.started, "next_test_t": self.next_test_t,
                "method": mst, "last_round": self.last_round}

    def save_own(self, tmp: Path) -> None:
        _, arrays = self.method.state()
        np.savez(tmp / "method.npz", **arrays)

    def load_own(self, st: dict, ckpt: Path) -> None:
        if st.get("algo") != self.cfg.algo:
            raise ValueError(f"{ckpt} holds a {st.get('algo')!r} run, not {self.cfg.algo!r}")
        self.t, self.started = int(st["t"]), bool(st["started"])
        self.next_test_t = int(st["next_test_t"])
        arrays = load_npz(ckpt / "method.npz")  # allow_pickle=False: no pickled object is read
        self.method.load_state(st["method"], arrays)
        self.last_round = list(st.get("last_round", []))

    def progress(self) -> dict:
        return {"t": self.t, "stage": f"generation {self.method.generation}", "generation": self.method.generation,
                "done": self.done, "stopped": self.stopped}


def make_driver(cfg: RunConfig, population: Population, sinks: Iterable[Sink] = (),
                spec: EnvSpec | None = None) -> Coordinator | GenerationLoop:
    """The driver of a run: TERL's coordinator (terl, td3) or the generation loop (``spec``:
    the run's resolved environment, None: resolved from ``cfg.env``)."""
    if is_generation_algo(cfg):
        return GenerationLoop(cfg, population, sinks, spec)
    return Coordinator(cfg, population, sinks, spec)


def run_generations_local(cfg: RunConfig, sinks: Iterable[Sink] = (), until_t: int | None = None,
                          run_dir: str | Path | None = None) -> tuple[GenerationLoop, list[Event]]:
    """Run a population method fully in this process (no Ray)."""
    loop = GenerationLoop(cfg, LocalPopulation(population_config(cfg)), sinks)
    return loop, loop.run(until_t=until_t, run_dir=run_dir)


__all__ = ["BudgetReached", "GenerationLoop", "Ops", "TEST_INDIVIDUAL", "make_driver", "population_config", "population_size",
           "run_generations_local"]
