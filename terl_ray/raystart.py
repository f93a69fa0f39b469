"""Starting Ray for a driver: one rule for every entry point that starts it.

The run CLI, ``terl_ray.train``, the Tune CLI (through :mod:`terl_ray.service.driver`) and the
RLlib driver (:mod:`terl_ray.baselines.rllib`) all start Ray through :func:`init_ray`:

- a Ray already started in this process is used as it is (a notebook, the test suite);
- an address (``--address``, else ``RAY_ADDRESS``) joins that cluster, as ``ray job submit``
  does;
- otherwise a fresh local Ray of ``num_cpus`` CPUs, without the dashboard.
  ``address="local"`` makes it our own even when a ``ray start`` left a cluster running on
  this machine, which ``ray.init()`` would otherwise join through ``/tmp/ray``.
"""

from __future__ import annotations

import os


def cluster_address(address: str | None) -> str | None:
    """The cluster a driver joins: ``address`` (``--address``), else ``$RAY_ADDRESS``; None
    means :func:`init_ray` starts a local Ray (whose GPUs are this machine's)."""
    return address or os.environ.get("RAY_ADDRESS") or None


def init_ray(address: str | None, num_cpus: int) -> None:
    """Start (or join) Ray for this driver, by the rule in the module docstring."""
    import ray

    address = cluster_address(address)
    if ray.is_initialized():
        return
    if address:
        ray.init(address=address, log_to_driver=True)
    else:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=True)


def start_failure(exc: BaseException, fix: str = "retry, or pass --address of a running cluster") -> str:
    """The one line a driver prints when :func:`init_ray` raised: ``Ray did not start (<the
    exception's first line>): <fix>``; ``fix`` is what its user can do next (the CLIs' by
    default; ``train()`` names its own arguments)."""
    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    return f"Ray did not start ({first}): {fix}"


__all__ = ["cluster_address", "init_ray", "start_failure"]
