"""Experiment grids (``tune_configs/*.yaml``): parsing and validation, no Ray.

A grid file is::

    name: paper_mujoco              # the experiment folder's name
    description: ...                # free text
    base:                           # RunConfig fields shared by every trial
      total_steps: 1000000
    grid:                           # dotted RunConfig fields -> lists; trials = product
      env: [HalfCheetah-v5, Hopper-v5]
      seed: [0, 1, 2, 3, 4]
    smoke:                          # optional: what --smoke changes (default: SMOKE)
      total_steps: 3000
    tune:                           # optional: how Tune runs the grid
      max_concurrent_trials: null
      cpus_per_individual: 1.0

Every trial's config is built and validated before any trial starts, so an unknown field
or a bad value anywhere in the grid fails at once, naming the trial and the field.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from terl_ray.core.config import ConfigError, RunConfig, load_yaml, merge, run_config, to_dict

TOP_KEYS = {"name", "description", "base", "grid", "smoke", "tune"}
TUNE_KEYS = {"max_concurrent_trials", "cpus_per_individual", "cpus_driver", "storage_path", "num_to_keep"}

#: What ``--smoke`` does to any grid: a short budget, small nets, checkpoints and tests
#: often enough to exercise every path.
SMOKE: dict[str, Any] = {
    "total_steps": 2_000,
    "checkpoint_every": 500,
    "td3.learning_starts": 300,
    "td3.hidden_sizes": [32, 32],
    "td3.batch_size": 32,
    "td3.buffer_capacity": 100_000,
    "terl.test_every": 500,
    "terl.test_episodes": 2,
}


@dataclass
class Experiment:
    """A parsed, validated grid: one RunConfig per trial."""

    name: str
    description: str
    trials: list[RunConfig]
    tune: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def trial_names(self) -> list[str]:
        return [trial_name(c) for c in self.trials]


def trial_name(cfg: RunConfig) -> str:
    variant = "" if cfg.algo != "terl" or cfg.terl.ratio == 0.25 else f"-r{cfg.terl.ratio:g}"
    return f"{cfg.algo}{variant}-{cfg.env}-s{cfg.seed}"


def _set_dotted(d: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = d
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{key}: {p} is not a section of the config")
    node[parts[-1]] = value


def load_experiment(path: str | Path, smoke: bool = False) -> Experiment:
    """Parse a grid file and validate every trial; raise ConfigError on any problem."""
    path = Path(path)
    data = load_yaml(path)
    where = f"{path.name}"
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}: a grid file has {', '.join(sorted(TOP_KEYS))}")
    base = data.get("base") or {}
    grid = data.get("grid") or {}
    tune_opts = data.get("tune") or {}
    if not isinstance(base, dict) or not isinstance(grid, dict) or not isinstance(tune_opts, dict):
        raise ConfigError(f"{where}: base, grid and tune must be mappings")
    bad = sorted(set(tune_opts) - TUNE_KEYS)
    if bad:
        raise ConfigError(f"{where}: unknown tune option {bad[0]!r}: valid are {', '.join(sorted(TUNE_KEYS))}")
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"{where}: grid.{k} must be a non-empty list of values")
    smoke_over = data.get("smoke") if data.get("smoke") is not None else SMOKE
    if not isinstance(smoke_over, dict):
        raise ConfigError(f"{where}: smoke must be a mapping of dotted fields to values")
    keys = list(grid)
    trials = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        d = merge({}, base)
        for k, v in zip(keys, combo):
            _set_dotted(d, k, v)
        if smoke:
            for k, v in {**SMOKE, **smoke_over}.items():
                _set_dotted(d, k, v)
        label = ", ".join(f"{k}={v}" for k, v in zip(keys, combo)) or "the base config"
        try:
            cfg = run_config(d)
        except ConfigError as exc:
            raise ConfigError(f"{where}: trial with {label}: {exc}") from None
        if cfg.algo == "td3":
            cfg = run_config(to_dict(cfg), **{"terl.pop_size": 1, "terl.ratio": 1.0})
        trials.append(cfg)
    names = [trial_name(c) for c in trials]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(f"{where}: trials {sorted(dup)[0]!r} appear twice: give them a different seed or field")
    name = str(data.get("name") or path.stem) + ("-smoke" if smoke else "")
    return Experiment(name=name, description=str(data.get("description", "")), trials=trials,
                      tune=dict(tune_opts), source=str(path))
