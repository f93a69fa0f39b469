"""The policy each method trains, as a policy file sees it: its actor's shape, and where a
run keeps it. Core writes and plays policy files (:mod:`terl_ray.core.policy`) without
knowing any method; this module says, per method, which architecture a run's actor has
(:func:`actor_shape`, :func:`run_policy_record`) and which runs keep their policy in another
format (:func:`load_policy`: RLlib's runs, in their RLlib checkpoint).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from terl_ray.algorithms.config import actor_arch
from terl_ray.algorithms.registry import runs_on
from terl_ray.core import policy as core_policy

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig
    from terl_ray.core.envs import EnvSpec
    from terl_ray.core.policy import Policy


def actor_shape(cfg: "RunConfig") -> dict[str, Any]:
    """The architecture fields of a policy record for ``cfg``'s method: ERL-Re2's shared
    encoder plus a linear head; ERL's / PDERL's authors' actor with ``actor: authors``;
    otherwise TD3's MLP of ``td3.hidden_sizes``."""
    if cfg.algo == "erl-re2":
        return {"hidden_sizes": cfg.erl_re2.encoder_sizes, "arch": "encoder_head",
                "layer_norm": cfg.erl_re2.layer_norm}
    if actor_arch(cfg) == "authors":
        from terl_ray.core.nets import AUTHORS_HIDDEN

        return {"hidden_sizes": AUTHORS_HIDDEN, "arch": "authors"}
    return {"hidden_sizes": cfg.td3.hidden_sizes}


def run_policy_record(cfg: "RunConfig", spec: "EnvSpec", flat: np.ndarray, **meta: Any) -> dict[str, Any]:
    """The policy record of a run's actor ``flat`` (``spec``: the run's environment): the
    architecture follows ``cfg.algo`` (:func:`actor_shape`)."""
    return core_policy.policy_record(flat, spec.env_id, spec.obs_dim, spec.act_dim, act_low=spec.act_low,
                                     act_high=spec.act_high, algo=cfg.algo, seed=int(cfg.seed), **actor_shape(cfg),
                                     **meta)


def load_policy(run_dir: str | Path, which: str = "final") -> "Policy":
    """:func:`terl_ray.core.policy.load_policy`, and for a run of RLlib's baselines (which
    writes no policy file) a one-line error saying where its policy is."""
    p = Path(run_dir)
    if p.is_dir() and not core_policy.policy_path(p, which).is_file():
        algo = core_policy.run_algo(p)
        if algo is not None and runs_on(algo, "rllib"):
            raise FileNotFoundError(
                f"{str(p)!r} is an RLlib {algo.upper()} run, which writes no {core_policy.POLICY_FILES[which]}: its "
                "policy is in its RLlib checkpoint (checkpoints/step_<t>/algorithm; "
                "ray.rllib.algorithms.Algorithm.from_checkpoint loads it)")
    return core_policy.load_policy(run_dir, which)


__all__ = ["actor_shape", "load_policy", "run_policy_record"]
