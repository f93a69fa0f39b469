"""What each method puts on a population member's worker: its learner and its own verbs.

The worker (:class:`terl_ray.loops.individual.Individual`) runs episodes, tests and TD3
updates for every method; :func:`make_learner` says which learner a run's workers hold,
and :class:`MethodWork` gathers each method's verbs (PDERL's operators, ERL-Re2's encoder,
heads and PeVFA, CEM-RL's shared-critic phase), each written in its method's package
(``algorithms/<method>/worker.py``) against :class:`~terl_ray.algorithms.interface.Worker`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from terl_ray.algorithms.cemrl.worker import CEMRLWork
from terl_ray.algorithms.config import actor_arch
from terl_ray.algorithms.erl_re2.worker import ERLRe2Work
from terl_ray.algorithms.pderl.worker import PDERLWork

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig
    from terl_ray.core.envs import EnvSpec


def make_learner(cfg: "RunConfig", spec: "EnvSpec", seed: int) -> Any:
    """The learner of one worker of ``cfg``'s run, its networks initialised from ``seed``:
    ERL-Re2's shared encoder, heads, critic and PeVFA; ERL's / PDERL's authors' actor with
    TD3's critic (``actor: authors``); otherwise TD3's."""
    if cfg.algo == "erl-re2":
        from terl_ray.algorithms.erl_re2.learner import ERLRe2Learner

        return ERLRe2Learner(spec.obs_dim, spec.act_dim, spec.act_low, spec.act_high, cfg.erl_re2, cfg.td3.device,
                             seed)
    if actor_arch(cfg) == "authors":
        from terl_ray.algorithms.erl.actor import AuthorsActorLearner

        return AuthorsActorLearner(spec.obs_dim, spec.act_dim, spec.act_low, spec.act_high, cfg.td3, seed)
    from terl_ray.core.td3 import TD3Learner

    return TD3Learner(spec.obs_dim, spec.act_dim, spec.act_low, spec.act_high, cfg.td3, seed)


class MethodWork(PDERLWork, ERLRe2Work, CEMRLWork):
    """Every method's own verbs of a worker (a method calls only its own, by name)."""


__all__ = ["MethodWork", "make_learner"]
