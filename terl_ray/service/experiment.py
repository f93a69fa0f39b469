"""Experiment grids (``tune_configs/*.yaml``): parsing and validation, no Ray.

A grid file is::

    name: paper_mujoco              # the experiment folder's name
    description: ...                # free text
    base:                           # RunConfig fields shared by every trial
      total_steps: 1000000
    grid:                           # dotted RunConfig fields -> lists; trials = product
      env: [HalfCheetah-v5, Hopper-v5]
      seed: [0, 1, 2, 3, 4]
    variants:                       # optional: named sets of dotted fields over base;
      exploration-only: {terl.ratio: 1.0}      # trials = grid product x variants
      own-best: {terl.copy_rule: own_best}
    smoke:                          # optional: what --smoke changes (default: SMOKE)
      total_steps: 3000
    tune:                           # optional: how Tune runs the grid
      max_concurrent_trials: null
      cpus_per_individual: 1.0

Every trial's config is built and validated before any trial starts, so an unknown field
or a bad value anywhere in the grid fails at once, naming the trial and the field.

``variants`` serve grids that are not a product (the paper's ablations change one field
each: ratio 1.0, ratio 0.0, the copy rule). A variant's fields are set after ``base`` and
before ``grid`` (a field may not be in both); trials are ordered as the grid's product
with the variants varying fastest, so a partly run grid has every variant of its first
combinations. A variant's name is what :func:`terl_ray.service.tune.export_results` calls the
trial's result folder (``<variant>-s<seed>``). Without ``variants`` that name is the
results table's variant label (:func:`terl_ray.analysis.results.variant_name`: ``terl``,
``td3``, ``exploration-only``, ...), as in the studies' ``results/<study>/<env>/<name>-s<seed>``.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from terl_ray.algorithms.config import RunConfig, run_config
from terl_ray.core.config import ConfigError, load_yaml, set_dotted, to_dict

TOP_KEYS = {"name", "description", "base", "grid", "variants", "smoke", "tune"}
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
    variants: list[str | None] = field(default_factory=list)
    """Per trial (same order as ``trials``): the name of its entry in the file's
    ``variants``, or None for a grid without them."""

    def trial_names(self) -> list[str]:
        return [trial_name(c) for c in self.trials]

    def result_names(self) -> list[str]:
        """Per trial: ``<variant>-s<seed>``, its folder under ``<results>/<env>/``."""
        return [result_name(c, v) for c, v in zip(self.trials, self.variants or [None] * len(self.trials))]


def trial_name(cfg: RunConfig) -> str:
    """The trial's (and its Tune folder's) name: algo, the ratio and copy rule where they
    are not the defaults, env, seed."""
    variant = ""
    if cfg.algo == "terl":
        variant = "" if cfg.terl.ratio == 0.25 else f"-r{cfg.terl.ratio:g}"
        variant += "" if cfg.terl.copy_rule == "population_best" else "-own"
    return f"{cfg.algo}{variant}-{cfg.env}-s{cfg.seed}"


def result_name(cfg: RunConfig, variant: str | None = None) -> str:
    """``<variant>-s<seed>``: the grid's variant name, else the results' variant label."""
    from terl_ray.analysis.results import variant_name

    if variant is None:
        variant = variant_name(cfg.algo, cfg.terl.ratio if cfg.algo == "terl" else None,
                               cfg.terl.copy_rule if cfg.algo == "terl" else None)
    return f"{variant}-s{cfg.seed}"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _whole(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


#: Per ``tune:`` option: whether a value is allowed, and what is (the error's fix).
TUNE_CHECKS = {
    "max_concurrent_trials": (lambda v: v is None or (_whole(v) and v >= 1),
                              "use a positive whole number of trials, or null for as many as the cluster holds"),
    "num_to_keep": (lambda v: _whole(v) and v >= 1, "use a whole number of Tune checkpoints >= 1 (default 2)"),
    "cpus_per_individual": (lambda v: _number(v) and v > 0, "use a positive CPU count such as 1.0 or 0.18"),
    "cpus_driver": (lambda v: _number(v) and v >= 0, "use a non-negative CPU count such as 0.1"),
    "storage_path": (lambda v: v is None or (isinstance(v, str) and v.strip() != ""),
                     "give a folder path such as runs/tune (or leave it out: --storage, else runs/tune)"),
}


def check_folder_name(where: str, what: str, name: Any) -> None:
    """``name`` is one plain folder name (no '/', no spaces around, not ``.`` or ``..``):
    it cannot put a folder outside its parent. A whole number reads as its digits
    (``name: 2024``). Raises ConfigError."""
    text = str(name) if _whole(name) else name
    if (not isinstance(text, str) or not text or "/" in text or (os.altsep and os.altsep in text)
            or text.strip() != text or text in (".", "..") or "\0" in text):
        raise ConfigError(f"{where}: {what} {name!r} must be a plain folder name (no '/', not '.' or '..', "
                          "no spaces around): it names the folder the results go to")


def _nest_dotted(where: str, base: dict) -> dict:
    """``base`` with its dotted keys (``td3.batch_size: 64``, as in ``--set`` and in variants)
    written into their sections; a field given both ways is refused."""
    nested = {k: copy.deepcopy(v) for k, v in base.items() if not (isinstance(k, str) and "." in k)}
    for key, value in base.items():
        if not (isinstance(key, str) and "." in key):
            continue
        node: Any = nested
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                break
            node = node[part]
        else:
            raise ConfigError(f"{where}: base sets {key} twice, as {key} and inside its section "
                              f"{key.split('.')[0]}: set it once")
        try:
            set_dotted(nested, key, copy.deepcopy(value))
        except ConfigError as exc:
            raise ConfigError(f"{where}: base: {exc}") from None
    return nested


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
    variants = data.get("variants")
    if not isinstance(base, dict) or not isinstance(grid, dict) or not isinstance(tune_opts, dict):
        raise ConfigError(f"{where}: base, grid and tune must be mappings")
    base = _nest_dotted(where, base)  # dotted fields in base, as in variants and --set
    if data.get("name"):  # else the file's stem
        check_folder_name(where, "name", data["name"])
    if variants is not None and (not isinstance(variants, dict) or not variants
                                 or not all(isinstance(v, dict) for v in variants.values())):
        raise ConfigError(f"{where}: variants must map names to mappings of dotted fields, "
                          "e.g. variants: {own-best: {terl.copy_rule: own_best}}")
    for vname in variants or {}:
        if not isinstance(vname, str) or not vname or "/" in vname or vname.strip() != vname:
            raise ConfigError(f"{where}: variant name {vname!r} must be a plain folder name (no '/', no spaces around)")
    bad = sorted(set(tune_opts) - TUNE_KEYS)
    if bad:
        raise ConfigError(f"{where}: unknown tune option {bad[0]!r}: valid are {', '.join(sorted(TUNE_KEYS))}")
    for key, value in tune_opts.items():
        ok, fix = TUNE_CHECKS[key]
        if not ok(value):
            raise ConfigError(f"{where}: tune.{key} = {value!r} is invalid: {fix}")
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"{where}: grid.{k} must be a non-empty list of values")
    smoke_over = data.get("smoke") if data.get("smoke") is not None else SMOKE
    if not isinstance(smoke_over, dict):
        raise ConfigError(f"{where}: smoke must be a mapping of dotted fields to values")
    keys = list(grid)
    trials, trial_variants = [], []
    for vname, vfields in (variants or {}).items():
        overlap = sorted(set(vfields) & set(keys))
        if overlap:
            raise ConfigError(f"{where}: variant {vname!r} sets {overlap[0]}, which grid also sets: set it in one place")
    for combo in itertools.product(*(grid[k] for k in keys)):
        for vname, vfields in (variants or {None: {}}).items():  # variants vary fastest
            d = copy.deepcopy(base)  # set_dotted writes into nested sections: never into base's
            for k, v in vfields.items():
                set_dotted(d, k, v)
            for k, v in zip(keys, combo):
                set_dotted(d, k, v)
            if smoke:
                for k, v in {**SMOKE, **smoke_over}.items():
                    set_dotted(d, k, v)
            label = ", ".join(([f"variant {vname}"] if vname else []) + [f"{k}={v}" for k, v in zip(keys, combo)])
            try:
                cfg = run_config(d)
            except ConfigError as exc:
                raise ConfigError(f"{where}: trial with {label or 'the base config'}: {exc}") from None
            if cfg.algo == "td3":
                cfg = run_config(to_dict(cfg), **{"terl.pop_size": 1, "terl.ratio": 1.0})
            trials.append(cfg)
            trial_variants.append(vname)
    names = [trial_name(c) for c in trials]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(f"{where}: trials {sorted(dup)[0]!r} appear twice: give them a different seed or field")
    name = str(data.get("name") or path.stem) + ("-smoke" if smoke else "")
    exp = Experiment(name=name, description=str(data.get("description", "")), trials=trials,
                     tune=dict(tune_opts), source=str(path), variants=trial_variants)
    results = [(c.env, r) for c, r in zip(trials, exp.result_names())]
    dup = {r for r in results if results.count(r) > 1}
    if dup:
        env, r = sorted(dup)[0]
        raise ConfigError(f"{where}: two trials would export to {env}/{r}: name them apart with variants")
    return exp
