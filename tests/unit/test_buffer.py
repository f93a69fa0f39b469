"""ReplayBuffer: ring wrap-around, bulk sampling, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from terl_ray.core.buffer import FIELDS, ReplayBuffer

OBS, ACT = 3, 2


def episode(start: int, n: int, terminated: bool = False) -> dict[str, np.ndarray]:
    """Transitions numbered start..start+n-1: every field encodes its number."""
    k = np.arange(start, start + n, dtype=np.float32)
    term = np.zeros((n, 1), np.float32)
    if terminated:
        term[-1] = 1.0
    return {
        "obs": np.repeat(k[:, None], OBS, axis=1),
        "act": np.repeat(k[:, None], ACT, axis=1) + 0.5,
        "rew": k.copy(),  # 1-D on purpose: the buffer reshapes to (n, 1)
        "next_obs": np.repeat(k[:, None], OBS, axis=1) + 1,
        "term": term,
    }


def stored_ids(buf: ReplayBuffer) -> list[int]:
    return sorted(int(x) for x in buf.obs[: buf.size, 0])


def test_wrap_around_keeps_the_most_recent_transitions():
    buf = ReplayBuffer(OBS, ACT, capacity=10)
    assert buf.add_episode(episode(0, 4)) == 4
    assert (buf.ptr, buf.size) == (4, 4)
    buf.add_episode(episode(4, 4))
    assert (buf.ptr, buf.size) == (8, 8)
    buf.add_episode(episode(8, 5))  # 13 added: 0, 1, 2 are overwritten by 10, 11, 12
    assert (buf.ptr, buf.size, buf.total_added, len(buf)) == (3, 10, 13, 10)
    assert stored_ids(buf) == list(range(3, 13))
    # Slot j holds transition j for j >= 3 and j + 10 for j < 3.
    np.testing.assert_array_equal(buf.obs[:, 0], [10, 11, 12, 3, 4, 5, 6, 7, 8, 9])
    np.testing.assert_array_equal(buf.act[:, 1], np.array([10, 11, 12, 3, 4, 5, 6, 7, 8, 9]) + 0.5)
    np.testing.assert_array_equal(buf.next_obs[:, 2], np.array([10, 11, 12, 3, 4, 5, 6, 7, 8, 9]) + 1)
    np.testing.assert_array_equal(buf.rew[:, 0], buf.obs[:, 0])
    buf.add_episode(episode(13, 7))  # ptr 3 -> 10 -> 0
    assert (buf.ptr, buf.size) == (0, 10)
    assert stored_ids(buf) == list(range(10, 20))


def test_episode_longer_than_capacity_keeps_its_tail():
    buf = ReplayBuffer(OBS, ACT, capacity=5)
    buf.add_episode(episode(0, 2))
    buf.add_episode(episode(100, 12, terminated=True))
    assert buf.size == 5 and buf.total_added == 14  # all 14 offered, 5 kept
    assert stored_ids(buf) == list(range(107, 112))
    # Ring order is preserved: reading from ptr onwards gives oldest to newest.
    order = np.roll(buf.obs[:, 0], -buf.ptr)
    np.testing.assert_array_equal(order, np.arange(107, 112))
    # The terminal flag of the last transition survives.
    assert buf.term[(buf.ptr - 1) % 5, 0] == 1.0 and buf.term.sum() == 1.0


def test_empty_episode_is_a_no_op():
    buf = ReplayBuffer(OBS, ACT, capacity=5)
    assert buf.add_episode(episode(0, 0)) == 0
    assert (buf.ptr, buf.size, buf.total_added) == (0, 0, 0)


def test_term_stored_as_given():
    buf = ReplayBuffer(OBS, ACT, capacity=20)
    ep = episode(0, 6)
    ep["term"] = np.array([[0], [1], [0], [0], [1], [0]], np.float32)  # whatever the caller says
    buf.add_episode(ep)
    buf.add_episode(episode(6, 3, terminated=False))  # truncated: no terminal flag at all
    np.testing.assert_array_equal(buf.term[:9, 0], [0, 1, 0, 0, 1, 0, 0, 0, 0])
    assert buf.term.dtype == np.float32


def test_sample_many_shapes_and_dtypes():
    buf = ReplayBuffer(OBS, ACT, capacity=50)
    buf.add_episode(episode(0, 30))
    b = buf.sample_many(4, 7, seed=1)
    assert set(b) == set(FIELDS)
    assert b["obs"].shape == (4, 7, OBS) and b["next_obs"].shape == (4, 7, OBS)
    assert b["act"].shape == (4, 7, ACT)
    assert b["rew"].shape == (4, 7, 1) and b["term"].shape == (4, 7, 1)
    assert all(v.dtype == np.float32 for v in b.values())
    # Rows stay transitions: every field of a sampled row is the same transition.
    ids = b["obs"][..., 0]
    np.testing.assert_array_equal(b["act"][..., 0], ids + 0.5)
    np.testing.assert_array_equal(b["next_obs"][..., 1], ids + 1)
    np.testing.assert_array_equal(b["rew"][..., 0], ids)


def test_samples_only_from_the_filled_part():
    buf = ReplayBuffer(OBS, ACT, capacity=1000)
    buf.add_episode(episode(1, 6))  # ids 1..6; unfilled slots hold 0
    ids = buf.sample_many(50, 64, seed=0)["obs"][..., 0]
    assert ids.min() >= 1 and ids.max() <= 6
    assert set(np.unique(ids)) == {1, 2, 3, 4, 5, 6}  # 3200 draws: every stored one appears


def test_samples_cover_the_whole_ring_once_full():
    buf = ReplayBuffer(OBS, ACT, capacity=8)
    buf.add_episode(episode(0, 13))  # > capacity, ring full
    ids = buf.sample_many(20, 50, seed=3)["obs"][..., 0]
    assert set(np.unique(ids)) == set(range(5, 13))


def test_same_seed_same_batches_different_seed_different():
    buf = ReplayBuffer(OBS, ACT, capacity=100)
    buf.add_episode(episode(0, 100))
    a = buf.sample_many(3, 16, seed=42)
    b = buf.sample_many(3, 16, seed=42)
    c = buf.sample_many(3, 16, seed=43)
    for k in FIELDS:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["obs"], c["obs"])
    # The batch is independent of any other RNG (global numpy state).
    np.random.seed(0)
    d = buf.sample_many(3, 16, seed=42)
    np.testing.assert_array_equal(a["obs"], d["obs"])


def test_sample_many_batches_are_copies():
    buf = ReplayBuffer(OBS, ACT, capacity=10)
    buf.add_episode(episode(0, 10))
    b = buf.sample_many(1, 4, seed=0)
    b["obs"][:] = -1
    assert buf.obs.min() >= 0


def test_sample_from_empty_raises():
    with pytest.raises(ValueError):
        ReplayBuffer(OBS, ACT, capacity=10).sample_many(1, 1, seed=0)


def test_bad_capacity_raises():
    with pytest.raises(ValueError):
        ReplayBuffer(OBS, ACT, capacity=0)


def _assert_same(a: ReplayBuffer, b: ReplayBuffer) -> None:
    assert (a.ptr, a.size, a.total_added, a.capacity) == (b.ptr, b.size, b.total_added, b.capacity)
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(a, k)[: a.size], getattr(b, k)[: b.size])
    for seed in (0, 1):
        x, y = a.sample_many(2, 9, seed), b.sample_many(2, 9, seed)
        for k in FIELDS:
            np.testing.assert_array_equal(x[k], y[k])


@pytest.mark.parametrize("n_added", [7, 23])  # partly filled, wrapped
def test_state_round_trip(n_added):
    a = ReplayBuffer(OBS, ACT, capacity=10)
    a.add_episode(episode(0, n_added, terminated=True))
    s = a.state()
    b = ReplayBuffer(OBS, ACT, capacity=10)
    b.load_state(s)
    _assert_same(a, b)
    # Both continue identically.
    a.add_episode(episode(100, 4))
    b.add_episode(episode(100, 4))
    _assert_same(a, b)
    # The state is a copy: later writes to a do not change it.
    assert s["obs"][:, 0].max() < 100


@pytest.mark.parametrize("n_added", [7, 23])
def test_save_load_round_trip(tmp_path, n_added):
    a = ReplayBuffer(OBS, ACT, capacity=10)
    a.add_episode(episode(0, n_added, terminated=True))
    path = tmp_path / "buf.npz"
    a.save(path)
    b = ReplayBuffer(OBS, ACT, capacity=10)
    b.add_episode(episode(500, 3))  # stale content is replaced
    b.load(path)
    _assert_same(a, b)
    a.add_episode(episode(100, 5))
    b.add_episode(episode(100, 5))
    _assert_same(a, b)


def test_load_state_refuses_other_capacity():
    a = ReplayBuffer(OBS, ACT, capacity=10)
    a.add_episode(episode(0, 3))
    with pytest.raises(ValueError, match="buffer_capacity"):
        ReplayBuffer(OBS, ACT, capacity=11).load_state(a.state())
