"""The report's statistics: interquartile means, stratified-bootstrap intervals, probability
of improvement, performance profiles (Agarwal et al., "Deep Reinforcement Learning at the
Edge of the Statistical Precipice", NeurIPS 2021, through its library ``rliable``), and the
seeds a two-sample t-test would need. No Ray here.

Everything takes a *score frame*: one row per run with columns ``env``, ``variant``,
``seed``, ``score`` (its final return, or its late-training average) and ``total_steps``
(its budget); :mod:`terl_ray.analysis.report` makes them.

Conventions (the report states them too):

- **normalised scores**: per task, ``(score - random) / (reference - random)``, with the
  random-policy score and a published TD3 score at the same budget (:data:`RANDOM_SCORES`,
  :data:`PUBLISHED_TD3`, :func:`anchor`); a task
  without both anchors at the run's budget keeps its raw score, and the aggregate over tasks
  takes only the normalised ones;
- **IQM** is ``rliable.metrics.aggregate_iqm``, i.e. ``scipy.stats.trim_mean(x, 0.25)`` over
  all runs (and tasks): it drops ``floor(0.25 n)`` scores at each end, never a fraction of
  one, so with 3 runs of one task it is their plain mean, and with 9 (3 tasks x 3 runs) the
  mean of the middle 5;
- **intervals**: rliable's stratified bootstrap (runs resampled within each task), percentile
  method, 95%, :data:`BOOTSTRAP_REPS` replications, the global numpy generator seeded with
  :data:`BOOTSTRAP_SEED` before every estimate (rliable 1.2 draws its resamples from
  ``np.random``, not from the ``random_state`` it is given) and restored afterwards;
- **probability of improvement** P(X > Y) is ``rliable.metrics.probability_of_improvement``:
  per task the Mann-Whitney U of X's runs against Y's over ``n_x n_y`` (a tie counts 1/2),
  averaged over tasks; it needs no normalisation, so its aggregate takes every task where
  both were run;
- **power**: the smallest n per arm at which a two-sided two-sample t-test (equal n, pooled
  variance) at alpha 0.05 has power 0.8 against the paper's 1M-step margin, with sigma the
  pooled sample std (ddof 1) of the two arms; the power is exact, from the noncentral t
  distribution (``scipy.stats.nct``), not the normal approximation.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

import numpy as np
import pandas as pd

#: Bootstrap replications of every interval (rliable's defaults: 50,000 for an interval,
#: 2,000 for a performance profile). 1,000 (the default until 2026-12-24) left the ends of a
#: skewed task's interval at the mercy of the resampling: on the 10-seed study's Hopper-v5
#: TERL runs (seeds 0-6) the upper end of the IQM's CI was 0.82 at 1,000 and 0.91 at 10,000.
#: 10,000 costs that report 78 s of CPU instead of 22 s (``python -m terl_ray.report
#: --bootstrap-reps N``).
BOOTSTRAP_REPS = 10_000

#: The seed of every bootstrap, so a report regenerates to the same digits.
BOOTSTRAP_SEED = 0

#: Permutations of :func:`spearman_test` and :func:`improvement_test` (the latter exact below it).
PERMUTATIONS = 10_000

#: Coverage of every interval.
CI_SIZE = 0.95

#: The t-test behind the power line.
ALPHA = 0.05
POWER = 0.8

#: The paper's margins of TERL over TD3 at 1M steps (its Table 2: Hopper 3736 - 2900,
#: HalfCheetah 12632 - 11880, Walker2d 6149 - 5386); the power line asks how many seeds per
#: arm would detect them at the spread observed here.
PAPER_MARGINS_1M = {"Hopper": 836.0, "HalfCheetah": 752.0, "Walker2d": 763.0}

#: Random-policy scores (uniform actions from the action space) of the v5 MuJoCo tasks:
#: mean return of 10 episodes, episode i seeded ``env.reset(seed=i)`` and
#: ``env.action_space.seed(i)``, measured 2026-12-18 with gymnasium 1.2.2 and mujoco 4.0.1 by
#: ``python -m terl_ray.analysis.stats --measure-random Hopper-v5 HalfCheetah-v5 Walker2d-v5``
#: (:func:`random_policy_score`; it printed 17.0, -278.4, 4.3, the same on a second run).
RANDOM_SCORES = {"Hopper": 17.0, "HalfCheetah": -278.4, "Walker2d": 4.3}

#: Published TD3 (Fujimoto et al. 2018, the sfujim/TD3 ``learning_curves``, 10 seeds, gym
#: v1 tasks) at 300,000 steps, as docs/reproduction.md quotes it: budget -> task -> mean.
PUBLISHED_TD3 = {300_000: {"Hopper": 2410.0, "HalfCheetah": 7697.0, "Walker2d": 3335.0}}


@dataclass(frozen=True)
class Anchor:
    """The two scores that map a task's returns to 0 (random) and 1 (reference)."""

    random: float
    reference: float
    source: str

    def normalise(self, x):
        return (np.asarray(x, dtype=float) - self.random) / (self.reference - self.random)


def env_base(env: str) -> str:
    """'Hopper-v5' -> 'Hopper'."""
    return env.split("-v")[0] if "-v" in env else env


def anchor(env: str, budget: float | None) -> Anchor | None:
    """The normalisation of ``env`` at ``budget`` steps, or None (keep raw scores): both a
    random-policy score and a published TD3 score at that budget are needed."""
    base = env_base(env)
    if budget is None or not np.isfinite(budget):
        return None
    ref = PUBLISHED_TD3.get(int(round(budget)), {}).get(base)
    rnd = RANDOM_SCORES.get(base)
    if ref is None or rnd is None or not np.isfinite(rnd):
        return None
    return Anchor(rnd, ref, f"random policy = 0 ({rnd:.1f}), published TD3 at {int(budget):,} steps = 1 ({ref:g})")


# --------------------------------------------------------------------------- rliable calls


@contextlib.contextmanager
def seeded(seed: int = BOOTSTRAP_SEED) -> Iterator[None]:
    """Seed numpy's global generator (rliable 1.2 resamples from it) for the block, then put
    back the state it had."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _arch_on_pandas3() -> None:
    """Let arch 7 import under pandas 3.

    rliable 1.2 needs arch < 8 (it hands arch ``random_state``, which arch 8 no longer
    takes), and arch 7 decorates its classes at import time with pandas' private
    ``pandas.util._decorators.deprecate_kwarg(old, new)``, which pandas 3 changed to
    ``deprecate_kwarg(klass, old, new)``: without help, ``import rliable.library`` fails
    with "deprecate_kwarg() missing 1 required positional argument". This wraps it so that
    the old call form gets ``FutureWarning`` as its ``klass`` (what pandas 2 used); calls in
    the new form pass through unchanged. Nothing is done under pandas 2 or once applied.
    """
    import inspect

    try:
        from pandas.util import _decorators as dec
    except ImportError:  # pragma: no cover - a pandas without the module: nothing to adapt
        return
    orig = getattr(dec, "deprecate_kwarg", None)
    if orig is None or getattr(orig, "_terl_old_form", False):
        return
    try:
        first = next(iter(inspect.signature(orig).parameters))
    except (TypeError, ValueError, StopIteration):  # pragma: no cover
        return
    if first != "klass":
        return

    def deprecate_kwarg(*args, **kwargs):
        if args and isinstance(args[0], str):
            args = (FutureWarning, *args)
        return orig(*args, **kwargs)

    deprecate_kwarg._terl_old_form = True
    dec.deprecate_kwarg = deprecate_kwarg


def _rliable():
    _arch_on_pandas3()
    try:
        from rliable import library, metrics
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise ImportError("the report's statistics need rliable: pip install rliable "
                          "(scripts/install.sh installs it)") from exc
    return library, metrics


def order_free(func: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
    """``func`` with its values remembered by the sorted columns of its arguments.

    IQM, probability of improvement and the score distribution do not depend on the order
    of the runs within a task, and a bootstrap of 3 runs per task draws the same multiset
    again and again (10 distinct ones per task): rliable's own function is called once per
    distinct resample instead of once per replication. Same numbers, a fraction of the time.
    """
    cache: dict[tuple, np.ndarray] = {}

    def wrapped(*arrays: np.ndarray) -> np.ndarray:
        key = tuple((a.shape, np.sort(a, axis=0).tobytes()) for a in arrays)
        hit = cache.get(key)
        if hit is None:
            hit = cache[key] = func(*arrays)
        return hit

    return wrapped


#: Results of the estimates below by their exact inputs: a seeded bootstrap of the same
#: scores gives the same interval, so a report whose late averages equal its final returns
#: (one test in the window) computes each once.
_MEMO: dict[tuple, tuple[float, float, float]] = {}


def _memo_key(kind: str, arrays: Sequence[np.ndarray], *params) -> tuple:
    return (kind, tuple((a.shape, a.tobytes()) for a in arrays), *params)


def iqm(scores: np.ndarray) -> float:
    """rliable's IQM of a (runs x tasks) matrix (or a vector of runs)."""
    _, metrics = _rliable()
    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=float)))


def iqm_ci(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
           size: float = CI_SIZE) -> tuple[float, float, float]:
    """(IQM, lower, upper) of a (runs x tasks) matrix: rliable's stratified bootstrap."""
    library, metrics = _rliable()
    m = _matrix(scores)
    key = _memo_key("iqm", [m], reps, seed, size)
    if key in _MEMO:
        return _MEMO[key]
    with seeded(seed):
        point, ci = library.get_interval_estimates(
            {"x": m}, order_free(lambda x: np.array([metrics.aggregate_iqm(x)])), reps=reps,
            confidence_interval_size=size)
    _MEMO[key] = float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])
    return _MEMO[key]


def improvement_ci(x: np.ndarray, y: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
                   size: float = CI_SIZE) -> tuple[float, float, float]:
    """(P(X > Y), lower, upper) of two (runs x tasks) matrices with the same tasks: rliable's
    probability of improvement and its stratified independent bootstrap."""
    library, metrics = _rliable()
    mx, my = _matrix(x), _matrix(y)
    if mx.shape[1] != my.shape[1]:
        raise ValueError(f"P(X > Y) needs the same tasks for both: {mx.shape[1]} and {my.shape[1]} columns")
    key = _memo_key("poi", [mx, my], reps, seed, size)
    if key in _MEMO:
        return _MEMO[key]
    # rliable's P(X > Y) over several tasks is the mean of its per-task values; computed as
    # that mean of rliable's own per-task function, each remembered by its resampled column
    # (order_free), a bootstrap replication costs no Mann-Whitney test it has seen before.
    per_task = order_free(lambda a, b: metrics.probability_of_improvement(a, b))

    def poi(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([np.mean([per_task(a[:, [j]], b[:, [j]]) for j in range(a.shape[1])])])

    whole = metrics.probability_of_improvement(mx, my)
    if not math.isclose(float(poi(mx, my)[0]), float(whole), rel_tol=1e-12, abs_tol=1e-12):
        raise RuntimeError(f"P(X > Y) per task does not average to rliable's ({poi(mx, my)[0]} != {whole})")
    with seeded(seed):
        point, ci = library.get_interval_estimates({"x,y": (mx, my)}, poi, reps=reps, confidence_interval_size=size)
    _MEMO[key] = float(point["x,y"][0]), float(ci["x,y"][0, 0]), float(ci["x,y"][1, 0])
    return _MEMO[key]


def pairwise_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of the last two axes' runs, a tie counting 1/2 (the Mann-Whitney U / (n_x n_y)),
    over any leading axes: x (..., n_x), y (..., n_y) -> (...)."""
    gt = x[..., :, None] > y[..., None, :]
    eq = x[..., :, None] == y[..., None, :]
    return (gt + 0.5 * eq).mean(axis=(-2, -1))


def improvement_test(xs: Sequence[Sequence[float]], ys: Sequence[Sequence[float]],
                     permutations: int = PERMUTATIONS, seed: int = BOOTSTRAP_SEED) -> float:
    """Two-sided p-value of "no difference" for P(X > Y) averaged over tasks (task j's runs
    ``xs[j]`` against ``ys[j]``): a stratified permutation test, the arm labels shuffled among
    the runs of each task, the statistic |P - 1/2|. Exact (every split of every task, the
    observed one included) when the splits number at most ``permutations`` in all; else
    ``permutations`` random ones from ``numpy.random.default_rng(seed)`` with the +1
    correction, p = (1 + #{|P* - 1/2| >= |P - 1/2|}) / (1 + permutations). Valid at any n,
    unlike asking whether the bootstrap CI of P spans 1/2 (at 3 runs per arm that CI excludes
    1/2 in about 19% of tasks where the arms do not differ: benchmarks/bootstrap_coverage.py). NaN when a task lacks runs."""
    tasks = [(np.asarray(a, float), np.asarray(b, float)) for a, b in zip(xs, ys, strict=True)]
    if not tasks or any(len(a) == 0 or len(b) == 0 for a, b in tasks):
        return float("nan")
    if not all(np.isfinite(a).all() and np.isfinite(b).all() for a, b in tasks):
        raise ValueError("scores hold NaN or inf: every run needs a finite score")
    observed = abs(np.mean([pairwise_improvement(a, b) for a, b in tasks]) - 0.5)
    splits = [math.comb(len(a) + len(b), len(a)) for a, b in tasks]
    tol = 1e-12
    if math.prod(splits) <= permutations:  # exact: the distribution of the mean over tasks
        total = np.zeros(1)
        for a, b in tasks:
            z, na = np.concatenate([a, b]), len(a)
            per = []
            for chosen in itertools.combinations(range(len(z)), na):
                mask = np.zeros(len(z), bool)
                mask[list(chosen)] = True
                per.append(pairwise_improvement(z[mask], z[~mask]))
            total = np.add.outer(total, np.asarray(per)).ravel()
        return float(np.mean(np.abs(total / len(tasks) - 0.5) >= observed - tol))
    rng = np.random.default_rng(seed)
    total = np.zeros(permutations)
    for a, b in tasks:
        z = np.concatenate([a, b])
        shuffled = rng.permuted(np.broadcast_to(z, (permutations, len(z))), axis=1)
        total += pairwise_improvement(shuffled[:, :len(a)], shuffled[:, len(a):])
    hits = int(np.sum(np.abs(total / len(tasks) - 0.5) >= observed - tol))
    return (1 + hits) / (1 + permutations)


def performance_profile(scores: np.ndarray, taus: np.ndarray, reps: int = BOOTSTRAP_REPS,
                        seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fraction of runs with score > tau, lower, upper) at each tau: rliable's score
    distribution over all runs and tasks, with its stratified-bootstrap band."""
    library, _ = _rliable()
    taus = np.asarray(taus, float)
    profile = order_free(lambda x: library.score_distributions(x, taus))  # rliable's default profile
    with seeded(seed):
        point, ci = library.create_performance_profile(
            {"x": _matrix(scores)}, taus, reps=reps, custom_profile_func=lambda x, _taus: profile(x))
    return np.asarray(point["x"]), np.asarray(ci["x"][0]), np.asarray(ci["x"][1])


def mean_band(curves: np.ndarray, size: float = CI_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, lower, upper) at each step of a (runs x steps) matrix of learning curves: the
    mean over runs with its Student-t confidence interval, mean +- t(1 - (1 - size) / 2,
    n - 1) * s / sqrt(n), s the sample std (ddof 1), step by step. Not a bootstrap: with 3
    runs a percentile bootstrap's ends are nearly always the lowest and highest run, and with
    3 to 5 runs it covers the mean about 73% (n = 3) to 84% (n = 5) of the time, not 95%; the t
    interval holds its coverage where the runs' mean is near normal and is the honest width
    at few seeds. One run gives no interval (NaN); a step where a run's test is not finite
    gives NaN (a gap in the curve and its band)."""
    from scipy.stats import t as student_t

    m = np.asarray(curves, dtype=float)
    if m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0:
        raise ValueError(f"curves must be a non-empty (runs x steps) matrix, got shape {m.shape}")
    ok = np.isfinite(m).all(axis=0)
    mean = np.where(ok, m.mean(axis=0), np.nan)
    n = m.shape[0]
    if n < 2:
        nan = np.full(m.shape[1], np.nan)
        return mean, nan, nan.copy()
    half = student_t.ppf(1 - (1 - size) / 2, n - 1) * m.std(axis=0, ddof=1) / math.sqrt(n)
    half = np.where(ok, half, np.nan)
    return mean, mean - half, mean + half




def _centred_ranks(v: np.ndarray) -> np.ndarray:
    from scipy.stats import rankdata

    r = rankdata(v)  # average ranks for ties, as Spearman's rho takes them
    return r - r.mean()


def stratified_spearman(x: Sequence[float], y: Sequence[float], strata: Sequence) -> tuple[float, int]:
    """(rho, n): Spearman's rank correlation of x and y within each stratum (task), pooled as
    the mean of the per-stratum rho weighted by each stratum's runs, over the strata where
    both x and y vary (a constant column has no rank order); n counts the runs of those
    strata. (NaN, 0) when no stratum has two runs with varying x and y. With one stratum it
    is plain Spearman's rho (``scipy.stats.spearmanr``, average ranks for ties)."""
    rho, n, _ = _stratified(np.asarray(x, float), np.asarray(y, float), np.asarray(strata))
    return rho, n


def _stratified(x: np.ndarray, y: np.ndarray, s: np.ndarray) -> tuple[float, int, list[tuple[np.ndarray, np.ndarray]]]:
    """rho, n and the counted strata's centred ranks (rx, ry)."""
    parts, total, n = [], 0.0, 0
    for k in dict.fromkeys(s.tolist()):
        sel = s == k
        a, b = x[sel], y[sel]
        if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
            continue
        rx, ry = _centred_ranks(a), _centred_ranks(b)
        total += float(rx @ ry / math.sqrt((rx @ rx) * (ry @ ry))) * len(a)
        n += len(a)
        parts.append((rx, ry))
    return (total / n if n else float("nan")), n, parts


def spearman_test(x: Sequence[float], y: Sequence[float], strata: Sequence | None = None,
                  permutations: int = PERMUTATIONS, seed: int = BOOTSTRAP_SEED) -> tuple[float, float, int]:
    """(rho, p, n): :func:`stratified_spearman` and its two-sided stratified permutation
    p-value: y shuffled among the runs of each stratum (so each task keeps its own scores and
    only their pairing with x changes), ``permutations`` times from
    ``numpy.random.default_rng(seed)``, p = (1 + #{|rho*| >= |rho|}) / (1 + permutations).
    Valid at any n (a Monte Carlo test with the +1 correction), no normality assumed, and the
    strata counted never change under a shuffle. Association over runs, not cause. NaN p when no stratum counts."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    s = np.zeros(len(x), int) if strata is None else np.asarray(strata)
    if not (len(x) == len(y) == len(s)):
        raise ValueError(f"x, y and strata need one value per run: {len(x)}, {len(y)}, {len(s)}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("x and y hold NaN or inf: every run needs finite values")
    rho, n, parts = _stratified(x, y, s)
    if not n:
        return rho, float("nan"), 0
    rng = np.random.default_rng(seed)
    null = np.zeros(permutations)
    for rx, ry in parts:
        shuffled = rng.permuted(np.broadcast_to(ry, (permutations, len(ry))), axis=1)
        null += (shuffled @ rx) / math.sqrt((rx @ rx) * (ry @ ry)) * len(rx)
    null /= n
    hits = int(np.sum(np.abs(null) >= abs(rho) - 1e-12))
    return rho, (1 + hits) / (1 + permutations), n


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment of a family of p-values (NaN entries left out and kept NaN):
    the k-th smallest of m is multiplied by m - k + 1, then made monotone and capped at 1."""
    p = np.asarray(pvalues, float)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(p))
    order = idx[np.argsort(p[idx], kind="stable")]
    m, running = len(order), 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        out[i] = running
    return out


def _matrix(scores) -> np.ndarray:
    m = np.asarray(scores, dtype=float)
    if m.ndim == 1:
        m = m[:, None]
    if m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty (runs x tasks) matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("scores hold NaN or inf: every run needs a finite score")
    return m


# --------------------------------------------------------------------------- power


def t_test_power(d: float, n: int, alpha: float = ALPHA, n_y: int | None = None) -> float:
    """Power of the two-sided two-sample t-test (pooled variance) at effect size d = margin /
    sigma, with n runs in one arm and ``n_y`` (default n) in the other: exact, from the
    noncentral t distribution (df n + n_y - 2, noncentrality d sqrt(n n_y / (n + n_y)))."""
    from scipy import stats

    m = n if n_y is None else n_y
    if n < 2 or m < 2:
        return float("nan")
    df = n + m - 2
    nc = abs(d) * math.sqrt(n * m / (n + m))
    crit = stats.t.ppf(1 - alpha / 2, df)
    return float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc))


def seeds_needed(d: float, alpha: float = ALPHA, power: float = POWER, n_max: int = 100_000) -> int | None:
    """The smallest n per arm (>= 2) with :func:`t_test_power` >= ``power``; None for d = 0 or
    when even ``n_max`` is not enough."""
    if not np.isfinite(d) or d == 0:
        return None
    lo, hi = 2, 2
    while t_test_power(d, hi, alpha) < power:
        if hi >= n_max:
            return None
        lo, hi = hi + 1, min(hi * 2, n_max)
    while lo < hi:  # the power grows with n: bisect for the first n that reaches it
        mid = (lo + hi) // 2
        if t_test_power(d, mid, alpha) >= power:
            hi = mid
        else:
            lo = mid + 1
    return int(hi)


def pooled_sd(a: Sequence[float], b: Sequence[float]) -> float:
    """The pooled sample std of two groups: sqrt(((na-1) sa^2 + (nb-1) sb^2) / (na+nb-2))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dof = len(a) + len(b) - 2
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    return float(math.sqrt(((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / dof))


# --------------------------------------------------------------------------- tables


#: The name of the aggregate over tasks in the tables.
ALL_TASKS = "all tasks"

STAT_COLUMNS = ["statistic", "task", "variant", "normalised", "n_runs", "iqm", "ci_low", "ci_high",
                "mean", "short_runs", "anchor"]
POI_COLUMNS = ["statistic", "task", "x", "y", "n_tasks", "n_x", "n_y", "p", "ci_low", "ci_high", "p_value"]
POWER_COLUMNS = ["statistic", "task", "x", "y", "n_x", "n_y", "sd_x", "sd_y", "pooled_sd", "margin",
                 "effect_size", "power_now", "seeds_per_arm"]


def task_anchor(env: str, budgets: Sequence[float]) -> Anchor | None:
    """The anchor of a task whose runs had ``budgets``: :func:`anchor` when they all share one
    budget, else None (raw scores for the whole task: a task normalised for some runs and raw
    for others would mix two scales in one IQM)."""
    b = [np.nan if x is None else float(x) for x in budgets]
    if not b or not np.isfinite(b).all() or len(set(b)) != 1:
        return None
    return anchor(env, b[0])


def normalised_frame(scores: pd.DataFrame) -> pd.DataFrame:
    """The score frame with ``norm`` (the normalised score, or the raw one where the task has
    no anchor: :func:`task_anchor`, decided per task), ``normalised`` (bool) and ``anchor``
    (its description, '' for raw)."""
    out = scores.copy()
    anchors = {env: task_anchor(env, g["total_steps"].tolist()) for env, g in out.groupby("env", sort=False)}
    norm, flag, desc = [], [], []
    for _, r in out.iterrows():
        a = anchors[r["env"]]
        norm.append(float(a.normalise(r["score"])) if a else float(r["score"]))
        flag.append(a is not None)
        desc.append(a.source if a else "")
    return out.assign(norm=norm, normalised=flag, anchor=desc)


def task_matrix(frame: pd.DataFrame, variant: str, tasks: Sequence[str], column: str = "norm") -> np.ndarray | None:
    """(runs x tasks) matrix of ``variant``'s ``column`` over ``tasks``, runs sorted by seed;
    None unless the variant has the same number of runs on every task."""
    cols = []
    for t in tasks:
        g = frame[(frame["env"] == t) & (frame["variant"] == variant)].sort_values(["seed", "run_dir"] if "run_dir" in frame else ["seed"])
        cols.append(g[column].to_numpy(float))
    if not cols or len({len(c) for c in cols}) != 1 or len(cols[0]) == 0:
        return None
    return np.stack(cols, axis=1)


def iqm_table(frames: dict[str, pd.DataFrame], variants: Sequence[str], tasks: Sequence[str],
              reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
              name: Callable[[str], str] = str) -> tuple[pd.DataFrame, list[str]]:
    """IQM and its interval per statistic ('final', 'late', 'early'), task and variant, then over the
    normalised tasks (:data:`ALL_TASKS`) for every variant run on all of them. ``frames``:
    statistic -> score frame (with ``short`` per run). Returns (table, notes); ``name`` gives
    a variant's name in the notes (the report's labels; default the variant itself)."""
    rows, missing = [], {}
    for stat, raw in frames.items():
        fr = normalised_frame(raw)
        for task in tasks:
            for v in variants:
                g = fr[(fr["env"] == task) & (fr["variant"] == v)]
                if g.empty:
                    continue
                point, lo, hi = iqm_ci(g["norm"].to_numpy(float), reps, seed)
                rows.append({"statistic": stat, "task": task, "variant": v, "normalised": bool(g["normalised"].all()),
                             "n_runs": len(g), "iqm": point, "ci_low": lo, "ci_high": hi,
                             "mean": float(g["norm"].mean()), "short_runs": int(g["short"].sum()),
                             "anchor": g["anchor"].iloc[0]})
        normed = [t for t in tasks if fr[fr["env"] == t]["normalised"].all() and not fr[fr["env"] == t].empty]
        if len(normed) < 2:
            continue
        for v in variants:
            m = task_matrix(fr, v, normed)
            if m is None:
                if not fr[fr["variant"] == v].empty:
                    missing.setdefault(v, ([], normed))[0].append(stat)
                continue
            point, lo, hi = iqm_ci(m, reps, seed)
            sub = fr[(fr["variant"] == v) & fr["env"].isin(normed)]
            rows.append({"statistic": stat, "task": ALL_TASKS, "variant": v, "normalised": True, "n_runs": m.size,
                         "iqm": point, "ci_low": lo, "ci_high": hi, "mean": float(m.mean()),
                         "short_runs": int(sub["short"].sum()), "anchor": f"over {', '.join(normed)}"})
    notes = [f"{name(v)}: not in the aggregate{_which(stats_, frames)} (it needs the same number of runs on every "
             f"normalised task: {', '.join(normed)})" for v, (stats_, normed) in missing.items()]
    return pd.DataFrame(rows, columns=STAT_COLUMNS), notes


#: The statistics of the report's frames, as its tables name them.
STATISTIC_NAMES = {"final": "final return", "late": "late-training average", "early": "early-training average"}


def _which(stats_: Sequence[str], frames: dict) -> str:
    """'' when a note holds for every statistic of ``frames``, else ' of the late-training
    average' (the statistics it holds for)."""
    if set(stats_) == set(frames):
        return ""
    return " of the " + " and the ".join(STATISTIC_NAMES.get(k, k) for k in stats_)


def improvement_table(frames: dict[str, pd.DataFrame], x: str, others: Sequence[str], tasks: Sequence[str],
                      reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
                      name: Callable[[str], str] = str) -> tuple[pd.DataFrame, list[str]]:
    """P(x > y), its interval and its permutation p-value (:func:`improvement_test`) per
    statistic, task and y in ``others``, then over the tasks where both ran (:data:`ALL_TASKS`)
    when each has the same number of runs on every one of them. Returns (table, notes): a
    note for each y whose all-tasks row is left out because its run counts differ (``name``
    gives the variants' names there, as in :func:`iqm_table`)."""
    rows, missing = [], {}
    for stat, fr in frames.items():
        for y in others:
            both = []
            for task in tasks:
                a = fr[(fr["env"] == task) & (fr["variant"] == x)]["score"].to_numpy(float)
                b = fr[(fr["env"] == task) & (fr["variant"] == y)]["score"].to_numpy(float)
                if len(a) == 0 or len(b) == 0:
                    continue
                both.append(task)
                p, lo, hi = improvement_ci(a, b, reps, seed)
                rows.append({"statistic": stat, "task": task, "x": x, "y": y, "n_tasks": 1, "n_x": len(a),
                             "n_y": len(b), "p": p, "ci_low": lo, "ci_high": hi,
                             "p_value": improvement_test([a], [b], seed=seed)})
            if len(both) < 2:
                continue
            mx, my = task_matrix(fr, x, both, "score"), task_matrix(fr, y, both, "score")
            if mx is None or my is None:
                counts = "; ".join(
                    f"{name(v)}: " + ", ".join(f"{t} {int(((fr['env'] == t) & (fr['variant'] == v)).sum())}" for t in both)
                    for v in (x, y))
                missing.setdefault(y, []).append((stat, counts))
                continue
            p, lo, hi = improvement_ci(mx, my, reps, seed)
            rows.append({"statistic": stat, "task": ALL_TASKS, "x": x, "y": y, "n_tasks": len(both),
                         "n_x": mx.shape[0], "n_y": my.shape[0], "p": p, "ci_low": lo, "ci_high": hi,
                         "p_value": improvement_test(mx.T, my.T, seed=seed)})
    notes = [f"P({name(x)} > {name(y)}) over all tasks{_which([k for k, _ in got], frames)}: not computed, the runs per task "
             f"differ ({got[0][1]}); it needs the same number of runs of each on every task"
             for y, got in missing.items()]
    return pd.DataFrame(rows, columns=POI_COLUMNS), notes


def power_table(frames: dict[str, pd.DataFrame], tasks: Sequence[str], x: str = "terl", y: str = "td3",
                margins: dict[str, float] | None = None) -> pd.DataFrame:
    """Per statistic and task with a paper margin and both arms (two runs each at least): the
    seeds per arm that would detect the margin at the observed pooled sample std."""
    margins = PAPER_MARGINS_1M if margins is None else margins
    rows = []
    for stat, fr in frames.items():
        for task in tasks:
            m = margins.get(env_base(task))
            a = fr[(fr["env"] == task) & (fr["variant"] == x)]["score"].to_numpy(float)
            b = fr[(fr["env"] == task) & (fr["variant"] == y)]["score"].to_numpy(float)
            if m is None or len(a) < 2 or len(b) < 2:
                continue
            sp = pooled_sd(a, b)
            d = m / sp if sp > 0 else float("inf")
            rows.append({"statistic": stat, "task": task, "x": x, "y": y, "n_x": len(a), "n_y": len(b),
                         "sd_x": float(np.std(a, ddof=1)), "sd_y": float(np.std(b, ddof=1)), "pooled_sd": sp,
                         "margin": m, "effect_size": d,
                         "power_now": t_test_power(d, len(a), n_y=len(b)) if np.isfinite(d) else 1.0,
                         "seeds_per_arm": seeds_needed(d) if np.isfinite(d) else 2})
    return pd.DataFrame(rows, columns=POWER_COLUMNS)


# --------------------------------------------------------------------------- random anchors


def random_policy_score(env_id: str, episodes: int = 10) -> float:
    """Mean return of uniform random actions over ``episodes`` episodes, episode i seeded
    ``reset(seed=i)`` and ``action_space.seed(i)`` (how :data:`RANDOM_SCORES` was measured)."""
    import gymnasium as gym

    env = gym.make(env_id)
    total = []
    try:
        for i in range(episodes):
            env.reset(seed=i)
            env.action_space.seed(i)
            ret, done = 0.0, False
            while not done:
                _, r, term, trunc, _ = env.step(env.action_space.sample())
                ret += float(r)
                done = term or trunc
            total.append(ret)
    finally:
        env.close()
    return float(np.mean(total))


def main(argv: list[str] | None = None) -> int:
    """``python -m terl_ray.analysis.stats --measure-random ENV...``: an unknown or unusable
    environment id is one line on stderr, exit 2, before any episode runs."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m terl_ray.analysis.stats",
                                description="Measure the random-policy anchors of the report's normalisation.")
    p.add_argument("--measure-random", nargs="+", metavar="ENV", required=True)
    p.add_argument("--episodes", type=int, default=10)
    args = p.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes must be at least 1, got {args.episodes}", file=sys.stderr)
        return 2
    from terl_ray.core.config import ConfigError
    from terl_ray.core.envs import check_env

    try:  # every id before the first episode, with the run CLI's one-line refusal
        for env_id in args.measure_random:
            check_env(env_id)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for env_id in args.measure_random:
        print(f"{env_id}: {random_policy_score(env_id, args.episodes):.1f} (mean of {args.episodes} episodes)")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
