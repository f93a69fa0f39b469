"""CEM-RL (Pourchot & Sigaud, ICLR 2019) with TD3: what happens in one generation.

A method decides; the generation loop (:mod:`terl_ray.loops.generations`) carries it out
through the population interface, in one process or on Ray. No Ray here.

The authors' ``es_grad.py`` main loop (``apourchot/CEM-RL``, run with ``--use_td3``), one
generation:

1. sample ``pop_size`` actors from the separable Gaussian (``sepCEM.ask``): mean ``mu``
   (initially the first actor's weights), diagonal variance ``cov`` (initially
   ``sigma_init``), antithetic pairs for an even population, the previous best as the last
   sample with elitism (:func:`~terl_ray.algorithms.operators.sepcem_sample`);
2. once the run has taken more than the learning threshold of steps, the first ``n_grad``
   samples are trained against the one shared TD3 critic: per member, ``actor_steps //
   n_grad`` critic steps then ``actor_steps`` actor steps from a fresh Adam, where
   ``actor_steps`` is the previous generation's environment steps
   (:mod:`~terl_ray.algorithms.cemrl.learner`); the trained weights replace the samples;
3. every member plays ``n_episodes`` noise-free episodes into the shared buffer; its
   fitness is their mean return;
4. ``sepCEM.tell`` refits ``mu`` and ``cov`` on the ``parents`` best members with log-rank
   weights, plus the decaying noise ``damp`` (:func:`~terl_ray.algorithms.operators.sepcem_refit`).

The deployed actor (tested) is the mean ``mu``, as the paper reports.

Where the shared critic lives: on individual 0, the *critic holder*, whose
:class:`~terl_ray.core.td3.TD3Learner` keeps its twin critic, critic target and critic Adam for
the whole run; the other individuals release theirs at the start. Step 2 is sequential in
the authors' code (each member's critic steps use that member as the target policy and
change the critic the next member trains against), so it is one remote call on the
holder, ``train_shared_critic(members, critic_steps, actor_steps)``, with the members'
flat weights going in and coming back in that call and the batches fetched from the
buffer in chunks of ``td3.sample_chunk``; nothing per step crosses Ray. A separate learner
process would idle during step 3 and cost a process; one critic per member would not be
CEM-RL. Step 3 runs on all individuals at once, each member's weights sent with its call.

Differences from the authors' code (also in the README):

- the TD3 learner is ours, with TERL's TD3 settings (256-256 ReLU actor and critics, lr
  3e-4, batch 256, target noise scaled by max_action) instead of theirs (400-300, tanh
  actor and leaky-ReLU critic, lr 1e-3, batch 100); set ``td3.*`` to get theirs;
- the learning threshold is ``td3.learning_starts`` (theirs: ``--start_steps 10000``, the
  same as our default); ``--n_noisy`` (noisy evaluations, 0 by default) is not offered;
- the mean actor is tested by the project's protocol (``terl.test_every``,
  ``terl.test_episodes``) instead of every ``--period`` 5,000 steps for ``--n_eval`` 10
  episodes;
- the ranking is a stable sort (ties keep index order); mu and cov are float64 as theirs,
  the actors float32 as their torch actor.
"""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Event, Ops
from terl_ray.algorithms.config import RunConfig, cemrl_settings
from terl_ray.core.envs import EnvSpec
from terl_ray.core.errors import BudgetReached
from terl_ray.algorithms.cemrl.operators import cem_weights, sepcem_initial_elite, sepcem_refit, sepcem_sample
from terl_ray.algorithms.operators import digest


#: The individual holding the shared critic.
CRITIC_HOLDER = 0


class CEMRL:
    """CEM-RL's generation as a plain-Python decision maker.

    Args:
        cfg: the run's config (``cfg.cemrl``, resolved by :func:`~terl_ray.algorithms.cemrl.config.cemrl_settings`).
        layout: shapes of the actor's tensors (unused by CEM, which treats the actor as one
            vector; kept for a uniform constructor).
    """

    name = "cemrl"

    def __init__(self, cfg: RunConfig, layout: list[tuple[int, ...]], spec: EnvSpec | None = None):
        self.cfg = cfg
        self.settings = cemrl_settings(cfg)
        s = self.settings
        self.n = int(s["pop_size"])
        self.weights = cem_weights(int(s["parents"]))
        self.rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x43_45_4D]))
        self.mu: np.ndarray | None = None
        self.cov: np.ndarray | None = None
        self.damp = float(s["damp"])
        self.elite: np.ndarray | None = None
        self.actor_steps = 0  # es_grad.py: environment steps of the previous generation
        self.generation = 0

    @staticmethod
    def num_individuals(cfg: RunConfig) -> int:
        """One worker per member; worker 0 also holds the shared critic."""
        return int(cfg.cemrl.pop_size)

    # ------------------------------------------------------------------ the generation

    def start(self, ops: Ops) -> list[Event]:
        """``sepCEM(mu_init=actor.get_params(), sigma_init)``: mu is the critic holder's
        seeded initial actor, cov = sigma_init everywhere; the other workers drop their
        critics."""
        s = self.settings
        self.mu = np.asarray(ops.get_actor(CRITIC_HOLDER), np.float64).copy()
        self.cov = float(s["sigma_init"]) * np.ones_like(self.mu)
        if s["elitism"]:
            self.elite = sepcem_initial_elite(self.mu.size, float(s["sigma_init"]), self.rng)
        others = [i for i in range(self.n) if i != CRITIC_HOLDER]
        if others:
            ops.call_all(others, "release_critic")
        return [{"kind": "algorithm", "algo": self.name, "settings": dict(self.settings),
                 "critic_holder": CRITIC_HOLDER, "weights": [float(w) for w in self.weights],
                 "num_params": int(self.mu.size), "learning_starts": int(self.cfg.td3.learning_starts)}]

    def run_generation(self, ops: Ops) -> Event:
        """One generation of ``es_grad.py`` (module docstring). Returns its record."""
        s = self.settings
        t0 = ops.t
        x = sepcem_sample(self.mu, self.cov, self.n, self.rng, bool(s["antithetic"]),
                          self.elite if s["elitism"] else None)
        half = self.n // 2
        pairs = half if (s["antithetic"] and not self.n % 2) else 0
        if s["elitism"]:
            pairs = max(0, pairs - 1)  # the last sample (partner of sample half - 1) is the elite
        anti_dev = float(np.max(np.abs(x[:pairs] + x[half:half + pairs] - 2 * self.mu))) if pairs else None
        sampled = [digest(v.astype(np.float32)) for v in x]
        trained: list[int] = []
        critic_steps = 0
        n_grad = int(s["n_grad"])
        if t0 > int(self.cfg.td3.learning_starts) and n_grad:  # es_grad.py: if total_steps > start_steps
            critic_steps = self.actor_steps // n_grad
            out = ops.call(CRITIC_HOLDER, "train_shared_critic", [x[i].astype(np.float32) for i in range(n_grad)],
                           critic_steps, self.actor_steps)
            for i, v in enumerate(out):
                x[i] = np.asarray(v, np.float64)
            trained = list(range(n_grad))
        actor_steps_used = self.actor_steps if trained else 0
        members = [v.astype(np.float32) for v in x]
        try:
            res = ops.rollouts([ops.rollout(i, int(s["n_episodes"]), 0.0, members[i]) for i in range(self.n)])
        except BudgetReached as stop:
            # The budget stopped the evaluation: mu and cov are not refit on a partial
            # population (sepCEM.tell ranks all of it), so mu stays what it was.
            part = stop.results
            rec = {
                "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
                "cut_by_budget": True, "episodes_skipped": stop.skipped,
                "fitness": [float(r["fitness"]) if r is not None and r["complete"] else None for r in part],
                "member_steps": [int(r["steps"]) if r is not None else 0 for r in part],
                "member_returns": [r["returns"] if r is not None else [] for r in part],
                "n_episodes": int(s["n_episodes"]), "trained": trained, "critic_steps_each": critic_steps,
                "actor_steps_each": actor_steps_used, "sampled_digests": sampled,
                "member_digests": [digest(v) for v in members], "mu_digest": digest(self.mu.astype(np.float32)),
            }
            self.generation += 1
            return rec
        fitness = [float(r["fitness"]) for r in res]
        old_mu = self.mu
        fit = sepcem_refit(x, fitness, self.mu, self.damp, float(s["damp_limit"]), float(s["damp_tau"]),
                           int(s["parents"]))
        self.mu, self.cov, self.damp = fit.mu, fit.cov, fit.damp
        self.elite = x[fit.order[0]].copy()
        self.actor_steps = ops.t - t0
        rec = {
            "kind": "generation", "algo": self.name, "generation": self.generation, "t_start": t0, "t": ops.t,
            "fitness": fitness, "member_steps": [int(r["steps"]) for r in res],
            "member_returns": [r["returns"] for r in res], "n_episodes": int(s["n_episodes"]),
            "trained": trained, "critic_steps_each": critic_steps, "actor_steps_each": actor_steps_used,
            "order": fit.order, "parents": fit.parents, "elite": fit.order[0],
            "antithetic_max_dev": anti_dev, "sampled_digests": sampled,
            "member_digests": [digest(v) for v in members],
            "damp": self.damp, "mu_norm": float(np.linalg.norm(self.mu)),
            "mu_step": float(np.linalg.norm(self.mu - old_mu)),
            "cov_mean": float(self.cov.mean()), "cov_min": float(self.cov.min()), "cov_max": float(self.cov.max()),
            "mu_digest": digest(self.mu.astype(np.float32)),
        }
        self.generation += 1
        return rec

    def deployed(self) -> list[tuple[str, int, np.ndarray]]:
        """What the tests run: the mean actor mu (individual -1: no member); after a
        generation cut by the budget, mu as the last complete generation refit it."""
        return [("mu", -1, self.mu.astype(np.float32))]

    # ------------------------------------------------------------------ checkpoints

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {"mu": self.mu, "cov": self.cov}
        if self.elite is not None:
            arrays["elite"] = self.elite
        return ({"rng": self.rng.bit_generator.state, "damp": self.damp, "actor_steps": self.actor_steps,
                 "generation": self.generation}, arrays)

    def load_state(self, st: dict, arrays: dict[str, np.ndarray]) -> None:
        self.rng.bit_generator.state = st["rng"]
        self.damp, self.actor_steps, self.generation = float(st["damp"]), int(st["actor_steps"]), int(st["generation"])
        self.mu, self.cov = np.asarray(arrays["mu"], np.float64), np.asarray(arrays["cov"], np.float64)
        self.elite = np.asarray(arrays["elite"], np.float64) if "elite" in arrays else None
