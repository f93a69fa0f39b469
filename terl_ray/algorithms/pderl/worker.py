"""PDERL's work on a population member's worker: the imitation targets chosen by the RL
agent's critic, and a slot of the epoch (distillation, proximal mutation) on the member's
own worker. Mixed into the worker (:class:`terl_ray.loops.individual.Individual`); the
generation loop calls these by name."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from terl_ray.algorithms.config import actor_arch
from terl_ray.algorithms.interface import Worker, busy


class PDERLWork:
    """PDERL's verbs of a worker."""

    @busy
    def pderl_targets(self: Worker, jobs: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[np.ndarray]:
        """PDERL's imitation targets on the RL agent, which holds the critic: for each
        (better parent, other parent, states), each state's normalised action of the parent
        whose action Q1 values higher (:func:`~terl_ray.algorithms.pderl.operators.choose_targets`)."""
        from terl_ray.algorithms.operators import run_actor_layout
        from terl_ray.algorithms.pderl.operators import choose_targets

        lrn = self.learner
        if lrn.critic is None:
            raise RuntimeError("this individual released its critic: only the RL agent chooses PDERL's targets")
        layout, arch = run_actor_layout(self.cfg, self.spec.obs_dim, self.spec.act_dim), actor_arch(self.cfg)
        low, high = np.asarray(self.spec.act_low, np.float32), np.asarray(self.spec.act_high, np.float32)
        scale, bias = (high - low) / 2, (high + low) / 2

        def q1_of(obs: np.ndarray, a: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                o = torch.as_tensor(np.asarray(obs, np.float32), device=lrn.device)
                act = torch.as_tensor(a * scale + bias, device=lrn.device)
                return lrn.critic.q1(o, act).cpu().numpy()

        out = []
        for x1, x2, states in jobs:
            for x in (x1, x2):
                self._check_finite("actor weights received", x)
            out.append(choose_targets(x1, x2, layout, states, q1_of, arch))
        return out

    @busy
    def pderl_offspring(self: Worker, job: dict, settings: dict) -> dict:
        """One slot of PDERL's epoch on this worker: the distillation (when ``job`` has
        ``targets``: ``x`` is the less fit parent, ``states`` the child's memory), then the
        proximal mutation (when it has ``mutation_states``), with numpy draws seeded by
        ``job["seed"]`` (:mod:`terl_ray.algorithms.pderl.operators`). Returns ``{"x": the
        new actor, "stats": what each operator did}``."""
        from terl_ray.algorithms.operators import run_actor_layout
        from terl_ray.algorithms.pderl.operators import distill, proximal_mutation

        layout, arch = run_actor_layout(self.cfg, self.spec.obs_dim, self.spec.act_dim), actor_arch(self.cfg)
        rng = np.random.default_rng(int(job["seed"]))
        x = np.asarray(job["x"], np.float32)
        self._check_finite("actor weights received", x)
        stats: dict[str, Any] = {}
        if "targets" in job:
            x, stats["distillation"] = distill(x, layout, job["states"], job["targets"], rng, settings["distil_epochs"],
                                               settings["distil_batch_size"], settings["distil_lr"], arch)
        if "mutation_states" in job:
            x, stats["mutation"] = proximal_mutation(x, layout, job["mutation_states"], settings["mutation_mag"], rng,
                                                     settings["sensitivity_floor"], arch)
        self._check_finite("actor weights", x)
        return {"x": x, "stats": stats}


__all__ = ["PDERLWork"]
