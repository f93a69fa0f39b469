"""ERL-Re2 (Hao et al., 2023): :class:`~.method.ERLRe2` (one generation: warm-up, full or
short fitness, the epoch on heads, injection), :mod:`.operators` (crossover and mutation
of linear heads, numpy), :mod:`.learner` (the shared encoder, heads, TD3 critic and PeVFA,
and their update; torch). Config section ``erl_re2``. The learner module is imported on
first use (it needs torch).
"""

from typing import Any

# Imported on first use: ``erl_re2.config`` is read by ``terl_ray.algorithms.config`` without
# loading the method (whose module reads ``RunConfig`` back from there).
_LAZY = {"ERLRe2": "method"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ERLRe2"]
