"""The one small interface every population method implements, and what it may ask of
the population.

A population method (ERL, CEM-RL, PDERL, ERL-Re2) is plain Python: each generation it
decides what is evaluated, who trains and for how long, which operator makes which
member, and returns the generation's record. The generation loop
(:class:`terl_ray.loops.generations.GenerationLoop`) carries that out through
:class:`Ops`, in this process or on Ray; the method never sees which.

Both are :class:`typing.Protocol` classes: a method class satisfies
:class:`PopulationMethod` by its shape (no base class), and
:class:`terl_ray.loops.generations.Ops` satisfies :class:`Ops`.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator, Protocol, Sequence, TypeVar

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig
    from terl_ray.core.envs import EnvSpec

#: One record of the event log (TERL-SPEC.md, "The event log").
Event = dict[str, Any]


class Ops(Protocol):
    """What a method may ask of the population during a generation. Every batch of calls
    is launched at once and then gathered (under Ray, calls on different individuals run
    at the same time)."""

    @property
    def t(self) -> int:
        """Environment steps of the run so far (all rollouts)."""
        ...

    def buffer_size(self) -> int:
        """Transitions in the shared buffer."""
        ...

    def rollout(self, individual: int, episodes: int, sigma: float = 0.0, actor: np.ndarray | None = None,
                **options: Any) -> dict:
        """One evaluation job (``Individual.rollout``'s options: ``keep_obs``,
        ``max_steps``, ``discount``, ``random_actions``), run by :meth:`rollouts`."""
        ...

    def rollouts(self, jobs: Sequence[dict]) -> list[dict]:
        """Run every job at once; their steps count toward t (the run's budget may cut the
        batch: ``BudgetReached``)."""
        ...

    def train(self, individual: int, updates: int) -> int:
        """``updates`` learner updates of ``individual`` on the shared buffer."""
        ...

    def get_actor(self, individual: int) -> np.ndarray: ...

    def get_actors(self, individuals: Iterable[int]) -> list[np.ndarray]: ...

    def call(self, individual: int, method: str, *args: Any) -> Any:
        """Any method of :class:`~terl_ray.loops.individual.Individual` on one individual."""
        ...

    def calls(self, calls: Sequence[tuple]) -> list[Any]:
        """Several calls ``(individual, method, *args)`` launched at once, then gathered."""
        ...

    def call_all(self, individuals: Iterable[int], method: str, *args: Any) -> list[Any]: ...


class PopulationMethod(Protocol):
    """A population method as the generation loop drives it.

    Constructed as ``cls(cfg, layout, spec)`` (``layout``: the shapes of the actor's
    tensors; ``spec``: the run's resolved :class:`~terl_ray.core.envs.EnvSpec`, or None);
    may also offer ``also_tested() -> [(what, individual)]``: more individuals the loop
    tests beside the deployed actor (ERL's and PDERL's RL agent).
    """

    #: Its ``--algo`` name.
    name: str
    #: Generations completed (0 before the first).
    generation: int

    @staticmethod
    def num_individuals(cfg: "RunConfig") -> int:
        """The individuals (workers) a run of this method needs."""
        ...

    def start(self, ops: Ops) -> list[Event]:
        """Once, before the first generation: its ``algorithm`` record (and any others)."""
        ...

    def run_generation(self, ops: Ops) -> Event:
        """One generation; returns its ``generation`` record."""
        ...

    def deployed(self) -> list[tuple[str, int, np.ndarray]]:
        """The actor(s) its tests run: ``(what, individual, flat actor)``."""
        ...

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Its checkpoint: JSON-able fields and named arrays."""
        ...

    def load_state(self, st: dict, arrays: dict[str, np.ndarray]) -> None: ...


class Worker(Protocol):
    """What a method's own work on a population member's worker may use (the mixins of
    :mod:`terl_ray.algorithms.workers`; :class:`terl_ray.loops.individual.Individual` has
    it all): the run's config and environment, the learner, the worker's generator, its
    update count and timing, and two helpers."""

    index: int
    cfg: "RunConfig"
    spec: "EnvSpec"
    learner: Any
    rng: np.random.Generator
    updates_done: int
    timing: dict[str, float]
    _depth: int

    def _check_finite(self, quantity: str, *values: Any) -> None:
        """Raise :class:`~terl_ray.core.errors.NonFiniteError` naming ``quantity`` if a
        value is NaN or infinite."""
        ...

    def _sample_chunks(self, num_updates: int, batch_size: int | None = None) -> Iterator[dict[str, np.ndarray]]:
        """Batches for ``num_updates`` updates from the shared buffer, ``td3.sample_chunk``
        at a time, seeded from the worker's generator."""
        ...


F = TypeVar("F", bound=Callable[..., Any])


def busy(fn: F) -> F:
    """Count the wall time of a worker's public verb in ``timing['busy_s']`` (outermost
    call only: a verb calling another is counted once)."""

    def wrapper(self, *args, **kwargs):
        if self._depth:
            return fn(self, *args, **kwargs)
        self._depth += 1
        t = time.perf_counter()
        try:
            return fn(self, *args, **kwargs)
        finally:
            self._depth -= 1
            self.timing["busy_s"] += time.perf_counter() - t

    wrapper.__name__, wrapper.__doc__ = fn.__name__, fn.__doc__
    return wrapper  # type: ignore[return-value]


__all__ = ["Event", "Ops", "PopulationMethod", "Worker", "busy"]
