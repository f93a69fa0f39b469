"""ERL-Re2 (Hao et al., 2023): :class:`~.method.ERLRe2` (one generation: warm-up, full or
short fitness, the epoch on heads, injection), :mod:`.operators` (crossover and mutation
of linear heads, numpy), :mod:`.learner` (the shared encoder, heads, TD3 critic and PeVFA,
and their update; torch). Config section ``erl_re2``. The learner module is imported on
first use (it needs torch).
"""

from terl_ray.algorithms.erl_re2.method import ERLRe2

__all__ = ["ERLRe2"]
