"""CEM-RL (Pourchot & Sigaud, 2019), TD3: :class:`~.method.CEMRL` (one generation),
:mod:`.operators` (sepCEM's sample and refit), :mod:`.learner` (the gradient phase on the
shared critic, run inside the individual that holds it; torch). Config section ``cemrl``.
"""

from typing import Any

# Imported on first use: ``cemrl.config`` is read by ``terl_ray.algorithms.config`` without
# loading the method (whose module reads ``RunConfig`` back from there).
_LAZY = {"CRITIC_HOLDER": "method", "CEMRL": "method"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["CEMRL", "CRITIC_HOLDER"]
