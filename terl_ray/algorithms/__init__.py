"""The methods as plain Python (no Ray): TERL, ERL, CEM-RL, PDERL and ERL-Re2.

- :mod:`.terl`: TERL, Algorithm 1's two-stage controller and PSO;
- :mod:`.operators`: the evolutionary operators as pure functions on flat weight vectors
  (ERL's SSNE selection, crossover, mutation and epoch; CEM-RL's sepCEM sample and refit);
- :mod:`.erl`: :class:`~.erl.ERL`, one generation of ERL (TD3 variant);
- :mod:`.cemrl`: :class:`~.cemrl.CEMRL`, one generation of CEM-RL (TD3);
- :mod:`.cemrl_learner`: CEM-RL's gradient phase on the shared critic (runs inside the
  individual that holds the critic; torch, through ``terl_ray.core.td3``);
- :mod:`.pderl`: :class:`~.pderl.PDERL`, one generation of PDERL (TD3 variant), with its
  gradient-based operators in :mod:`.pderl_operators` (torch; run on the members' workers);
- :mod:`.erl_re2`: :class:`~.erl_re2.ERLRe2`, one generation of ERL-Re2; its learner
  (shared encoder, heads, critic, PeVFA) is ``terl_ray.algorithms.erl_re2_learner``.

:mod:`.registry` maps every ``--algo`` name to its loop, config section and class;
:mod:`.interface` is the protocol every population method implements
(``PopulationMethod``) and what it may ask of the population (``Ops``).

A method class decides each generation what is evaluated, who trains and for how long,
which operator makes which member, and returns the generation's record; the generation
loop :mod:`terl_ray.loops.generations` carries it out through the coordinator's population
interface (in-process or on Ray), counts steps, tests, checkpoints and logs.
TERL's controller is driven by its own loop, ``terl_ray.loops.coordinator.Coordinator``.
"""

from __future__ import annotations

from terl_ray.algorithms.registry import METHODS, Method, method


def method_class(algo: str) -> type:
    """The population method class of ``algo`` ('erl', 'cemrl', 'pderl' or 'erl-re2')."""
    return method(algo).method_class()


__all__ = ["METHODS", "Method", "method", "method_class"]
