"""ERL-Re2 (Hao et al., ICLR 2023): what happens in one generation.

A method decides; the generation loop (:mod:`terl_ray.loops.generations`) carries it out
through the population interface, in one process or on Ray. No Ray here.

The authors' ``core/agent.py`` ``Agent.train`` (``yeshenpy/ERL-Re2``, run with ``run.sh``),
one generation:

1. once the RL agent has taken ``init_steps`` steps of its own (``td3.learning_starts``;
   theirs 10,000), the EA evaluates every head on the shared encoder: with probability
   ``theta`` (0.5) one full noise-free episode each (fitness: the return); otherwise a
   short rollout of H = ``time_steps`` (200) steps, fitness = its discounted return plus
   ``gamma^H min(Q1, Q2)`` of the PeVFA at the state reached, for that head (no bootstrap
   when the episode ended earlier). Every step of both counts and goes to the buffer.
   Before that, the EA does not evaluate and every fitness is 0;
2. ``SSNE.epoch`` on the heads (ERL's epoch, :func:`~terl_ray.algorithms.operators.ssne_epoch`,
   with ERL-Re2's row crossover :func:`~terl_ray.algorithms.operators.re2_crossover` and head
   mutation :func:`~terl_ray.algorithms.operators.re2_mutate`); it runs every generation,
   on zero fitnesses before the EA starts, as the code has it;
3. the RL agent plays one episode: uniform random actions while its own steps are below
   ``init_steps``, then its policy with Gaussian noise ``rl_sigma``;
4. once it has taken ``init_steps`` steps and the buffer holds ``train_min_buffer`` (5,000)
   transitions, one ``TD3.train`` call of as many updates as the generation took steps
   (:class:`~terl_ray.algorithms.erl_re2.learner.ERLRe2Learner`), the epoch's heads fixed in it;
5. then, every ``synch_period`` generations (counted from 1), its head replaces the worst
   member of step 1 (the next slot if that is where the best head's copy went).

Roles: individuals ``0 .. k-1`` are the EA heads' workers (they drop the critic and the
PeVFA and keep a policy container), ``k`` the RL agent (the whole learner). The heads are
this method's state; each evaluation call sends the encoder with the head. The encoder is
read from the RL agent at the start of the generation, so the EA and the RL agent act on
the same encoder, as in the code (training comes after). The RL episode runs beside the
EA's (independent); the bootstrap values are one call on the RL agent before it trains.

Tested (the project's protocol; the authors report the better of the two): the champion
(the fittest head of the last generation, on the encoder it was evaluated with) and the
RL agent's policy at the time of the test.

Differences from the authors' code (also in docs/erl-family.md):

- the learning threshold: ``init_steps`` is ``td3.learning_starts`` (default 10,000, the
  authors' value);
- action scaling: their tasks' boxes are [-1, 1] and they act with raw tanh outputs; here
  every policy scales tanh to the task's box (the same on those tasks);
- their champion and RL agent are tested for 10 episodes every generation (and that
  generation's fitness is taken before any test); here the protocol's tests;
- ``crossover_prob`` is fixed at 0 (their code would call PDERL's distillation there, which
  cannot run on heads); ``-use_all`` and the other ablation flags are not offered;
- every draw comes from numpy / torch generators seeded from the run's seed.
"""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Event, Ops
from terl_ray.algorithms.config import RunConfig, erl_re2_settings
from terl_ray.core.envs import EnvSpec, check_env
from terl_ray.core.errors import BudgetReached
from terl_ray.algorithms.erl_re2.operators import (HeadMutationParams, head_layout, linear_init, re2_crossover,
                                                   re2_mutate)
from terl_ray.algorithms.operators import cut_champion, digest, ssne_epoch
from terl_ray.algorithms.pderl.plan import pderl_replace_index


class ERLRe2:
    """ERL-Re2's generation as a plain-Python decision maker.

    Args:
        cfg: the run's config (``cfg.erl_re2``, resolved by :func:`~terl_ray.algorithms.erl_re2.config.erl_re2_settings`).
        layout: the TD3 actor's layout (unused: a member here is a linear head, laid out by
            :func:`~terl_ray.algorithms.operators.head_layout`; kept for a uniform constructor).
    """

    name = "erl-re2"

    def __init__(self, cfg: RunConfig, layout: list[tuple[int, ...]], spec: EnvSpec | None = None):
        self.cfg = cfg
        self.settings = erl_re2_settings(cfg)
        s = self.settings
        self.k = int(s["pop_size"])
        self.rl = self.k
        spec = spec if spec is not None else check_env(cfg.env)
        self.act_dim, self.embed_dim = int(spec.act_dim), int(s["encoder_sizes"][-1])
        self.layout = head_layout(self.embed_dim, self.act_dim)
        self.mutation = HeadMutationParams(strength=s["mut_strength"], frac=s["frac"],
                                           super_strength=s["super_mut_strength"],
                                           prob_reset_and_sup=s["prob_reset_and_sup"], clamp=s["weight_clamp"])
        self.rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x52_45_32]))
        self.heads: list[np.ndarray] = []
        self.champion: np.ndarray | None = None  # encoder (as evaluated) + head
        self.champion_index: int | None = None
        self.rl_policy: np.ndarray | None = None  # the RL agent's encoder + head after the generation
        self.rl_frames = 0  # agent.py rl_agent_frames: the RL agent's own steps
        self.evo_times = 0  # generations in which the EA evaluated
        self.generation = 0

    @staticmethod
    def num_individuals(cfg: RunConfig) -> int:
        """k EA workers plus the RL agent."""
        return int(cfg.erl_re2.pop_size) + 1

    def _cross(self, a: np.ndarray, b: np.ndarray, rng: np.random.Generator):
        return re2_crossover(a, b, self.act_dim, self.embed_dim, rng)

    def _mutate(self, a: np.ndarray, rng: np.random.Generator):
        return re2_mutate(a, self.act_dim, self.embed_dim, rng, self.mutation)

    def start(self, ops: Ops) -> list[Event]:
        """k fresh heads (``GeneticAgent``'s ``Actor(args)``: nn.Linear's default
        initialisation, drawn here); the EA workers drop their critics and PeVFAs."""
        self.heads = [linear_init(self.embed_dim, self.act_dim, self.rng) for _ in range(self.k)]
        ops.call_all(range(self.k), "release_critic")
        return [{"kind": "algorithm", "algo": self.name, "settings": dict(self.settings),
                 "ea_individuals": list(range(self.k)), "rl_individual": self.rl,
                 "head_size": int(self.heads[0].size),
                 "injection_period": int(self.settings["synch_period"])}]  # generations, once init_steps are taken

    def run_generation(self, ops: Ops) -> Event:
        """One generation of ``Agent.train`` (module docstring). Returns its record."""
        s, k = self.settings, self.k
        t0 = ops.t
        before = [digest(h) for h in self.heads]
        init = int(s["init_steps"])
        ea_on = self.rl_frames >= init
        encoder = np.asarray(ops.call(self.rl, "re2_encoder"), np.float32)
        mode = "warm-up"
        jobs = []
        if ea_on:
            self.evo_times += 1
            mode = "episode" if self.rng.random() < s["theta"] else "short"
            for i in range(k):
                policy = np.concatenate([encoder, self.heads[i]])
                if mode == "episode":
                    jobs.append(ops.rollout(i, s["num_evals"], 0.0, policy))
                else:
                    jobs.append(ops.rollout(i, 1, 0.0, policy, max_steps=int(s["time_steps"]),
                                            discount=float(s["discount"])))
        rl_random = self.rl_frames < init
        jobs.append(ops.rollout(self.rl, 1, 0.0 if rl_random else float(s["rl_sigma"]), None,
                                random_actions=rl_random))
        try:
            res = ops.rollouts(jobs)
        except BudgetReached as stop:
            return self._cut(stop, ops, mode, encoder, t0, before)
        ea, rl = res[:-1], res[-1]
        self.rl_frames += int(rl["steps"])
        boot: list[float | None] = [None] * k
        discounted = cut = None
        if mode == "episode":
            fitness = [float(r["fitness"]) for r in ea]
        elif mode == "short":
            discounted, cut, boot, fitness = self._short_fitness(ops, ea, [True] * k)
        else:
            fitness = [0.0] * k
        champ = int(np.argmax(fitness))
        self.champion, self.champion_index = np.concatenate([encoder, self.heads[champ]]), champ
        new, epoch = ssne_epoch(self.heads, fitness, self.layout, self.rng, s["elite_fraction"], s["tournament_size"],
                                0.0, s["mutation_prob"], crossover_fn=self._cross, mutate_fn=self._mutate)
        after_epoch = [digest(h) for h in new]
        gen_frames = ops.t - t0
        trained = self.rl_frames >= init and ops.buffer_size() >= int(s["train_min_buffer"])
        updates = 0
        if trained:
            updates = int(ops.call(self.rl, "re2_train", gen_frames, np.stack(new), self.evo_times > 0))
        injected = rl_digest = None
        if self.rl_frames >= init and (self.generation + 1) % int(s["synch_period"]) == 0:  # Agent.rl_to_evo
            injected = pderl_replace_index(fitness, epoch.new_elites[0])
            new[injected] = np.asarray(ops.call(self.rl, "re2_head"), np.float32).copy()
            rl_digest = digest(new[injected])
        self.heads = new
        self.rl_policy = np.asarray(ops.get_actor(self.rl), np.float32)
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
            "mode": mode, "fitness": fitness, "member_steps": [int(r["steps"]) for r in ea],
            "member_returns": [r["returns"] for r in ea], "discounted": discounted, "cut": cut, "bootstrap": boot,
            "rl": {"individual": self.rl, "fitness": float(rl["fitness"]), "steps": int(rl["steps"]),
                   "random": rl_random},
            "rl_frames": self.rl_frames, "evo_times": self.evo_times, "champion": champ,
            "rank": epoch.rank, "elites": epoch.elites, "draws": epoch.draws, "selected": epoch.selected,
            "unselected": epoch.unselected, "new_elites": epoch.new_elites, "clones": epoch.clones,
            "crossovers": epoch.crossovers, "mutated": epoch.mutated, "mutations": epoch.mutations,
            "op": epoch.op, "parents": epoch.parents,
            "trained": trained, "updates": updates, "injected": injected, "rl_digest": rl_digest,
            "encoder_digest": digest(encoder),
            "digests_before": before, "digests_epoch": after_epoch, "digests_after": [digest(h) for h in self.heads],
        }
        self.generation += 1
        return rec

    def _short_fitness(self, ops: Ops, ea: list, done: list[bool]) -> tuple[list, list, list, list]:
        """Short rollouts' fitness: the discounted return of the first ``time_steps`` steps,
        plus ``discount ** time_steps`` times the RL agent's PeVFA value of the last state
        where the rollout was cut there (``Agent.evaluate``'s bootstrap, asked of the RL
        individual in one call for every cut head). A head whose ``done`` is False (the
        budget stopped it) gets None in every list. Returns (discounted, cut, bootstrap,
        fitness), each one entry per head."""
        s, k = self.settings, self.k
        boot: list[float | None] = [None] * k
        discounted = [float(r["discounted"][0]) if d else None for r, d in zip(ea, done)]
        cut = [bool(r["cut"][0]) if d else None for r, d in zip(ea, done)]
        idx = [i for i in range(k) if done[i] and cut[i]]
        if idx:
            vals = ops.call(self.rl, "re2_bootstrap", [ea[i]["last_obs"][0] for i in idx],
                            [self.heads[i] for i in idx])
            for i, v in zip(idx, vals):
                boot[i] = float(v)
        g_h = float(s["discount"]) ** int(s["time_steps"])
        fitness = [discounted[i] + (g_h * boot[i] if cut[i] else 0.0) if done[i] else None for i in range(k)]
        return discounted, cut, boot, fitness

    def _cut(self, stop: BudgetReached, ops: Ops, mode: str, encoder: np.ndarray, t0: int, before: list[str]) -> Event:
        """The generation the budget stopped during the EA's evaluation (a warm-up
        generation, one RL episode, is never cut): the fitness of every head evaluated in
        full (a short rollout's with its bootstrap), the champion of
        :func:`~terl_ray.algorithms.operators.cut_champion`, and nothing else (no epoch,
        training or injection)."""
        k = self.k
        ea, rl = stop.results[:k], stop.results[k]
        if rl is not None:
            self.rl_frames += int(rl["steps"])
        done = [r is not None and r["complete"] for r in ea]
        boot: list[float | None] = [None] * k
        discounted = cut = None
        if mode == "episode":
            fitness = [float(r["fitness"]) if d else None for r, d in zip(ea, done)]
            partial = [float(r["fitness"]) if r is not None else None for r in ea]
        else:  # "short": one rollout per head, so a head that played is complete
            discounted, cut, boot, fitness = self._short_fitness(ops, ea, done)
            partial = fitness
        champ, source = cut_champion(fitness, partial, self.champion_index)
        if source != "previous":
            self.champion, self.champion_index = np.concatenate([encoder, self.heads[champ]]), champ
        self.rl_policy = np.asarray(ops.get_actor(self.rl), np.float32)  # not trained since the last generation
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
            "cut_by_budget": True, "episodes_skipped": stop.skipped, "mode": mode, "fitness": fitness,
            "member_steps": [int(r["steps"]) if r is not None else 0 for r in ea],
            "member_returns": [r["returns"] if r is not None else [] for r in ea],
            "discounted": discounted, "cut": cut, "bootstrap": boot,
            "rl": None if rl is None else {"individual": self.rl, "fitness": float(rl["fitness"]),
                                           "steps": int(rl["steps"]), "random": False},
            "rl_frames": self.rl_frames, "evo_times": self.evo_times,
            "champion": int(self.champion_index), "champion_from": source,
            "encoder_digest": digest(encoder), "digests_before": before,
        }
        self.generation += 1
        return rec

    def deployed(self) -> list[tuple[str, int, np.ndarray]]:
        """The champion head on the encoder it was evaluated with, and the RL agent's
        policy; after a generation cut by the budget, the champion
        :func:`~terl_ray.algorithms.operators.cut_champion` says."""
        if self.champion is None:
            raise RuntimeError("no generation has run yet: there is no champion to test")
        return [("champion", int(self.champion_index), self.champion), ("rl", self.rl, self.rl_policy)]

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {f"head_{i}": h for i, h in enumerate(self.heads)}
        if self.champion is not None:
            arrays["champion"], arrays["rl_policy"] = self.champion, self.rl_policy
        return ({"rng": self.rng.bit_generator.state, "generation": self.generation, "rl_frames": self.rl_frames,
                 "evo_times": self.evo_times, "champion_index": self.champion_index, "k": self.k}, arrays)

    def load_state(self, st: dict, arrays: dict[str, np.ndarray]) -> None:
        self.rng.bit_generator.state = st["rng"]
        self.generation, self.rl_frames, self.evo_times = int(st["generation"]), int(st["rl_frames"]), int(st["evo_times"])
        self.champion_index = st["champion_index"]
        self.heads = [np.asarray(arrays[f"head_{i}"], np.float32) for i in range(int(st["k"]))]
        self.champion = np.asarray(arrays["champion"], np.float32) if "champion" in arrays else None
        self.rl_policy = np.asarray(arrays["rl_policy"], np.float32) if "rl_policy" in arrays else None
