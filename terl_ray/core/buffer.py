"""The shared replay buffer: a numpy ring that adds whole episodes and samples in bulk."""

from __future__ import annotations

from pathlib import Path

import numpy as np

FIELDS = ("obs", "act", "rew", "next_obs", "term")


class ReplayBuffer:
    """Fixed-capacity ring buffer of transitions (float32 arrays).

    ``term`` is 1.0 only where the episode *terminated*; a time-limit truncation
    stores 0.0 so the TD target still bootstraps there (TERL-SPEC, "Population and learner").
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int = 1_000_000):
        if capacity < 1:
            raise ValueError(f"buffer capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros((capacity, 1), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.term = np.zeros((capacity, 1), np.float32)
        self.ptr = 0
        self.size = 0
        self.total_added = 0
        # key -> (fitness, steps) of the episodes added under a key, most recent last; only
        # a retried call ever repeats a key, right after its first attempt, so a short
        # memory suffices (and a checkpoint need not keep it: keys after it are new).
        self._keys: dict = {}

    def __len__(self) -> int:
        return self.size

    def length(self) -> int:
        """Transitions held (a plain method, so a remote handle can call it)."""
        return self.size

    #: How many episode keys the buffer remembers.
    KEY_MEMORY = 4096

    def add_episode(self, episode: dict[str, np.ndarray], key=None, fitness: float = 0.0):
        """Append a whole episode (arrays with a leading time axis); returns the new size.

        Idempotent per ``key`` (any hashable; the coordinator's (iteration, slot)): an
        episode offered again under a key already added is dropped, and the call returns
        ``(fitness, steps)`` of the first one instead of the size, so a call retried
        after its individual was lost never duplicates data.
        """
        n = len(episode["rew"])
        if key is not None:
            key = tuple(key) if isinstance(key, list) else key
            if key in self._keys:
                return self._keys[key]
            self._keys[key] = (float(fitness), int(n))
            if len(self._keys) > self.KEY_MEMORY:
                del self._keys[next(iter(self._keys))]
        if n == 0:
            return self.size
        self.total_added += n  # every transition offered, including any dropped below
        if n > self.capacity:  # only the most recent `capacity` transitions can be kept
            episode = {k: np.asarray(v)[-self.capacity :] for k, v in episode.items()}
            n = self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        for k in FIELDS:
            arr = getattr(self, k)
            arr[idx] = np.asarray(episode[k], np.float32).reshape(n, arr.shape[1])
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))
        return self.size

    def sample_many(self, num_batches: int, batch_size: int, seed: int) -> dict[str, np.ndarray]:
        """``num_batches`` batches drawn uniformly with replacement, shape (k, B, dim).

        The generator is seeded by the caller, so the individual that trains owns the
        randomness of its batches whichever process holds the buffer.
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, self.size, size=(num_batches, batch_size))
        return {k: getattr(self, k)[idx] for k in FIELDS}

    # ----------------------------------------------------------------- checkpoints

    def state(self) -> dict[str, np.ndarray | int]:
        """The filled part of the buffer plus its pointers."""
        out: dict[str, np.ndarray | int] = {k: getattr(self, k)[: self.size].copy() for k in FIELDS}
        out.update(ptr=self.ptr, size=self.size, total_added=self.total_added, capacity=self.capacity)
        return out

    def load_state(self, state: dict) -> None:
        """Restore from :meth:`state` (capacity must match)."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"checkpoint buffer capacity {int(state['capacity'])} != configured {self.capacity}: "
                "resume with the same td3.buffer_capacity"
            )
        size = int(state["size"])
        for k in FIELDS:
            getattr(self, k)[:size] = state[k]
        self.ptr, self.size, self.total_added = int(state["ptr"]), size, int(state["total_added"])

    def save(self, path: str | Path) -> None:
        """Write the state as one ``.npz`` file."""
        np.savez(path, **{k: np.asarray(v) for k, v in self.state().items()})

    def load(self, path: str | Path) -> None:
        """Read a file written by :meth:`save`."""
        from terl_ray.core.checkpoints import load_npz

        self.load_state(load_npz(path))  # allow_pickle=False: no pickled object is read
