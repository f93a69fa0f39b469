"""CEM-RL (Pourchot & Sigaud, 2019), TD3: :class:`~.method.CEMRL` (one generation),
:mod:`.operators` (sepCEM's sample and refit), :mod:`.learner` (the gradient phase on the
shared critic, run inside the individual that holds it; torch). Config section ``cemrl``.
"""

from terl_ray.algorithms.lazy import lazy_getattr

# Imported on first use (terl_ray.algorithms.lazy): config.py is read without the method.
__getattr__ = lazy_getattr(__name__, {"CRITIC_HOLDER": "method", "CEMRL": "method"})

__all__ = ["CEMRL", "CRITIC_HOLDER"]
