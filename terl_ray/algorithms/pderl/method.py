"""PDERL (Bodnar, Day & Lio, AAAI 2020), TD3 variant: what happens in one generation.

A method decides; the generation loop (:mod:`terl_ray.loops.generations`) carries it out
through the population interface, in one process or on Ray. No Ray here.

The authors' ``core/agent.py`` ``Agent.train`` (``crisbodnar/pderl``, run as its README
says, ``run_pderl.py -distil -proximal_mut``), one generation:

1. every EA actor plays ``num_evals`` noise-free episodes (fitness: their mean); every
   transition goes to the shared buffer *and* to that member's genetic memory (its last
   ``individual_bs`` = 8,000 transitions);
2. ``SSNE.epoch`` (``core/mod_neuro_evo.py``) makes the next generation
   (:func:`~terl_ray.algorithms.operators.pderl_epoch_plan`): elites copied with their
   memories; each unselected slot receives a *distillation* child of a pair of
   ``new elites + selected``, the pairs taken by summed fitness: the child starts from the
   less fit parent, gets the latest 4,000 transitions of each parent (shuffled) as its
   memory, and for 12 epochs imitates, on those states, whichever parent's action the RL
   critic values higher (:func:`~terl_ray.algorithms.pderl.operators.distill`); then every
   slot but the new elites is *proximally mutated* with probability 0.9: Gaussian noise of
   std ``mut_mag`` on every weight-matrix entry, divided by the sensitivity of the actions
   to it on 256 states of the member's memory
   (:func:`~terl_ray.algorithms.pderl.operators.proximal_mutation`);
3. the RL agent plays one noisy episode into the buffer and its own genetic memory;
4. once the buffer holds more than the learning threshold, the RL agent makes one TD3
   update per environment step of the generation (``frac_frames_train = 1.0``);
5. every ``rl_to_ea_synch_period`` generations (counted from 1, whether or not the agent
   has trained) its actor and its genetic memory replace the member that had the worst
   fitness in step 1, or the next slot if that slot now holds the best actor's copy.

Roles: individuals ``0 .. k-1`` are the EA members' workers (critics released), ``k`` the
RL agent (a :class:`~terl_ray.core.td3.TD3Learner`). The members' weights and genetic
memories are this method's state (only the memories' *states* are kept: the only fields
either operator reads). The RL episode runs beside the EA episodes (it does not depend on
the epoch); the critic's choices for the distillations are made on the RL agent before it
trains (the authors distil before the RL agent's episode and training); then the
distillations and mutations run on the members' workers, one call per slot, at the same
time as the RL agent's training.

Differences from the authors' code (also in docs/erl-family.md):

- the RL learner is our TD3 (256-256 ReLU, TERL's TD3 settings, Gaussian exploration
  noise ``pderl.rl_sigma``) instead of their DDPG (128-128 tanh with layer norm, OU noise;
  ``pderl.actor: authors`` gives every actor their architecture, :mod:`terl_ray.algorithms.erl.actor`);
  the critic that picks the imitation targets is TD3's Q1;
- the learning threshold is ``td3.learning_starts`` (theirs: 5 x batch size = 640);
- the champion is tested by the project's protocol, not 5 episodes per generation;
- the selected members are never distilled among themselves (``crossover_prob`` 0, the
  authors' value, is the only one offered);
- weights are flat float32 vectors, every draw comes from numpy generators seeded from the
  run's seed (theirs: ``random``, ``fastrand``, ``np.random``, torch's generator).
"""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Event, Ops
from terl_ray.algorithms.config import RunConfig, pderl_settings
from terl_ray.core.envs import EnvSpec
from terl_ray.core.errors import BudgetReached
from terl_ray.algorithms.operators import cut_champion, digest
from terl_ray.algorithms.pderl.plan import (distillation_memory, memory_add, memory_latest, pderl_epoch_plan,
                                            pderl_replace_index)


class PDERL:
    """PDERL's generation as a plain-Python decision maker.

    Args:
        cfg: the run's config (``cfg.pderl``, per-task values resolved by
            :func:`~terl_ray.algorithms.pderl.config.pderl_settings`).
        layout: shapes of the actor's tensors (``operators.actor_layout``).
    """

    name = "pderl"

    def __init__(self, cfg: RunConfig, layout: list[tuple[int, ...]], spec: EnvSpec | None = None):
        self.cfg = cfg
        self.settings = pderl_settings(cfg)
        self.k = int(self.settings["pop_size"])
        self.rl = self.k
        self.layout = layout
        self.capacity = int(self.settings["genetic_memory"])
        self.rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x50_44_45_52]))
        self.pop: list[np.ndarray] = []
        self.memories: list[np.ndarray] = []
        self.rl_memory: np.ndarray | None = None
        self.champion: np.ndarray | None = None
        self.champion_index: int | None = None
        self.generation = 0

    @staticmethod
    def num_individuals(cfg: RunConfig) -> int:
        """k EA workers plus the RL agent."""
        return int(cfg.pderl.pop_size) + 1

    def start(self, ops: Ops) -> list[Event]:
        """The initial members are the workers' seeded initial actors with empty memories."""
        self.pop = [np.asarray(x, np.float32).copy() for x in ops.get_actors(range(self.k))]
        obs_dim = self.layout[0][1]
        self.memories = [np.zeros((0, obs_dim), np.float32) for _ in range(self.k)]
        self.rl_memory = np.zeros((0, obs_dim), np.float32)
        ops.call_all(range(self.k), "release_critic")
        return [{"kind": "algorithm", "algo": self.name, "settings": dict(self.settings),
                 "ea_individuals": list(range(self.k)), "rl_individual": self.rl,
                 "learning_starts": int(self.cfg.td3.learning_starts),
                 "injection_period": int(self.settings["synch_period"])}]  # generations, counted from 1

    def run_generation(self, ops: Ops) -> Event:
        """One generation of ``Agent.train`` (module docstring). Returns its record."""
        s, cap, k = self.settings, self.capacity, self.k
        t0 = ops.t
        before = [digest(x) for x in self.pop]
        mem_before = [len(m) for m in self.memories]
        jobs = [ops.rollout(i, s["num_evals"], 0.0, self.pop[i], keep_obs=True) for i in range(k)]
        jobs.append(ops.rollout(self.rl, 1, s["rl_sigma"], None, keep_obs=True))
        try:
            res = ops.rollouts(jobs)
        except BudgetReached as stop:
            return self._cut(stop, t0, before, mem_before, ops.t)
        ea, rl = res[:k], res[k]
        mem = [memory_add(self.memories[i], ea[i]["obs"], cap) for i in range(k)]
        self.rl_memory = memory_add(self.rl_memory, rl["obs"], cap)
        mem_evaluated = [len(m) for m in mem]
        fitness = [float(r["fitness"]) for r in ea]
        champ = int(np.argmax(fitness))
        self.champion, self.champion_index = self.pop[champ].copy(), champ
        plan = pderl_epoch_plan(fitness, self.rng, s["elite_fraction"], s["tournament_size"], s["mutation_prob"])
        new = [x.copy() for x in self.pop]
        for master, slot in plan.clones:  # SSNE.clone: actor and genetic memory
            new[slot], mem[slot] = new[master].copy(), mem[master]
        targets_jobs, children = [], {}
        for slot, first, second in plan.distillations:
            children[slot] = distillation_memory(mem[first], mem[second], cap, self.rng)
            targets_jobs.append((new[first], new[second], children[slot]))
        targets = ops.call(self.rl, "pderl_targets", targets_jobs) if targets_jobs else []
        work: dict[int, dict] = {}
        for (slot, first, second), tg in zip(plan.distillations, targets):
            work[slot] = {"x": new[second], "states": children[slot], "targets": tg}
            mem[slot] = children[slot]
        for slot in plan.mutated:
            n = min(int(s["mutation_batch_size"]), len(mem[slot]))
            rows = self.rng.choice(len(mem[slot]), size=n, replace=False)
            job = work.setdefault(slot, {"x": new[slot]})
            job["mutation_states"] = mem[slot][rows]
        for slot in sorted(work):
            work[slot]["seed"] = int(self.rng.integers(2**63 - 1))
        gen_frames = ops.t - t0
        trained = ops.buffer_size() > int(self.cfg.td3.learning_starts)
        calls = [(slot, "pderl_offspring", work[slot], s) for slot in sorted(work)]
        if trained:
            calls.append((self.rl, "train", gen_frames))
        out = ops.calls(calls)
        updates = int(out[-1]) if trained else 0
        stats = {}
        for (slot, *_), o in zip(calls, out):
            if slot != self.rl or not trained:
                new[slot] = np.asarray(o["x"], np.float32)
                stats[slot] = o["stats"]
        after_epoch = [digest(x) for x in new]
        mem_epoch = [len(m) for m in mem]
        injected = rl_digest = None
        if (self.generation + 1) % int(s["synch_period"]) == 0:  # Agent.rl_to_evo
            injected = pderl_replace_index(fitness, plan.new_elites[0])
            new[injected] = np.asarray(ops.get_actor(self.rl), np.float32).copy()
            mem[injected] = memory_latest(self.rl_memory, cap)
            rl_digest = digest(new[injected])
        self.pop, self.memories = new, mem
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
            "fitness": fitness, "member_steps": [int(r["steps"]) for r in ea],
            "member_returns": [r["returns"] for r in ea], "num_evals": s["num_evals"],
            "rl": {"individual": self.rl, "fitness": float(rl["fitness"]), "steps": int(rl["steps"])},
            "champion": champ, "rank": plan.rank, "elites": plan.elites, "draws": plan.draws,
            "selected": plan.selected, "unselected": plan.unselected, "new_elites": plan.new_elites,
            "clones": plan.clones, "groups": plan.groups, "distillations": plan.distillations,
            "mutated": plan.mutated, "op": plan.op, "parents": plan.parents,
            "operator_stats": {str(k_): v for k_, v in sorted(stats.items())},
            "trained": trained, "updates": updates, "injected": injected, "rl_digest": rl_digest,
            "memory_before": mem_before, "memory_evaluated": mem_evaluated, "memory_epoch": mem_epoch,
            "memory_after": [len(m) for m in mem], "rl_memory": len(self.rl_memory),
            "digests_before": before, "digests_epoch": after_epoch, "digests_after": [digest(x) for x in self.pop],
        }
        self.generation += 1
        return rec

    def _cut(self, stop: BudgetReached, t0: int, before: list[str], mem_before: list[int], t: int) -> Event:
        """The generation the budget stopped during its evaluation: the episodes played
        are recorded, the champion is :func:`~terl_ray.algorithms.operators.cut_champion`'s,
        and nothing else runs (no epoch, distillation, training or injection; the genetic
        memories stay as they were)."""
        k = self.k
        ea, rl = stop.results[:k], stop.results[k]
        fitness = [float(r["fitness"]) if r is not None and r["complete"] else None for r in ea]
        partial = [float(r["fitness"]) if r is not None else None for r in ea]
        champ, source = cut_champion(fitness, partial, self.champion_index)
        if source != "previous":
            self.champion, self.champion_index = self.pop[champ].copy(), champ
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": t,
            "cut_by_budget": True, "episodes_skipped": stop.skipped, "fitness": fitness,
            "member_steps": [int(r["steps"]) if r is not None else 0 for r in ea],
            "member_returns": [r["returns"] if r is not None else [] for r in ea],
            "num_evals": self.settings["num_evals"],
            "rl": None if rl is None else {"individual": self.rl, "fitness": float(rl["fitness"]),
                                           "steps": int(rl["steps"])},
            "champion": int(self.champion_index), "champion_from": source,
            "memory_before": mem_before, "digests_before": before,
        }
        self.generation += 1
        return rec

    def also_tested(self) -> list[tuple[str, int]]:
        """Tested at every test beside the champion, not reported as the method's score:
        the RL agent's own actor (the test record's ``rl_return``)."""
        return [("rl", self.rl)]

    def deployed(self) -> list[tuple[str, int, np.ndarray]]:
        """What the tests run: the fittest member of the last generation, as evaluated;
        after a generation cut by the budget, the champion
        :func:`~terl_ray.algorithms.operators.cut_champion` says."""
        if self.champion is None:
            raise RuntimeError("no generation has run yet: there is no champion to test")
        return [("champion", int(self.champion_index), self.champion)]

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {f"pop_{i}": x for i, x in enumerate(self.pop)}
        arrays.update({f"memory_{i}": m for i, m in enumerate(self.memories)})
        arrays["rl_memory"] = self.rl_memory
        if self.champion is not None:
            arrays["champion"] = self.champion
        return ({"rng": self.rng.bit_generator.state, "generation": self.generation,
                 "champion_index": self.champion_index, "k": self.k}, arrays)

    def load_state(self, st: dict, arrays: dict[str, np.ndarray]) -> None:
        self.rng.bit_generator.state = st["rng"]
        self.generation, self.champion_index = int(st["generation"]), st["champion_index"]
        k = int(st["k"])
        self.pop = [np.asarray(arrays[f"pop_{i}"], np.float32) for i in range(k)]
        self.memories = [np.asarray(arrays[f"memory_{i}"], np.float32) for i in range(k)]
        self.rl_memory = np.asarray(arrays["rl_memory"], np.float32)
        self.champion = np.asarray(arrays["champion"], np.float32) if "champion" in arrays else None
