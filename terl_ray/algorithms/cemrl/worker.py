"""CEM-RL's work on the worker that holds the shared critic: the gradient phase over the
members (:mod:`terl_ray.algorithms.cemrl.learner`). Mixed into the worker
(:class:`terl_ray.loops.individual.Individual`)."""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Worker, busy


class CEMRLWork:
    """CEM-RL's verbs of a worker."""

    @busy
    def train_shared_critic(self: Worker, members: list[np.ndarray], critic_steps: int, actor_steps: int) -> list[np.ndarray]:
        """CEM-RL's gradient phase on this individual, the holder of the shared critic: for
        each member in order, ``critic_steps`` critic updates then ``actor_steps`` actor
        updates from a fresh Adam (``terl_ray.algorithms.cemrl.learner``). Returns the
        trained members.

        Raises:
            NonFiniteError: a trained member or the critic is not finite.
        """
        from terl_ray.algorithms.cemrl.learner import train_members

        for x in members:
            self._check_finite("actor weights received", x)
        out, updates = train_members(self.learner, self._sample_chunks, members, critic_steps, actor_steps)
        for x in out:
            self._check_finite("actor weights", x)
        self._check_finite("critic weights", *[w.detach().cpu().numpy() for w in self.learner.critic.weights])
        self.updates_done += updates
        return out


__all__ = ["CEMRLWork"]
