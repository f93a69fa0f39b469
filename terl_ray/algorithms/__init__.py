"""The methods as plain Python (no Ray), one package each, beside its paper.

- :mod:`.terl`: TERL, Algorithm 1's two-stage controller and PSO;
- :mod:`.erl`: ERL (TD3 variant), :class:`~.erl.ERL`;
- :mod:`.cemrl`: CEM-RL: the method, sepCEM (:mod:`.cemrl.operators`) and the gradient
  phase on the shared critic (:mod:`.cemrl.learner`, torch);
- :mod:`.pderl`: PDERL (TD3 variant): the method, its genetic memory and epoch plan
  (:mod:`.pderl.plan`) and its gradient-based operators (:mod:`.pderl.operators`, torch);
- :mod:`.erl_re2`: ERL-Re2: the method, its head operators (:mod:`.erl_re2.operators`) and
  its learner (:mod:`.erl_re2.learner`: shared encoder, heads, critic, PeVFA; torch);
- :mod:`.operators`: the ERL family's shared operators on flat weight vectors (layouts,
  ranking, selection, ERL's crossover, mutation and SSNE epoch);
- :mod:`.registry`: every ``--algo`` name and what runs it; :mod:`.interface`: the
  protocol every population method implements (``PopulationMethod``) and what it may ask
  of the population (``Ops``).

A method class decides each generation what is evaluated, who trains and for how long,
which operator makes which member, and returns the generation's record; the generation
loop :mod:`terl_ray.loops.generations` carries it out through the population interface
(in-process or on Ray), counts steps, tests, checkpoints and logs. TERL's controller is
driven by its own loop, ``terl_ray.loops.coordinator.Coordinator``. Nothing here imports
the loops (the import contracts in pyproject.toml).
"""

from __future__ import annotations

from terl_ray.algorithms.registry import METHODS, Method, method


def method_class(algo: str) -> type:
    """The population method class of ``algo`` ('erl', 'cemrl', 'pderl' or 'erl-re2')."""
    return method(algo).method_class()


__all__ = ["METHODS", "Method", "method", "method_class"]
