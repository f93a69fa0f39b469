"""Errors that stop a run on purpose, with a sentence a user can act on.

No Ray here. Under Ray an exception raised inside an actor reaches the caller as a
``RayTaskError`` that is also an instance of the original class, so the coordinator and
the driver catch these by class wherever they were raised.
"""

from __future__ import annotations


class NonFiniteError(ArithmeticError):
    """A NaN or inf where it arose: a loss, a Q value, an action, a fitness, a weight.

    Raised before the value can spread: nothing non-finite enters the shared buffer, PSO
    or the stage-2 copy. The coordinator adds the step count and stops the run.

    Args:
        individual: the individual where it arose.
        quantity: what was non-finite, e.g. ``"critic_loss"``, ``"action"``, ``"actor weights"``.
    """

    def __init__(self, individual: int, quantity: str):
        super().__init__(individual, quantity)
        self.individual = int(individual)
        self.quantity = str(quantity)

    def __str__(self) -> str:
        return f"non-finite {self.quantity} in individual {self.individual}"


class BufferLostError(RuntimeError):
    """The shared replay-buffer actor died: the run stops; its last checkpoint is intact."""


class BudgetReached(Exception):
    """The run reached its budget inside a batch of rollouts (:meth:`terl_ray.loops.generations.Ops.rollouts`).

    Attributes:
        results: one entry per job of the batch, in job order: None for a job that
            played no episode, else its rollout result over the episodes it played
            (``fitness`` their mean, ``returns``, ``steps``, ``episode_steps``, the options'
            fields) with ``episodes`` (how many it played) and ``complete`` (all it was
            asked). Every job before the last one that played is complete.
        skipped: episodes of the batch that were not played.
    """

    def __init__(self, results: list[dict | None], skipped: int):
        super().__init__(f"the budget was reached with {skipped} episode(s) of the batch left")
        self.results = results
        self.skipped = int(skipped)
