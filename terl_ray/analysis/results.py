"""Load finished (or running) runs into one tidy table. No Ray here.

A *run folder* is any directory holding both ``config.yaml`` and ``tests.csv`` (the layout
of :mod:`terl_ray.core.outputs`); an *experiment folder* (a Tune experiment, or any folder of
runs) holds run folders somewhere below it. :func:`load_runs` takes any mix of the two::

    from terl_ray.analysis.results import load_runs, final_returns
    df = load_runs("runs/paper_mujoco", "runs/pendulum-td3-s0")
    final_returns(df).groupby(["env", "variant"]).return_mean.agg(["mean", "std"])

The tidy frame has one row per test of the tested individual:

    algorithm    config ``algo``: 'terl', 'td3', 'erl', 'cemrl', 'pderl', 'erl-re2', 'ppo', 'sac', ...
    variant      'terl' (default ratio 0.25), 'ratio=<r>' (other ratios),
                 'exploration-only' (ratio 1.0), 'exploitation-only' (ratio 0.0);
                 with ``terl.copy_rule: own_best`` 'own-best' (ratio 0.25), else the
                 ratio's label + '+own-best'; the algorithm's name for every other
                 algorithm. A run that tests two
                 actors at each test point (ERL-Re2: its champion and its RL agent) is one
                 series per actor: the champion under the algorithm's name, the other as
                 '<algorithm>/rl', and ERL-Re2's better of the two (what its authors
                 report, biased upward) as 'erl-re2/best-of-two' (:func:`split_actors`)
    env, seed    from ``config.yaml`` (``summary.json`` where the config lacks them)
    t            environment steps (all individuals) at the test
    stage        1 or 2, the controller's stage at the test
    return_mean, return_std   mean and std over the test episodes
    individual   the tested individual (b)
    run_dir      the run folder (absolute path, as a string)
    pop_size, ratio           from the config's ``terl`` section (NaN where absent)
    stage2_t     the t at which stage 2 began (NaN if it never did)
    total_steps  the run's configured budget
    wall_time    seconds since the run started, at the test

Baseline runs (RLlib PPO/SAC) write the same layout; their ``config.yaml`` may lack the
``terl``/``td3`` sections, which only leaves pop_size/ratio empty.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import yaml

#: The exploration ratio of the paper (and of the config's default).
DEFAULT_RATIO = 0.25

#: Columns of :func:`load_runs`, in order.
COLUMNS = ["algorithm", "variant", "env", "seed", "t", "stage", "return_mean", "return_std",
           "individual", "run_dir", "pop_size", "ratio", "stage2_t", "total_steps", "test_every", "wall_time"]

#: Columns of :func:`list_runs` (one row per run folder).
RUN_COLUMNS = ["run_dir", "algorithm", "variant", "env", "seed", "pop_size", "ratio",
               "total_steps", "stage2_t", "num_tests", "last_t", "complete"]

#: A run has reached its budget from this fraction short of it, and past it beyond this
#: fraction over it (a run ends with the episode or generation that reaches its budget):
#: the report's † / ‡ marks, its "different budgets" note, and the diagnostics' finished runs.
BUDGET_TOLERANCE = 0.01

#: The two ablation variants of the paper's Figure 5.
STAGE_ABLATIONS = ("exploration-only", "exploitation-only")
#: Every ablation variant: the paper's two, and TERL with the copy rule ``own_best``
#: (docs/ablations.md). Figure 5 and its table show them beside TERL; Table 2 does not.
ABLATIONS = STAGE_ABLATIONS + ("own-best",)


class NoRunsError(ValueError):
    """A path given to :func:`load_runs` holds no run folder (or no run has a test yet)."""


class RepeatedRunError(ValueError):
    """The paths given to :func:`load_runs` hold one run twice (a results folder and its copy)."""


class RunFolderError(ValueError):
    """A run folder's ``config.yaml``, ``tests.csv`` or event log cannot be read (bad YAML,
    a table without its columns, a damaged gzip, ...). The message is one line naming the
    file and the fix; the CLIs print it and exit 2."""


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (YAML's and pandas' span several)."""
    problem, mark = getattr(exc, "problem", None), getattr(exc, "problem_mark", None)
    if problem and mark is not None:  # yaml.MarkedYAMLError: its own words and where
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(exc).split()) or type(exc).__name__


#: How to get past a run folder that cannot be read (the end of every RunFolderError).
_FIX = "restore the file (e.g. `git checkout` it) or move the run folder out of the paths given"


# --------------------------------------------------------------------------- discovery


def is_run_dir(path: str | Path) -> bool:
    """True if ``path`` is a run folder: it holds ``config.yaml`` and ``tests.csv``."""
    p = Path(path)
    return (p / "config.yaml").is_file() and (p / "tests.csv").is_file()


def _snapshot_dir(name: str) -> bool:
    """Folders that hold copies of a run, never a run: our ``checkpoints/``, Tune's
    ``checkpoint_000003/`` (which holds copies of config.yaml and tests.csv), hidden ones."""
    return name == "checkpoints" or name.startswith("checkpoint_") or name.startswith(".")


def find_run_dirs(path: str | Path) -> list[Path]:
    """Every run folder at or below ``path``, sorted; a run folder's insides, checkpoint
    folders (ours and Tune's) and hidden folders are not searched.

    Raises FileNotFoundError if ``path`` does not exist and :class:`NoRunsError` if it
    holds no run folder.
    """
    root = Path(path)
    if not root.exists():
        raise FileNotFoundError(f"{str(root)!r} does not exist: give a run folder or a folder of runs")
    if root.is_file():
        raise NoRunsError(f"{str(root)!r} is a file: give a run folder (with config.yaml and tests.csv) "
                          "or a folder of runs")
    if is_run_dir(root):
        return [root.resolve()]
    found: list[Path] = []
    for dirpath, dirnames, _ in os.walk(root, followlinks=False):
        here = Path(dirpath)
        if is_run_dir(here):
            found.append(here.resolve())
            dirnames[:] = []  # checkpoints etc. below a run folder are not runs
            continue
        dirnames[:] = sorted(d for d in dirnames if not _snapshot_dir(d))
    if not found:
        raise NoRunsError(
            f"no runs under {str(root)!r}: a run folder holds config.yaml and tests.csv "
            "(made by `python -m terl_ray.run --out DIR`); none was found there or below it"
        )
    return sorted(found)


# --------------------------------------------------------------------------- one run


def variant_name(algo: str, ratio: float | None, copy_rule: str | None = None) -> str:
    """The variant label of a run: see the module docstring."""
    if algo != "terl":
        return str(algo)
    base = _ratio_label(ratio)
    if copy_rule in (None, "population_best"):
        return base
    rule = str(copy_rule).replace("_", "-")
    return rule if base == "terl" else f"{base}+{rule}"


def _ratio_label(ratio: float | None) -> str:
    if ratio is None or (isinstance(ratio, float) and math.isnan(ratio)):
        return "terl"
    r = float(ratio)
    if math.isclose(r, 1.0):
        return "exploration-only"
    if math.isclose(r, 0.0):
        return "exploitation-only"
    if math.isclose(r, DEFAULT_RATIO):
        return "terl"
    return f"ratio={r:g}"


def _read_yaml(path: Path) -> dict[str, Any]:
    """A run's config.yaml as a dict ({} for an empty file); :class:`RunFolderError` if it
    cannot be read or is not a mapping."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise RunFolderError(f"{path} is not a readable YAML config ({_one_line(exc)}): {_FIX}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise RunFolderError(f"{path} holds a YAML {type(data).__name__}, not a run's config (a mapping of "
                             f"fields such as algo, env, seed): {_FIX}")
    return data


#: The numeric columns of a tests.csv, and whether each is a whole number in every row (a
#: return is logged as null, read as NaN, where it was not finite).
_TEST_NUMBERS = {"t": True, "stage": True, "individual": True, "return_mean": False, "return_std": False,
                 "wall_time": False}


def read_tests(path: str | Path) -> pd.DataFrame:
    """A run's ``tests.csv`` with its numeric columns as numbers; :class:`RunFolderError`
    (naming the file) if it cannot be parsed, lacks ``t`` or ``return_mean``, or holds a
    value that is not a number where one belongs (``t``, ``stage`` and ``individual``: a
    whole number in every row)."""
    p = Path(path)
    try:
        tests = pd.read_csv(p)
    except pd.errors.EmptyDataError as exc:
        raise RunFolderError(f"{p} is empty (a run writes its header at the first test): {_FIX}") from exc
    except (OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise RunFolderError(f"{p} is not a readable CSV table ({_one_line(exc)}): {_FIX}") from exc
    missing = {"t", "return_mean"} - set(tests.columns)
    if missing:
        raise RunFolderError(f"{p} lacks column(s) {', '.join(sorted(missing))} (has "
                             f"{', '.join(map(str, tests.columns)) or 'none'}): not a run's test table; {_FIX}")
    for col, whole in _TEST_NUMBERS.items():
        if col not in tests:
            continue
        num = pd.to_numeric(tests[col], errors="coerce")
        bad = num.isna() & tests[col].notna()  # a word where a number belongs
        if whole:
            bad |= num.isna() | (num != num.round())
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])  # line row + 2 of the file (after its header)
            raise RunFolderError(f"{p}, line {row + 2}: {col} = {tests[col].iloc[row]!r} is not "
                                 f"{'a whole number' if whole else 'a number'}: {_FIX}")
        tests[col] = num
    return tests


def read_run_events(path: str | Path) -> list[dict]:
    """:func:`terl_ray.core.outputs.read_events` of a run's event log, a damaged file
    (a cut-off or corrupt gzip, bytes that are not UTF-8) raising :class:`RunFolderError`."""
    import zlib

    from terl_ray.core.outputs import read_events

    try:
        return read_events(path)
    except (OSError, EOFError, UnicodeDecodeError, zlib.error) as exc:
        raise RunFolderError(f"{path}: the event log cannot be read ({_one_line(exc)}): {_FIX}") from exc


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def stage2_start(run_dir: str | Path) -> int | None:
    """The t at which stage 2 (exploitation) began, or None if it never did.

    Read from the ``stage`` record of ``events.jsonl`` (or ``events.jsonl.gz``, as committed
    result folders keep it). A run folder without an event log (e.g. a baseline) falls back
    to the first test taken in stage 2, if any.
    """
    from terl_ray.core.outputs import events_path

    p = Path(run_dir)
    ev_path = events_path(p)
    if ev_path is not None:
        for rec in read_run_events(ev_path):
            if rec.get("kind") == "stage" and int(rec.get("stage", 0)) == 2:
                return int(rec["t"])
        return None
    tests = p / "tests.csv"
    if tests.is_file():
        df = read_tests(tests)
        if "stage" in df and (df["stage"] == 2).any():
            return int(df.loc[df["stage"] == 2, "t"].min())
    return None


def _config_number(value: Any, field: str, path: Path, whole: bool = False) -> float | None:
    """A number from a run's config (or summary): None stays None, anything else that is not
    a number raises :class:`RunFolderError` naming the field."""
    if value is None:
        return None
    try:
        if isinstance(value, bool):
            raise TypeError
        if whole and isinstance(value, int):
            return value  # exact, however large
        x = float(value)
        if whole and not x.is_integer():
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise RunFolderError(f"{path}: {field} = {value!r} is not {'a whole number' if whole else 'a number'}: "
                             f"{_FIX}") from None
    return x


def run_info(run_dir: str | Path) -> dict[str, Any]:
    """One run's metadata (a row of :func:`list_runs`)."""
    p = Path(run_dir).resolve()
    cfg = _read_yaml(p / "config.yaml")
    summary = _read_json(p / "summary.json")
    algo = cfg.get("algo", summary.get("algo", "terl"))
    terl = cfg.get("terl") if isinstance(cfg.get("terl"), dict) else {}
    ratio = terl.get("ratio", summary.get("ratio") if algo == "terl" else None)
    pop = terl.get("pop_size", summary.get("pop_size") if algo == "terl" else None)
    section = str(algo).replace("-", "_")  # erl, cemrl, pderl, erl-re2 (erl_re2): their own section
    if isinstance(cfg.get(section), dict) and "pop_size" in cfg[section]:
        pop = cfg[section]["pop_size"]
    seed = cfg.get("seed", summary.get("seed"))
    where = p / "config.yaml"
    seed = _config_number(seed, "seed", where, whole=True)
    ratio = _config_number(ratio, "terl.ratio", where)
    pop = _config_number(pop, "pop_size", where)
    total = _config_number(cfg.get("total_steps"), "total_steps", where)
    test_every = _config_number(terl.get("test_every"), "terl.test_every", where)
    s2 = stage2_start(p)
    return {
        "run_dir": str(p),
        "algorithm": str(algo),
        "variant": variant_name(str(algo), ratio, terl.get("copy_rule")),
        "env": str(cfg.get("env", summary.get("env", "unknown"))),
        "seed": None if seed is None else int(seed),
        "pop_size": np.nan if pop is None else pop,
        "ratio": np.nan if ratio is None else ratio,
        "total_steps": np.nan if total is None else total,
        "test_every": np.nan if test_every is None else test_every,
        "stage2_t": np.nan if s2 is None else float(s2),
        "complete": (p / "summary.json").is_file(),
    }


def load_run(run_dir: str | Path) -> pd.DataFrame:
    """The tidy frame (:data:`COLUMNS`) of one run folder; empty if it has no test yet."""
    info = run_info(run_dir)
    tests = read_tests(Path(info["run_dir"]) / "tests.csv")
    n = len(tests)
    out = pd.DataFrame({
        "algorithm": [info["algorithm"]] * n,
        "variant": [info["variant"]] * n,
        "env": [info["env"]] * n,
        "seed": pd.array([info["seed"]] * n, dtype="Int64"),
        "t": tests["t"].astype("int64"),
        "stage": tests["stage"].astype("int64") if "stage" in tests else 1,
        "return_mean": tests["return_mean"].astype(float),
        "return_std": tests["return_std"].astype(float) if "return_std" in tests else np.nan,
        "individual": tests["individual"].astype("int64") if "individual" in tests else 0,
        "run_dir": [info["run_dir"]] * n,
        "pop_size": info["pop_size"],
        "ratio": info["ratio"],
        "stage2_t": info["stage2_t"],
        "total_steps": info["total_steps"],
        "test_every": info["test_every"],
        "wall_time": tests["wall_time"].astype(float) if "wall_time" in tests else np.nan,
    })
    out = out[COLUMNS].sort_values("t", kind="stable").reset_index(drop=True)
    if out["t"].duplicated().any():
        out = split_actors(out, tests, Path(info["run_dir"]), info)
    if "rl_return" in tests and tests["rl_return"].notna().any():
        # ERL / PDERL also test their RL agent at each test point (recorded, never the
        # method's score): its own series, variant '<algorithm>/rl', as ERL-Re2's RL agent.
        rows = tests[tests["rl_return"].notna()].sort_values("t", kind="stable")
        rl = out.set_index("t").loc[rows["t"].astype("int64")].reset_index()[COLUMNS].assign(
            variant=f"{info['algorithm']}/rl",
            return_mean=rows["rl_return"].astype(float).to_numpy(),
            return_std=(rows["rl_return_std"].astype(float).to_numpy() if "rl_return_std" in rows else np.nan))
        out = pd.concat([out, rl], ignore_index=True)
    return out


#: The actor a method's score is: ERL's, PDERL's and ERL-Re2's champion, CEM-RL's mean.
PRIMARY_ACTORS = ("champion", "mu")

#: Methods whose authors report the better of their two deployed actors at each test (a max
#: over two noisy tests, biased upward): the report shows it as its own, labelled variant.
BEST_OF_TWO = ("erl-re2",)


def actors_of_tests(tests: pd.DataFrame, run_dir: Path, info: dict[str, Any]) -> list[str] | None:
    """The deployed actor ('champion', 'rl', 'mu', ...) of each row of a run's tests.csv, in
    its order: from its ``actor`` column if it has one, else from the ``test`` records of
    its event log (which always say ``actor``), else, for ERL-Re2, from the individual (its
    RL agent is individual ``pop_size``, after the heads 0 .. pop_size - 1). None if none
    of these tells."""
    if "actor" in tests:
        return [str(a) for a in tests["actor"]]
    from terl_ray.core.outputs import events_path

    ev_path = events_path(run_dir)
    if ev_path is not None:
        recs = [r for r in read_run_events(ev_path) if r.get("kind") == "test"]
        if len(recs) == len(tests) and all("actor" in r for r in recs):
            by_key: dict[tuple[int, int], list[str]] = {}
            for r in recs:
                by_key.setdefault((int(r["t"]), int(r.get("individual", 0))), []).append(str(r["actor"]))
            out = []
            for t, i in zip(tests["t"].astype(int), tests.get("individual", pd.Series([0] * len(tests))).astype(int)):
                got = by_key.get((int(t), int(i)))
                if not got:
                    break
                out.append(got.pop(0))
            else:
                return out
    if info["algorithm"] == "erl-re2" and "individual" in tests and not math.isnan(info["pop_size"]):
        return ["rl" if int(i) == int(info["pop_size"]) else "champion" for i in tests["individual"]]
    return None


def split_actors(out: pd.DataFrame, tests: pd.DataFrame, run_dir: Path, info: dict[str, Any]) -> pd.DataFrame:
    """A run with several records per test point (one per deployed actor, e.g. ERL-Re2's
    champion and RL agent) as one series per actor: the primary actor (:data:`PRIMARY_ACTORS`,
    else the first one tested) keeps the algorithm's variant, every other actor ``a`` becomes
    variant ``<algorithm>/<a>``, and for :data:`BEST_OF_TWO` methods the better of the two at
    each test becomes ``<algorithm>/best-of-two`` (the authors' number, biased upward)."""
    algo = info["algorithm"]
    actors = actors_of_tests(tests.sort_values("t", kind="stable").reset_index(drop=True), run_dir, info)
    if actors is None:
        raise RunFolderError(f"{run_dir}: several tests at one step but no way to tell which actor each is "
                             "(no 'actor' column in tests.csv, no event log that says): cannot report it; "
                             f"{_FIX}")
    out = out.assign(_actor=actors)
    seen = list(dict.fromkeys(actors))
    primary = next((a for a in PRIMARY_ACTORS if a in seen), seen[0])
    parts = []
    for a in seen:
        part = out[out["_actor"] == a]
        parts.append(part.assign(variant=info["variant"] if a == primary else f"{algo}/{a}"))
    if algo in BEST_OF_TWO and len(seen) >= 2:
        best = out.groupby("t", sort=True)["return_mean"].idxmax().to_numpy()
        parts.append(out.loc[best].assign(variant=f"{algo}/best-of-two"))
    return pd.concat(parts).drop(columns="_actor").reset_index(drop=True)


# --------------------------------------------------------------------------- many runs


def _run_dirs(paths: Iterable[str | Path]) -> list[Path]:
    paths = list(paths)
    if not paths:
        raise NoRunsError("no path given: pass run folders or experiment folders")
    seen: dict[Path, None] = {}
    for path in paths:
        for d in find_run_dirs(path):
            seen.setdefault(d, None)
    return list(seen)


def list_runs(*paths: str | Path) -> pd.DataFrame:
    """One row per run folder found under ``paths`` (:data:`RUN_COLUMNS`), tests or not."""
    rows = []
    for d in _run_dirs(paths):
        info = run_info(d)
        tests = read_tests(d / "tests.csv")
        info["num_tests"] = len(tests)
        info["last_t"] = float(tests["t"].max()) if len(tests) else np.nan
        rows.append(info)
    df = pd.DataFrame(rows)
    df["seed"] = df["seed"].astype("Int64")
    return df[RUN_COLUMNS]


def load_runs(*paths: str | Path, refuse_repeated: bool = True) -> pd.DataFrame:
    """Every test of every run under ``paths`` (run or experiment folders), as one frame.

    A folder reached twice (e.g. a run and the experiment holding it) counts once; the same
    run in two folders (their config.yaml alike) raises :class:`RepeatedRunError`, unless
    ``refuse_repeated`` is False: a caller that keeps only some runs (the report's
    ``--seeds`` / ``--envs``) then calls :func:`refuse_repeated_runs` on what it kept.
    Raises :class:`NoRunsError` when a path holds no run, or no run has a test yet.
    """
    dirs = _run_dirs(paths)
    frames = [f for f in (load_run(d) for d in dirs) if len(f)]
    if not frames:
        raise NoRunsError(
            f"{len(dirs)} run folder(s) found under {', '.join(map(str, paths))}, but none has a test yet "
            "(tests.csv is empty): let the runs reach their first test"
        )
    df = pd.concat(frames, ignore_index=True)
    df["seed"] = df["seed"].astype("Int64")
    if refuse_repeated:
        refuse_repeated_runs(df)
    return df[COLUMNS]


#: config.yaml fields that say how a run was hosted, not what it computed: two runs alike in
#: everything else are the same run (:func:`load_runs` refuses the pair).
HOSTING_FIELDS = ("checkpoint_every", "keep_checkpoints", "resources", "out")


def _config_fingerprint(run_dir: str) -> str:
    cfg = _read_yaml(Path(run_dir) / "config.yaml")
    return json.dumps({k: v for k, v in cfg.items() if k not in HOSTING_FIELDS}, sort_keys=True, default=str)


def refuse_repeated_runs(df: pd.DataFrame) -> None:
    """A run counted twice would count as two seeds: two folders whose config.yaml agree in
    everything but :data:`HOSTING_FIELDS` (the same method, settings, task, seed and budget:
    a results folder and a copy of it, a run and its re-run) are refused. Runs with no seed
    on record are not compared; runs of different settings under one label (e.g. ERL with
    two actor sizes) are other runs and pass."""
    runs = df.drop_duplicates("run_dir")
    runs = runs[runs["seed"].notna()]
    if len(runs) < 2:
        return
    runs = runs.assign(fingerprint=[_config_fingerprint(d) for d in runs["run_dir"]])
    rep = runs[runs.duplicated("fingerprint", keep=False)]
    if rep.empty:
        return
    groups = list(rep.groupby("fingerprint", sort=False))
    g = groups[0][1]
    r = g.iloc[0]
    steps = "" if pd.isna(r["total_steps"]) else f", {int(r['total_steps']):,} steps"
    more = len(groups) - 1
    raise RepeatedRunError(f"the same run twice: {r['env']} {r['algorithm']} seed {r['seed']}{steps}, in "
                           + " and ".join(g["run_dir"].tolist())
                           + (f" (and {more} more such)" if more else "")
                           + " (their config.yaml agree): a copy would count as a second seed; pass the "
                           "folders so that each run is in one")


def _flat(cfg: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


#: config.yaml fields that differ between the runs of one arm by design (the seed), that the
#: report notes on its own (the budget), or that say where and how fast a run computed, not
#: what (the device, threads, CUDA graphs: the same maths), besides :data:`HOSTING_FIELDS`.
ARM_FIELDS = ("seed", "total_steps", "td3.device", "td3.torch_threads", "td3.cuda_graphs", "rllib.cpus_per_env_runner",
              "rllib.cpus_per_learner", "rllib.gpus_per_learner", "rllib.cpus_main", "rllib.torch_threads")


def _arm_settings(cfg: dict[str, Any]) -> dict[str, Any]:
    """The fields of a run's config that decide what it computes: the top-level ones, the
    TD3 learner's, TERL's (its tests, the others' protocol too), PSO's for TERL, and the
    method's own section; every other method's section is ignored (each config records them
    all). A method the registry does not know keeps every section."""
    from terl_ray.algorithms import registry

    algo = str(cfg.get("algo", ""))
    m = registry.METHODS.get(algo)
    keep = None if m is None else {"td3", "terl", m.section} | ({"pso"} if algo == "terl" else set())
    flat = {}
    for k, v in cfg.items():
        if k in HOSTING_FIELDS:
            continue
        if isinstance(v, dict):
            if keep is None or k in keep:
                flat.update(_flat(v, f"{k}."))
        else:
            flat[k] = v
    return {k: v for k, v in flat.items() if k not in ARM_FIELDS}


def _value_order(text: str) -> tuple:
    v = json.loads(text)
    return (0, v, "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0, text)


def pooled_settings(df: pd.DataFrame) -> list[dict[str, Any]]:
    """The arms (env, variant) whose runs differ in a setting (:func:`_arm_settings`, less
    :data:`ARM_FIELDS`), e.g. ERL runs of two actor sizes from two folders: the report pools
    them as seeds of one arm, so it says so. A field is compared among the runs that record
    it (one that a later version added to config.yaml is no difference). The series of one
    run (ERL-Re2's champion and RL agent) count as one arm. One dict per such arm: env,
    variant, n_runs, settings (field -> {value as JSON: runs holding it})."""
    runs = df[["env", "variant", "run_dir"]].assign(variant=df["variant"].astype(str).str.split("/").str[0])
    runs = runs.drop_duplicates(["run_dir", "variant"])
    cache: dict[str, dict[str, Any]] = {}
    out = []
    for (env, variant), g in runs.groupby(["env", "variant"], sort=False):
        if len(g) < 2:
            continue
        cfgs = []
        for d in g["run_dir"]:
            if d not in cache:
                try:
                    cache[d] = _arm_settings(_read_yaml(Path(d) / "config.yaml"))
                except ValueError:  # a frame built by hand, its folders gone: nothing on record
                    cache[d] = {}
            cfgs.append(cache[d])
        diff = {}
        for k in sorted(set().union(*cfgs)):
            held = [json.dumps(c[k], sort_keys=True, default=str) for c in cfgs if k in c]
            if len(set(held)) > 1:
                diff[k] = {v: held.count(v) for v in sorted(set(held), key=_value_order)}
        if diff:
            out.append({"env": env, "variant": variant, "n_runs": len(g), "settings": diff})
    return out


def final_returns(df: pd.DataFrame) -> pd.DataFrame:
    """The last test (largest t) of each run: one row per ``run_dir`` and variant (a run
    that tests two actors, like ERL-Re2, is one series per actor: :func:`split_actors`)."""
    if df.empty:
        return df.copy()
    last = df.sort_values(["run_dir", "variant", "t"], kind="stable").groupby(["run_dir", "variant"], sort=False).tail(1)
    return last.sort_values(["env", "variant", "seed", "run_dir"], kind="stable").reset_index(drop=True)


def to_parquet(df: pd.DataFrame, path: str | Path) -> Path:
    """Write the tidy frame to a Parquet file (parent folders created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    df.reset_index(drop=True).to_parquet(p, index=False)
    return p


__all__ = [
    "ABLATIONS",
    "STAGE_ABLATIONS",
    "COLUMNS",
    "DEFAULT_RATIO",
    "NoRunsError",
    "RepeatedRunError",
    "RunFolderError",
    "RUN_COLUMNS",
    "final_returns",
    "find_run_dirs",
    "is_run_dir",
    "list_runs",
    "load_run",
    "load_runs",
    "pooled_settings",
    "read_run_events",
    "read_tests",
    "refuse_repeated_runs",
    "run_info",
    "split_actors",
    "actors_of_tests",
    "stage2_start",
    "to_parquet",
    "variant_name",
]
