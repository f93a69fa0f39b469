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

from typing import TYPE_CHECKING, Any, Iterable, Protocol, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig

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

    Constructed as ``cls(cfg, layout)`` (``layout``: the shapes of the actor's tensors);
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


__all__ = ["Event", "Ops", "PopulationMethod"]
