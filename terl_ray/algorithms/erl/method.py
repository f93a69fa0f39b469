"""ERL (Khadka & Tumer, NeurIPS 2018), TD3 variant: what happens in one generation.

A method decides; the generation loop (:mod:`terl_ray.loops.generations`) carries it out
through the population interface, in one process or on Ray. No Ray here.

The authors' ``run_erl.py`` ``Agent.train`` (``ShawK91/Evolutionary-Reinforcement-Learning``
at commit ``6019399f``), one generation:

1. every EA actor plays ``num_evals`` noise-free episodes; its fitness is their mean;
   every transition goes to the shared buffer;
2. ``SSNE.epoch`` (``core/mod_neuro_evo.py``) makes the next generation: elites copied
   unchanged, tournament selection (size 3), crossover filling the unselected slots,
   mutation of all but the new elites (:func:`~terl_ray.algorithms.operators.ssne_epoch`);
3. the RL agent plays one noisy episode into the buffer;
4. once the buffer holds more than the learning threshold, the RL agent makes one
   gradient update per environment step of the generation (``frac_frames_train = 1.0``),
   and when the episode count is a multiple of ``synch_period`` its actor replaces the
   EA actor that had the *worst fitness in step 1* (``worst_index``, taken before the
   epoch: the slot is overwritten whatever the epoch put there).

Roles in the population: individuals ``0 .. k-1`` are the EA actors' workers (their
critics are released at the start: an EA actor has none), individual ``k`` is the RL
agent (a full :class:`~terl_ray.core.td3.TD3Learner`). The EA actors' weights are this
method's state, not the workers': each evaluation sends its actor with the call, so a
restored worker evaluates the right weights. Steps 1 and 3 are independent, so the EA
episodes and the RL episode run at the same time (one batch of calls).

Differences from the authors' code (also in the README):

- the RL learner is our TD3 (256-256 ReLU, TERL's TD3 settings, Gaussian exploration
  noise ``erl.rl_sigma``) instead of their DDPG (128-128 tanh with layer norm, OU noise,
  lr 5e-5 / 5e-4, tau 0.001, batch 128); the EA actors have the RL actor's architecture,
  so the RL actor can be injected (``erl.actor: authors`` gives them all the authors'
  128-128 tanh actor with LayerNorm, :mod:`terl_ray.algorithms.erl.actor`, on TD3's critic);
- the learning threshold is ``td3.learning_starts`` (theirs: 5 x batch size = 640);
- the champion that is tested is the fittest actor of the last generation, by the
  project's protocol (every ``terl.test_every`` steps, ``terl.test_episodes`` episodes);
  they test it for 5 episodes every generation;
- weights are flat float32 vectors; the operators act on them through the actor's layout
  (:mod:`~terl_ray.algorithms.operators`), with numpy's generator for every draw.
"""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Event, Ops
from terl_ray.algorithms.config import RunConfig, erl_injection_period, erl_settings
from terl_ray.core.envs import EnvSpec
from terl_ray.core.errors import BudgetReached
from terl_ray.algorithms.operators import MutationParams, cut_champion, digest, ssne_epoch


class ERL:
    """ERL's generation as a plain-Python decision maker.

    Args:
        cfg: the run's config (``cfg.erl``, per-task values resolved by
            :func:`~terl_ray.algorithms.erl.config.erl_settings`).
        layout: shapes of the actor's tensors (``operators.actor_layout``).
    """

    name = "erl"

    def __init__(self, cfg: RunConfig, layout: list[tuple[int, ...]], spec: EnvSpec | None = None):
        self.cfg = cfg
        self.settings = erl_settings(cfg)
        s = self.settings
        self.k = int(s["pop_size"])
        self.rl = self.k  # individual index of the RL agent
        self.layout = layout
        self.mutation = MutationParams(strength=s["mut_strength"], fraction=s["mut_fraction"],
                                       super_strength=s["super_mut_strength"], super_prob=s["super_mut_prob"],
                                       reset_prob=s["reset_prob"], clamp=s["weight_clamp"])
        self.rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x45_52_4C]))
        self.pop: list[np.ndarray] = []  # the EA actors (float32 flat vectors)
        self.champion: np.ndarray | None = None
        self.champion_index: int | None = None
        self.num_games = 0  # run_erl.py Agent.num_games: every episode stored, EA and RL
        self.generation = 0

    @staticmethod
    def num_individuals(cfg: RunConfig) -> int:
        """k EA workers plus the RL agent."""
        return int(cfg.erl.pop_size) + 1

    # ------------------------------------------------------------------ the generation

    def start(self, ops: Ops) -> list[Event]:
        """The initial EA actors are the workers' own seeded initial actors (the authors
        build ``pop_size`` fresh ``Actor``s); workers then drop their critics."""
        self.pop = [np.asarray(x, np.float32).copy() for x in ops.get_actors(range(self.k))]
        ops.call_all(range(self.k), "release_critic")
        s = self.settings
        return [{"kind": "algorithm", "algo": self.name, "settings": dict(s),
                 "ea_individuals": list(range(self.k)), "rl_individual": self.rl,
                 "learning_starts": int(self.cfg.td3.learning_starts),
                 # generations between injections (config.erl_injection_period), once it trains
                 "injection_period": erl_injection_period(self.k, s["num_evals"], s["synch_period"])}]

    def run_generation(self, ops: Ops) -> Event:
        """One generation of ``run_erl.py`` ``Agent.train`` (module docstring). Returns its
        ``generation`` record."""
        s = self.settings
        t0 = ops.t
        before = [digest(x) for x in self.pop]
        jobs = [ops.rollout(i, s["num_evals"], 0.0, self.pop[i]) for i in range(self.k)]
        jobs.append(ops.rollout(self.rl, 1, s["rl_sigma"], None))
        try:
            res = ops.rollouts(jobs)
        except BudgetReached as stop:
            return self._cut(stop, t0, before, ops.t)
        ea, rl = res[: self.k], res[self.k]
        fitness = [float(r["fitness"]) for r in ea]
        self.num_games += self.k * s["num_evals"] + 1
        worst = fitness.index(min(fitness))  # run_erl.py: all_fitness.index(min(all_fitness))
        champ = fitness.index(max(fitness))
        self.champion, self.champion_index = self.pop[champ].copy(), champ
        new_pop, epoch = ssne_epoch(self.pop, fitness, self.layout, self.rng, s["elite_fraction"],
                                    s["tournament_size"], s["crossover_prob"], s["mutation_prob"], self.mutation)
        after_epoch = [digest(x) for x in new_pop]
        gen_frames = ops.t - t0
        updates, injected, rl_digest = 0, None, None
        trained = ops.buffer_size() > int(self.cfg.td3.learning_starts)
        if trained:
            updates = int(ops.train(self.rl, gen_frames))
            if self.num_games % s["synch_period"] == 0:  # Agent.rl_to_evo(rl_agent.actor, pop[worst_index])
                new_pop[worst] = np.asarray(ops.get_actor(self.rl), np.float32).copy()
                injected = worst
                rl_digest = digest(new_pop[worst])
        self.pop = new_pop
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
            "fitness": fitness, "member_steps": [int(r["steps"]) for r in ea],
            "member_returns": [r["returns"] for r in ea], "num_evals": s["num_evals"],
            "rl": {"individual": self.rl, "fitness": float(rl["fitness"]), "steps": int(rl["steps"])},
            "num_games": self.num_games, "champion": champ, "worst": worst,
            "rank": epoch.rank, "elites": epoch.elites, "draws": epoch.draws, "selected": epoch.selected,
            "unselected": epoch.unselected, "new_elites": epoch.new_elites, "clones": epoch.clones,
            "crossovers": epoch.crossovers, "mutated": epoch.mutated, "mutations": epoch.mutations,
            "op": epoch.op, "parents": epoch.parents,
            "trained": trained, "updates": updates, "injected": injected, "rl_digest": rl_digest,
            "digests_before": before, "digests_epoch": after_epoch, "digests_after": [digest(x) for x in self.pop],
        }
        self.generation += 1
        return rec

    def _cut(self, stop: BudgetReached, t0: int, before: list[str], t: int) -> Event:
        """The generation the budget stopped during its evaluation: the episodes played
        are recorded, the champion is :func:`~terl_ray.algorithms.operators.cut_champion`'s,
        and nothing else runs (no epoch, training or injection)."""
        ea, rl = stop.results[: self.k], stop.results[self.k]
        fitness = [float(r["fitness"]) if r is not None and r["complete"] else None for r in ea]
        partial = [float(r["fitness"]) if r is not None else None for r in ea]
        champ, source = cut_champion(fitness, partial, self.champion_index)
        if source != "previous":
            self.champion, self.champion_index = self.pop[champ].copy(), champ
        self.num_games += sum(int(r["episodes"]) for r in stop.results if r is not None)
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": t,
            "cut_by_budget": True, "episodes_skipped": stop.skipped, "fitness": fitness,
            "member_steps": [int(r["steps"]) if r is not None else 0 for r in ea],
            "member_returns": [r["returns"] if r is not None else [] for r in ea], "num_evals": self.settings["num_evals"],
            "rl": None if rl is None else {"individual": self.rl, "fitness": float(rl["fitness"]),
                                           "steps": int(rl["steps"])},
            "num_games": self.num_games, "champion": int(self.champion_index), "champion_from": source,
            "digests_before": before,
        }
        self.generation += 1
        return rec

    def also_tested(self) -> list[tuple[str, int]]:
        """Tested at every test beside the champion, not reported as the method's score:
        the RL agent's own actor (the test record's ``rl_return``)."""
        return [("rl", self.rl)]

    def deployed(self) -> list[tuple[str, int, np.ndarray]]:
        """What the tests run: the fittest EA actor of the last generation (its weights
        as they were evaluated); after a generation cut by the budget, the champion
        :func:`~terl_ray.algorithms.operators.cut_champion` says."""
        if self.champion is None:
            raise RuntimeError("no generation has run yet: there is no champion to test")
        return [("champion", int(self.champion_index), self.champion)]

    # ------------------------------------------------------------------ checkpoints

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {f"pop_{i}": x for i, x in enumerate(self.pop)}
        if self.champion is not None:
            arrays["champion"] = self.champion
        return ({"rng": self.rng.bit_generator.state, "num_games": self.num_games, "generation": self.generation,
                 "champion_index": self.champion_index, "k": self.k}, arrays)

    def load_state(self, st: dict, arrays: dict[str, np.ndarray]) -> None:
        self.rng.bit_generator.state = st["rng"]
        self.num_games, self.generation = int(st["num_games"]), int(st["generation"])
        self.champion_index = st["champion_index"]
        self.pop = [np.asarray(arrays[f"pop_{i}"], np.float32) for i in range(int(st["k"]))]
        self.champion = np.asarray(arrays["champion"], np.float32) if "champion" in arrays else None
