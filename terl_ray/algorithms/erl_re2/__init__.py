"""ERL-Re2 (Hao et al., 2023): :class:`~.method.ERLRe2` (one generation: warm-up, full or
short fitness, the epoch on heads, injection), :mod:`.operators` (crossover and mutation
of linear heads, numpy), :mod:`.learner` (the shared encoder, heads, TD3 critic and PeVFA,
and their update; torch). Config section ``erl_re2``. The learner module is imported on
first use (it needs torch).
"""

from terl_ray.algorithms.lazy import lazy_getattr

# Imported on first use (terl_ray.algorithms.lazy): config.py is read without the method.
__getattr__ = lazy_getattr(__name__, {"ERLRe2": "method"})

__all__ = ["ERLRe2"]
