"""The shared replay buffer as a Ray actor.

In a module of its own that imports neither torch nor gymnasium, so the buffer's process
holds the buffer and Ray's worker, not a deep-learning stack (~200 MiB less per run).
"""

from __future__ import annotations

import ray

from terl_ray.core.buffer import ReplayBuffer
from terl_ray.core.procinfo import peak_rss_mib


class _BufferServer(ReplayBuffer):
    """The shared replay buffer, served from one actor."""

    def ping(self) -> int:
        return len(self)

    def peak_rss_mib(self) -> float:
        return peak_rss_mib()


BufferActor = ray.remote(_BufferServer)
