"""A run's whole config, :class:`RunConfig`: the run's own fields (task, budget, seed,
method, checkpoints) and one section per concern, each validated before any work starts.

The shared sections (``td3``, ``resources``) and the machinery (YAML, ``--set``, field help,
:class:`~terl_ray.core.config.ConfigError`) are core's, :mod:`terl_ray.core.config`; each
method's section is in its package: ``terl`` and ``pso`` in :mod:`terl_ray.algorithms.terl.config`,
``erl`` in :mod:`terl_ray.algorithms.erl.config`, ``cemrl``, ``pderl``, ``erl_re2`` likewise,
``rllib`` in :mod:`terl_ray.algorithms.rllib.config`. The CLI, the Tune YAML files and the
checkpoints read and write :class:`RunConfig`. Every name of those modules is also
importable from here.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from terl_ray.algorithms import registry
from terl_ray.algorithms.cemrl.config import CEMRLConfig, cemrl_settings, validate_cemrl
from terl_ray.algorithms.erl.config import (ERL_ACTORS, ERL_OTHER_TASKS, ERL_TASK_DEFAULTS, ERLConfig,
                                            erl_injection_period, erl_settings, validate_actor, validate_erl)
from terl_ray.algorithms.erl_re2.config import (ERL_RE2_SYNCH_EVERY_GENERATION, ERLRe2Config, erl_re2_settings,
                                                validate_erl_re2)
from terl_ray.algorithms.pderl.config import (PDERL_OTHER_TASKS, PDERL_TASK_DEFAULTS, PDERLConfig, pderl_settings,
                                              validate_pderl)
from terl_ray.algorithms.rllib.config import SAC_REPLAYS, RLlibConfig, validate_rllib
from terl_ray.algorithms.terl.config import COPY_RULES, PSOConfig, TERLConfig, validate_terl
from terl_ray.core.config import (TD3_PRECISIONS, ConfigError, ResourceConfig, TD3Config, fail, field_help,
                                  from_dict, load_yaml, merge, parse_set, replace, set_dotted, task_name, to_dict,
                                  validate_resources, validate_td3)

SCHEDULES = ("sequential", "parallel")
#: Every ``--algo`` name, in the registry's order (:mod:`terl_ray.algorithms.registry`).
ALGOS = tuple(registry.names())
#: Population methods run by the generation loop (terl_ray.loops.generations).
GENERATION_ALGOS = tuple(registry.names(loop="generations"))
#: RLlib's baselines (terl_ray.baselines.rllib), run through Ray Tune only.
RLLIB_ALGOS = tuple(registry.names(loop="rllib"))


def section_of(algo: str) -> str:
    """The config section of a population method: 'erl-re2' -> 'erl_re2'."""
    return algo.replace("-", "_")


@dataclass(frozen=True)
class RunConfig:
    """One run: the task, the budget, the method and every section of settings."""

    env: str = "Pendulum-v1"
    """Gymnasium environment id with a continuous (Box) action space."""
    total_steps: int = 1_000_000
    """Total environment steps m of all individuals together."""
    seed: int = 0
    """Master seed; every other seed is derived from it."""
    algo: str = "terl"
    """Algorithm: 'terl' (population), 'td3' (single-agent baseline on the same learner),
    the evolutionary baselines 'erl' (ERL, TD3 variant), 'cemrl' (CEM-RL), 'pderl' (PDERL,
    TD3 variant) and 'erl-re2' (ERL-Re2), or the
    RLlib baselines 'ppo' and 'sac'."""
    schedule: str = "parallel"
    """'sequential' (Algorithm 1 one evaluation at a time) or 'parallel'."""
    checkpoint_every: int = 50_000
    """Total environment steps between checkpoints (0 = only at the end)."""
    keep_checkpoints: int = 2
    """Number of most recent checkpoints kept on disk."""
    td3: TD3Config = field(default_factory=TD3Config)
    """TD3 learner settings."""
    pso: PSOConfig = field(default_factory=PSOConfig)
    """PSO settings."""
    terl: TERLConfig = field(default_factory=TERLConfig)
    """Population and controller settings."""
    resources: ResourceConfig = field(default_factory=ResourceConfig)
    """Ray resources."""
    rllib: RLlibConfig = field(default_factory=RLlibConfig)
    """RLlib baseline settings (algo 'ppo' / 'sac' only)."""
    erl: ERLConfig = field(default_factory=ERLConfig)
    """ERL settings (algo 'erl' only)."""
    cemrl: CEMRLConfig = field(default_factory=CEMRLConfig)
    """CEM-RL settings (algo 'cemrl' only)."""
    pderl: PDERLConfig = field(default_factory=PDERLConfig)
    """PDERL settings (algo 'pderl' only)."""
    erl_re2: ERLRe2Config = field(default_factory=ERLRe2Config)
    """ERL-Re2 settings (algo 'erl-re2' only)."""

    @property
    def population_size(self) -> int:
        """The population of this run's method: its section's ``pop_size`` for a generation
        method, else ``terl.pop_size`` (TERL's n; 1 for td3)."""
        if self.algo in GENERATION_ALGOS:
            return int(getattr(self, section_of(self.algo)).pop_size)
        return int(self.terl.pop_size)

    @property
    def exploration_ratio(self) -> float:
        """``terl.ratio`` (what a run summary records, whichever the method)."""
        return self.terl.ratio


def actor_arch(cfg: "RunConfig") -> str:
    """The actor architecture of a run: 'authors' for ERL / PDERL with ``actor: authors``,
    else 'td3' (every other method's actor is TD3's, ERL-Re2's its own)."""
    if cfg.algo in ("erl", "pderl"):
        return getattr(cfg, cfg.algo).actor
    return "td3"


def validate(cfg: RunConfig) -> RunConfig:
    """Check every field; raise :class:`ConfigError` naming the field and the fix.

    Returns the config unchanged so calls can be chained.
    """
    t, p, g, r = cfg.td3, cfg.pso, cfg.terl, cfg.resources
    if not isinstance(cfg.env, str) or not cfg.env:
        fail("env", cfg.env, "give a gymnasium id such as 'Hopper-v5'")
    if cfg.total_steps < 1:
        fail("total_steps", cfg.total_steps, "use a positive number of environment steps")
    if cfg.seed < 0:
        fail("seed", cfg.seed, "use a non-negative integer")
    if cfg.algo not in ALGOS:
        fail("algo", cfg.algo, f"choose one of {', '.join(ALGOS)}")
    if cfg.schedule not in SCHEDULES:
        fail("schedule", cfg.schedule, f"choose one of {', '.join(SCHEDULES)}")
    if cfg.checkpoint_every < 0:
        fail("checkpoint_every", cfg.checkpoint_every, "use 0 (end only) or a positive step count")
    if cfg.keep_checkpoints < 1:
        fail("keep_checkpoints", cfg.keep_checkpoints, "keep at least 1 checkpoint")
    validate_td3(t)
    validate_terl(p, g)
    validate_resources(r, t)
    validate_rllib(cfg.rllib)
    validate_erl(cfg.erl)
    validate_cemrl(cfg.cemrl)
    validate_pderl(cfg.pderl)
    validate_erl_re2(cfg.erl_re2)
    if cfg.algo == "erl-re2" and t.random_steps:
        fail("td3.random_steps", t.random_steps, "use 0 with algo 'erl-re2': its RL agent takes uniform random "
              "actions for its first td3.learning_starts steps itself (the authors' init_steps)")
    if actor_arch(cfg) == "authors" and t.precision == "bf16":
        fail("td3.precision", t.precision, f"{cfg.algo}.actor 'authors' trains in float32 only (its update has no "
             "bf16 path): set td3.precision: float32 ('auto' is float32 for it)")
    if actor_arch(cfg) == "authors" and t.cuda_graphs:
        fail("td3.cuda_graphs", t.cuda_graphs, f"{cfg.algo}.actor 'authors' runs eagerly: set td3.cuda_graphs: false")
    if cfg.algo in GENERATION_ALGOS and t.random_steps:
        fail("td3.random_steps", t.random_steps, f"use 0 with algo {cfg.algo!r} (its authors take no random steps)")
    return cfg


def run_config(data: dict[str, Any] | None = None, **overrides: Any) -> RunConfig:
    """A validated :class:`RunConfig` from a dict (e.g. YAML) plus dotted overrides.

    ``run_config({"env": "Hopper-v5"}, **{"terl.pop_size": 3})``.
    """
    merged = copy.deepcopy(dict(data or {}))  # never write into the caller's nested dicts
    for key, value in overrides.items():
        set_dotted(merged, key, value)
    return validate(from_dict(RunConfig, merged))



__all__ = [
    "ALGOS", "CEMRLConfig", "COPY_RULES", "ConfigError", "ERLConfig", "ERLRe2Config", "ERL_ACTORS",
    "ERL_OTHER_TASKS", "ERL_RE2_SYNCH_EVERY_GENERATION", "ERL_TASK_DEFAULTS", "GENERATION_ALGOS", "PDERLConfig",
    "PDERL_OTHER_TASKS", "PDERL_TASK_DEFAULTS", "PSOConfig", "RLLIB_ALGOS", "RLlibConfig", "ResourceConfig",
    "RunConfig", "SAC_REPLAYS", "SCHEDULES", "TD3Config", "TD3_PRECISIONS", "TERLConfig", "actor_arch",
    "cemrl_settings", "erl_injection_period", "erl_re2_settings", "erl_settings", "fail", "field_help",
    "from_dict", "load_yaml", "merge", "parse_set", "pderl_settings", "replace", "run_config", "section_of",
    "task_name", "to_dict", "validate", "validate_actor",
]
