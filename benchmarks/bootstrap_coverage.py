"""How well the report's intervals and tests hold their nominal levels at few runs.

    python benchmarks/bootstrap_coverage.py [--experiments 4000] [--reps 1000] [--seed 1]

Prints, for 3, 5 and 10 runs per arm of one task, with normal scores (the arms equal):

- the coverage of the percentile-bootstrap 95% interval of the IQM (the report's per-task
  interval: runs resampled with replacement, ``scipy.stats.trim_mean(x, 0.25)``, the 2.5th and
  97.5th percentiles of ``--reps`` resamples), i.e. how often it holds the true IQM (0);
- how often the bootstrap 95% interval of P(X > Y) (X and Y resampled independently)
  excludes 0.5 although the arms do not differ (a 95% interval should do so 5% of the time);
- how often the permutation test of ``terl_ray.analysis.stats.improvement_test`` rejects at
  the 5% level (it must not exceed 5%).

The numbers the report's text quotes come from this script (numpy only, the same
percentile method as rliable's ``get_interval_estimates``; the report itself calls rliable).
A benchmark, not a test: it prints and asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from terl_ray.analysis import stats


def _iqm(x: np.ndarray) -> np.ndarray:
    """trim_mean(x, 0.25) along the last axis (floor(n/4) dropped at each end)."""
    n = x.shape[-1]
    k = n // 4
    return np.sort(x, axis=-1)[..., k:n - k].mean(axis=-1)


def _resample(x: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """(E, n) -> (E, reps, n): each experiment's runs drawn with replacement."""
    e, n = x.shape
    idx = rng.integers(0, n, size=(e, reps, n))
    return np.take_along_axis(np.broadcast_to(x[:, None, :], (e, reps, n)), idx, axis=2)


def coverage(n: int, experiments: int, reps: int, rng: np.random.Generator, chunk: int = 200) -> dict[str, float]:
    x, y = rng.normal(size=(experiments, n)), rng.normal(size=(experiments, n))
    covered = excluded = 0
    for s in range(0, experiments, chunk):  # chunks keep the (chunk, reps, n, n) pair arrays small
        xs, ys = x[s:s + chunk], y[s:s + chunk]
        iqm = _iqm(_resample(xs, reps, rng))
        lo, hi = np.percentile(iqm, 2.5, axis=1), np.percentile(iqm, 97.5, axis=1)
        covered += int(np.sum((lo <= 0) & (hi >= 0)))
        poi = stats.pairwise_improvement(_resample(xs, reps, rng), _resample(ys, reps, rng))
        plo, phi = np.percentile(poi, 2.5, axis=1), np.percentile(poi, 97.5, axis=1)
        excluded += int(np.sum((plo > 0.5) | (phi < 0.5)))
    tested = min(experiments, 1000)  # the permutation test runs one experiment at a time
    p = np.array([stats.improvement_test([x[i]], [y[i]], permutations=2000, seed=i) for i in range(tested)])
    return {"iqm_ci_coverage": covered / experiments, "poi_ci_excludes_half": excluded / experiments,
            "permutation_rejects": float(np.mean(p <= 0.05)), "tested": tested}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", type=int, default=4000)
    ap.add_argument("--reps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"normal scores, arms equal; {args.experiments:,} experiments, {args.reps:,} bootstrap replications")
    print("| runs per arm | IQM 95% CI covers the true IQM | P(X > Y) 95% CI excludes 0.5 | permutation p <= 0.05 |")
    print("|---:|---:|---:|---:|")
    for n in (3, 5, 10):
        t0 = time.perf_counter()
        r = coverage(n, args.experiments, args.reps, rng)
        print(f"| {n} | {r['iqm_ci_coverage']:.3f} | {r['poi_ci_excludes_half']:.3f} | "
              f"{r['permutation_rejects']:.3f} (of {r['tested']:,}) |  ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
