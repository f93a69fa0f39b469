"""ERL (Khadka & Tumer, 2018), TD3 variant: :class:`~.method.ERL`, one generation as plain
Python. Its operators (SSNE's selection, crossover, mutation and epoch) are the ERL family's
shared ones, :mod:`terl_ray.algorithms.operators`; its learner is core's TD3 (or the
authors' actor, ``erl.actor: authors``, :mod:`terl_ray.algorithms.erl.actor`); its config
section is ``erl`` (``ERLConfig``, ``erl_settings``).
"""

from terl_ray.algorithms.lazy import lazy_getattr

# Imported on first use (terl_ray.algorithms.lazy): config.py is read without the method.
__getattr__ = lazy_getattr(__name__, {"ERL": "method"})

__all__ = ["ERL"]
