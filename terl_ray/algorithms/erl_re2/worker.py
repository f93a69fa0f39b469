"""ERL-Re2's work on the RL agent's worker, which holds the shared encoder, the RL head,
the critic and the PeVFA (:class:`~terl_ray.algorithms.erl_re2.learner.ERLRe2Learner`):
the encoder and head as vectors, the PeVFA's bootstrap of short rollouts, and the update.
Mixed into the worker (:class:`terl_ray.loops.individual.Individual`)."""

from __future__ import annotations

import numpy as np

from terl_ray.algorithms.interface import Worker, busy


class ERLRe2Work:
    """ERL-Re2's verbs of a worker."""

    def re2_encoder(self: Worker) -> np.ndarray:
        """ERL-Re2: the shared encoder's parameters as one vector (the RL agent's)."""
        flat = self.learner.get_encoder()
        self._check_finite("encoder weights", flat)
        return flat

    def re2_head(self: Worker) -> np.ndarray:
        """ERL-Re2: this learner's (the RL agent's) linear head as one vector."""
        flat = self.learner.get_head()
        self._check_finite("actor weights", flat)
        return flat

    @busy
    def re2_bootstrap(self: Worker, obs: list[np.ndarray], heads: list[np.ndarray]) -> list[float]:
        """ERL-Re2: the PeVFA's bootstrap ``min(Q1, Q2)(s, pi(s), theta)`` of each short
        rollout's last state, for its head theta on the current encoder."""
        vals = self.learner.pevfa_values(np.asarray(obs, np.float32), np.asarray(heads, np.float32))
        self._check_finite("PeVFA value", vals)
        return [float(v) for v in vals]

    @busy
    def re2_train(self: Worker, num_updates: int, ea_heads: np.ndarray, evo_active: bool) -> int:
        """ERL-Re2: one ``TD3.train`` call of ``num_updates`` updates (PeVFA, critic, and on
        every other one the RL head and the shared encoder) on batches of
        ``erl_re2.batch_size`` from the shared buffer, the EA heads fixed."""
        heads = np.asarray(ea_heads, np.float32)
        self._check_finite("actor weights received", heads)
        done = 0
        for batches in self._sample_chunks(int(num_updates), self.cfg.erl_re2.batch_size):
            done += self.learner.updates(batches, done, heads, bool(evo_active))
            for name, v in self.learner.last_losses.items():
                self._check_finite(name, v)
            self._check_finite("actor weights", self.learner.get_actor_flat())
        self.updates_done += done
        return done


__all__ = ["ERLRe2Work"]
