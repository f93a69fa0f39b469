"""``td3.precision: bf16``: the products against a float64 reference at a tolerance derived
from bfloat16's precision, and checks that fail when a cast or a shadow refresh is
dropped or misplaced.

bfloat16 keeps 8 significant bits (7 stored, one implicit), so rounding a value to it
changes it by a relative u = 2^-8 = 0.0039 at most (round to nearest: u is half the
spacing 2^-7). A bf16 product ``h @ W + b`` reads h, W and b rounded (3 roundings), sums
in float32 (error ~1e-7: nothing at this scale) and rounds its output (1 more). Each
rounding is a relative perturbation of at most u of one entry; ReLU and tanh are
1-Lipschitz, so (assuming the layers do not amplify a relative perturbation, which holds
for these random-init layers within a small factor) the relative error of a layer's
output, in norm over the batch, is at most u times the number of roundings that fed it:
- Q (the twin critics: two bf16 hidden layers, then the float32 output layer on the
  rounded second activation): 4 + 4 = 8 roundings, tolerance 8u = 3.1%;
- the actor's pre-tanh output (three bf16 layers): 12 roundings, so the action, tanh of
  it times max_action, within 12u = 4.7% of ||pre-tanh|| * max_action.
The observed errors (seeds 0-3, both sizes) are 0.3-0.5% on Q and 0.4-0.7% on the
action: a tenth of the bound (the roundings are independent and partly cancel; the bound
is a worst case). A float32 path would be ~1e-6 here, so the check does see bf16.
Gradients have no such bound from u alone: a weight gradient is a sum over the batch whose
terms cancel, and a ReLU whose pre-activation lies within u of zero flips its mask; the
observed 5-6% (hidden layers, Hopper sizes) against the float64 reference, and the
tolerances for gradients, Adam steps and weights after an update, are in
``test_td3_reference.py::test_bf16_stays_close_and_keeps_float32_state``.

A cast that is dropped mostly fails loudly (torch's products refuse mixed dtypes); the
silent ways to get bf16 wrong are covered here:
- the critics' output layer in bf16 (a Q near 1000 in steps of 4): the TD-error check;
- a shadow not refreshed after an optimiser step (the next product reads stale weights):
  after every call each shadow equals its master rounded to bf16, bit for bit, and k
  updates in one call equal k calls of one update (each call refreshes at its start);
- a write to the weights between calls (a PSO step) not seen: a learner that had its
  actor set equals one rebuilt from the same state, bit for bit.
Mutation-checked by hand (2026-12-18), each alone makes a test here or in
``test_td3_reference.py -k bf16`` fail: dropping the critic refresh after the critic step,
the actor/targets refresh after the polyak step, or the refresh at the start of
``updates``; tanh on the bf16 pre-activation instead of float32; the critics' output
layer in bf16.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from terl_ray.core import td3
from terl_ray.core.config import TD3Config
from tests.unit.td3_reference import HOPPER, SMALL, D, RefState, make_batch, mlp, policy

U = 2.0 ** -8  # bfloat16's unit roundoff


@pytest.fixture(autouse=True)
def bf16_on_any_cpu(monkeypatch):
    # The numerics, not the speed, are under test: run bf16 on a CPU without AMX too.
    monkeypatch.setenv("TERL_BF16_ANY_CPU", "1")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _cfg(sp):
    base = TD3Config(precision="bf16")
    return base if sp is HOPPER else replace(base, hidden_sizes=(32, 24), batch_size=sp.batch)


def _rel(got, want) -> float:
    return float((got.to(D) - want).norm() / want.norm())


@pytest.mark.parametrize("sp", [SMALL, HOPPER], ids=["32-24", "hopper"])
@pytest.mark.parametrize("seed", [0, 1])
def test_bf16_q_and_action_within_the_rounding_bound(sp, seed):
    lrn = sp.learner(_cfg(sp), seed)
    lrn.updates(make_batch(sp, seed))  # not the initial weights only: after an update
    ref = RefState(lrn)
    b = {k: torch.tensor(v[0]) for k, v in make_batch(sp, 50 + seed).items()}
    x = torch.cat([b["obs"], b["act"]], 1)
    with torch.no_grad():
        q, _ = td3._twin_q(lrn._c, x.to(td3.LOW), keep=False)
        t, _ = td3._actor_forward(lrn._a, b["obs"].to(td3.LOW), keep=False)
    assert q.dtype == torch.float32 and t.dtype == torch.float32
    xd = x.to(D)
    for k in range(2):
        want = mlp(ref.q[k], xd)
        err = _rel(q[k], want)
        assert 1e-5 < err <= 8 * U, f"Q{k + 1}: relative error {err:.2e}, bound 8u = {8 * U:.2e}"
    _, _, scale, bias = sp.bounds()
    a = bias + t.to(D) * scale
    pre = mlp(ref.actor, b["obs"].to(D))
    want = policy(ref.actor, b["obs"].to(D), scale, bias)
    err = float((a - want).norm() / (pre * scale).norm())
    print(f"observed: Q {_rel(q[0], mlp(ref.q[0], xd)):.2e}, action {err:.2e}")
    assert 1e-5 < err <= 12 * U, f"action: error {err:.2e} of ||pre-tanh|| max_action, bound 12u = {12 * U:.2e}"


def _shadows_match(lrn) -> None:
    for group, (shadows, masters) in lrn._shadows.items():
        for sh, m in zip(shadows, masters):
            assert sh.dtype == td3.LOW
            assert torch.equal(sh, m.to(td3.LOW)), f"a {group} shadow is stale"


def _state(lrn) -> list[torch.Tensor]:
    s = lrn.state_dict()
    out = [v for k in ("actor", "actor_target", "critic", "critic_target") for v in s[k].values()]
    for k in ("actor_opt", "critic_opt"):
        out += [t for st in s[k]["state"].values() for t in (st["exp_avg"], st["exp_avg_sq"])]
    return out


def _equal(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(_state(a), _state(b)))


def test_bf16_k_updates_in_one_call_equal_k_calls_and_shadows_stay_fresh():
    sp = SMALL
    one, many = sp.learner(_cfg(sp), 4), sp.learner(_cfg(sp), 4)
    batch = make_batch(sp, 7, k=6)
    many.updates(batch)
    for j in range(6):
        one.updates({k: v[j:j + 1] for k, v in batch.items()})
    _shadows_match(many)
    assert many.total_it == one.total_it == 6
    assert _equal(one, many), "6 updates in one call differ from 6 calls: a refresh inside the loop is missing"


def test_bf16_sees_weights_written_between_calls():
    sp = SMALL
    cfg = _cfg(sp)
    a = sp.learner(cfg, 5)
    a.updates(make_batch(sp, 1, k=3))
    a.set_actor_flat(a.get_actor_flat() * 0.5)  # as a PSO step does
    b = sp.learner(cfg, 99)
    b.load_state_dict(a.state_dict())  # rebuilt: fresh shadows by construction
    batch = make_batch(sp, 2, k=3)
    a.updates(batch)
    b.updates(batch)
    assert _equal(a, b), "the update after set_actor_flat read stale bf16 actor weights"
    _shadows_match(a)


def test_bf16_release_critic_drops_its_shadows_and_float32_has_none():
    sp = SMALL
    lrn = sp.learner(_cfg(sp), 0)
    n_actor = len(lrn._shadows["actor"][0])
    assert n_actor == 6 and len(lrn._shadows["critic"][0]) == 4  # the critics' output layer has none
    lrn.release_critic()
    assert not lrn._shadows["critic"][0] and not lrn._shadows["targets"][0]
    f32 = sp.learner(replace(_cfg(sp), precision="float32"), 0)
    assert all(not dst for dst, _ in f32._shadows.values())
    assert all(t is p.detach() or t.data_ptr() == p.data_ptr()
               for (t, _), p in zip(f32._a, [m.weight for m in f32.actor.net if hasattr(m, "weight")]))


def test_bf16_is_refused_on_a_cpu_without_amx(monkeypatch):
    monkeypatch.delenv("TERL_BF16_ANY_CPU")
    monkeypatch.setattr(td3, "cpu_bf16_units", lambda: (False, "Test CPU (avx512_f)"))
    with pytest.raises(ValueError, match="AMX") as e:
        td3.resolve_precision("bf16", "cpu")
    assert "\n" not in str(e.value) and "float32" in str(e.value)
    assert td3.resolve_precision("auto", "cpu") == "float32"
    assert td3.resolve_precision("float32", "cpu") == "float32"
    monkeypatch.setattr(td3, "cpu_bf16_units", lambda: (True, "Test CPU (amx_bf16)"))
    assert td3.resolve_precision("auto", "cpu") == td3.resolve_precision("bf16", "cpu") == "bf16"
    with pytest.raises(ValueError, match="precision"):
        td3.resolve_precision("fp16", "cpu")


def test_the_probe_reads_this_cpu():
    td3.cpu_bf16_units.cache_clear()
    amx, what = td3.cpu_bf16_units()
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    if flags and not ("amx_bf16" in flags and "amx_tile" in flags):
        assert not amx  # the kernel does not offer AMX here: no fast bf16, whatever cpuid says
    assert isinstance(what, str) and what


def test_auto_precision_is_recorded_on_the_learner(monkeypatch):
    monkeypatch.setattr(td3, "cpu_bf16_units", lambda: (False, "Test CPU"))
    lrn = SMALL.learner(replace(_cfg(SMALL), precision="auto"), 0)
    assert lrn.precision == "float32" and not any(dst for dst, _ in lrn._shadows.values())
    batch = make_batch(SMALL, 3)
    ref = SMALL.learner(replace(_cfg(SMALL), precision="float32"), 0)
    lrn.updates(batch)
    ref.updates(batch)
    assert _equal(lrn, ref)
    np.testing.assert_equal(lrn.get_actor_flat(), ref.get_actor_flat())
