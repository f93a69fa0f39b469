"""The default tier and the slow one (see tests/conftest.py): a parametrized test keeps one
case in the default tier, its other cases run with ``--all``."""

from __future__ import annotations

import pytest


def one_fast(values, fast):
    """``values`` for ``parametrize`` / fixture ``params``: ``fast`` in the default tier, the
    rest marked slow. Names the fast value wrongly: an error at collection, not a silent
    all-slow parametrization."""
    values = list(values)
    if fast not in values:
        raise ValueError(f"{fast!r} is not one of {values}")
    def slow(v):  # a tuple is one case of several arguments
        return pytest.param(*v, marks=pytest.mark.slow) if isinstance(v, tuple) else pytest.param(v, marks=pytest.mark.slow)

    return [v if v == fast else slow(v) for v in values]
