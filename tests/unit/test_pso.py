"""PSO on flattened actor weights: the formula, its invariants, and the population step."""

from __future__ import annotations

import numpy as np
import pytest

from terl_ray.algorithms.terl import pso_population, pso_step


def vecs(seed: int, d: int = 50):
    g = np.random.default_rng(seed)
    return [g.normal(size=d).astype(np.float32) for _ in range(4)]


def reference(x, v, gbest, rng, w, c1, c2, pbest=None):
    """The spec's formula in float64, with r1 then r2 drawn U(0, 1) per parameter."""
    pbest = x if pbest is None else pbest
    r1 = rng.random(x.shape, dtype=np.float32).astype(np.float64)
    r2 = rng.random(x.shape, dtype=np.float32).astype(np.float64)
    x64, v64 = x.astype(np.float64), v.astype(np.float64)
    v_new = w * v64 + c1 * r1 * (pbest.astype(np.float64) - x64) + c2 * r2 * (gbest.astype(np.float64) - x64)
    return x64 + v_new, v_new, r1, r2


@pytest.mark.parametrize("w,c1,c2", [(0.0, 1.0, 1.0), (0.7, 1.5, 0.8), (0.3, 0.0, 2.0)])
def test_pso_step_matches_formula_with_pbest_equal_x(w, c1, c2):
    x, v, gbest, _ = vecs(0)
    x_new, v_new = pso_step(x, v, gbest, np.random.default_rng(5), w=w, c1=c1, c2=c2)
    xr, vr, _, _ = reference(x, v, gbest, np.random.default_rng(5), w, c1, c2)
    np.testing.assert_allclose(v_new, vr, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(x_new, xr, rtol=1e-5, atol=1e-6)
    assert x_new.dtype == np.float32 and v_new.dtype == np.float32
    if w == 0:
        # pbest = x and w = 0: the velocity is c2 r2 (gbest - x) and nothing else.
        assert not np.allclose(v_new, gbest - x)


@pytest.mark.parametrize("w", [0.0, 0.9])
def test_pso_step_matches_formula_with_pbest_different_from_x(w):
    x, v, gbest, pbest = vecs(1)
    x_new, v_new = pso_step(x, v, gbest, np.random.default_rng(9), w=w, c1=1.3, c2=0.6, pbest=pbest)
    xr, vr, _, _ = reference(x, v, gbest, np.random.default_rng(9), w, 1.3, 0.6, pbest=pbest)
    np.testing.assert_allclose(v_new, vr, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(x_new, xr, rtol=1e-5, atol=1e-6)
    # The cognitive term really contributes when pbest != x.
    x_self, _ = pso_step(x, v, gbest, np.random.default_rng(9), w=w, c1=1.3, c2=0.6)
    assert not np.allclose(x_self, x_new)


def test_random_stream_does_not_depend_on_pbest():
    x, v, gbest, pbest = vecs(2)
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    pso_step(x, v, gbest, r1, pbest=pbest)
    pso_step(x, v, gbest, r2)
    assert r1.random() == r2.random()  # both consumed exactly two draws per parameter


def test_inputs_are_not_modified():
    x, v, gbest, _ = vecs(3)
    saved = [a.copy() for a in (x, v, gbest)]
    pso_step(x, v, gbest, np.random.default_rng(0), w=0.5)
    for a, b in zip((x, v, gbest), saved):
        np.testing.assert_array_equal(a, b)


def test_w0_c2_1_each_coordinate_moves_between_x_and_gbest():
    x, v, gbest, _ = vecs(4, d=10_000)
    v = v * 100  # the old velocity must not matter when w = 0
    x_new, v_new = pso_step(x, v, gbest, np.random.default_rng(0), w=0.0, c1=1.0, c2=1.0)
    lo, hi = np.minimum(x, gbest), np.maximum(x, gbest)
    assert np.all(x_new >= lo - 1e-6) and np.all(x_new <= hi + 1e-6)
    # The fraction moved is a U(0, 1) draw per coordinate: mean 1/2, spread over (0, 1).
    frac = (x_new - x) / (gbest - x)
    assert abs(frac.mean() - 0.5) < 0.02
    assert frac.min() < 0.01 and frac.max() > 0.99
    np.testing.assert_allclose(v_new, x_new - x, atol=1e-6)


def test_velocity_memory_with_inertia():
    # Two steps with w != 0: the second velocity carries w times the first.
    x, v0, gbest, _ = vecs(5)
    rng, ref = np.random.default_rng(11), np.random.default_rng(11)
    x1, v1 = pso_step(x, v0, gbest, rng, w=0.5)
    x2, v2 = pso_step(x1, v1, gbest, rng, w=0.5)
    xr1, vr1, _, _ = reference(x, v0, gbest, ref, 0.5, 1.0, 1.0)
    xr2, vr2, _, r2 = reference(xr1.astype(np.float32), vr1.astype(np.float32), gbest, ref, 0.5, 1.0, 1.0)
    np.testing.assert_allclose(v2, vr2, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(x2, xr2, rtol=1e-4, atol=1e-5)


def test_pso_population_moves_all_but_best():
    g = np.random.default_rng(0)
    actors = [g.normal(size=30).astype(np.float32) for _ in range(4)]
    vels = [np.zeros(30, np.float32) for _ in range(4)]
    best = 2
    saved = [a.copy() for a in actors]
    new_x, new_v = pso_population(actors, vels, best, np.random.default_rng(1))
    assert len(new_x) == len(new_v) == 4
    np.testing.assert_array_equal(new_x[best], saved[best])
    np.testing.assert_array_equal(new_v[best], vels[best])
    # The others follow pso_step in index order from the same generator.
    ref = np.random.default_rng(1)
    for i in (0, 1, 3):
        xr, vr = pso_step(saved[i], vels[i], saved[best], ref)
        np.testing.assert_array_equal(new_x[i], xr)
        np.testing.assert_array_equal(new_v[i], vr)
        assert not np.allclose(new_x[i], saved[i])
        # Each moved closer to gBest.
        assert np.linalg.norm(new_x[i] - saved[best]) < np.linalg.norm(saved[i] - saved[best])
    for a, s in zip(actors, saved):  # inputs untouched
        np.testing.assert_array_equal(a, s)


def test_pso_population_with_inertia_uses_each_individuals_velocity():
    g = np.random.default_rng(2)
    actors = [g.normal(size=20).astype(np.float32) for _ in range(3)]
    vels = [g.normal(size=20).astype(np.float32) for _ in range(3)]
    new_x, new_v = pso_population(actors, vels, 0, np.random.default_rng(4), w=0.8)
    ref = np.random.default_rng(4)
    for i in (1, 2):
        xr, vr, _, _ = reference(actors[i], vels[i], actors[0], ref, 0.8, 1.0, 1.0)
        np.testing.assert_allclose(new_v[i], vr, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(new_x[i], xr, rtol=1e-5, atol=1e-6)
