"""Population methods beside TERL, as plain Python (no Ray): ERL and CEM-RL.

- :mod:`.operators`: the evolutionary operators as pure functions on flat weight vectors
  (ERL's SSNE selection, crossover, mutation and epoch; CEM-RL's sepCEM sample and refit);
- :mod:`.erl`: :class:`~.erl.ERL`, one generation of ERL (TD3 variant);
- :mod:`.cemrl`: :class:`~.cemrl.CEMRL`, one generation of CEM-RL (TD3);
- :mod:`.cemrl_learner`: CEM-RL's gradient phase on the shared critic (runs inside the
  individual that holds the critic; torch, through ``terl_ray.td3``).

A method class decides each generation what is evaluated, who trains and for how long,
which operator makes which member, and returns the generation's record; the generation
loop :mod:`terl_ray.generations` carries it out through the coordinator's population
interface (in-process or on Ray), counts steps, tests, checkpoints and logs.
TERL itself (the two-stage controller and PSO) is in ``terl_ray.controller`` and
``terl_ray.pso``, driven by ``terl_ray.coordinator``.
"""

from __future__ import annotations

from typing import Any

METHODS = ("erl", "cemrl")


def method_class(algo: str) -> Any:
    """The method class of ``algo`` ('erl' or 'cemrl')."""
    if algo == "erl":
        from .erl import ERL

        return ERL
    if algo == "cemrl":
        from .cemrl import CEMRL

        return CEMRL
    raise KeyError(f"no population method {algo!r}: choose one of {', '.join(METHODS)}")


__all__ = ["METHODS", "method_class"]
