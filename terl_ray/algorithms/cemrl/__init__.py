"""CEM-RL (Pourchot & Sigaud, 2019), TD3: :class:`~.method.CEMRL` (one generation),
:mod:`.operators` (sepCEM's sample and refit), :mod:`.learner` (the gradient phase on the
shared critic, run inside the individual that holds it; torch). Config section ``cemrl``.
"""

from terl_ray.algorithms.cemrl.method import CRITIC_HOLDER, CEMRL

__all__ = ["CEMRL", "CRITIC_HOLDER"]
