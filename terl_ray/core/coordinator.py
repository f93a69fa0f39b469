"""Kept for ``benchmarks/kill_drill.py``, which imports :func:`list_checkpoints` from here.

TERL's loop moved to :mod:`terl_ray.loops.coordinator` (core knows no method); the
checkpoint folders every loop writes are :mod:`terl_ray.core.checkpoints`.
"""

from terl_ray.core.checkpoints import checkpoint_config, list_checkpoints

__all__ = ["checkpoint_config", "list_checkpoints"]
