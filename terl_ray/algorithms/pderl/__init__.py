"""PDERL (Bodnar et al., 2020), TD3 variant: :class:`~.method.PDERL` (one generation),
:mod:`.plan` (the genetic memory and the epoch's plan, numpy), :mod:`.operators` (the
distillation crossover and the proximal mutation, torch; run on the members' workers).
Config section ``pderl``.
"""

from terl_ray.algorithms.lazy import lazy_getattr

# Imported on first use (terl_ray.algorithms.lazy): config.py is read without the method.
__getattr__ = lazy_getattr(__name__, {"PDERL": "method"})

__all__ = ["PDERL"]
