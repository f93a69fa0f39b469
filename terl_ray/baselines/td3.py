"""TD3 (ours): the single-agent TD3 baseline on TERL's own code.

This is **not** a second TD3 implementation. A TD3 run is TERL's coordinator
(:class:`terl_ray.loops.coordinator.Coordinator`) with a population of one, so it runs exactly
the code a TERL individual runs: :class:`terl_ray.loops.individual.Individual` (one noisy
episode, sigma = ``terl.sigma``), :class:`terl_ray.core.buffer.ReplayBuffer` and
:class:`terl_ray.core.td3.TD3Learner` (then as many gradient updates as the episode took
steps), tested every ``terl.test_every`` of its own steps with ``terl.test_episodes``
noise-free episodes on a separate test environment (TERL-SPEC.md, "Reported performance").

What :func:`td3_config` fixes, and why:

- ``terl.pop_size = 1``: one agent.
- ``terl.ratio = 1.0``: stage 1 throughout, so the one individual trains on its own
  episodes and every test record says stage 1 (with n = 1 the stage-2 rule, "only b
  trains", would train the same individual anyway).
- PSO: with one individual there is no other particle; the coordinator skips PSO
  entirely (no ``pso`` event) when ``pop_size == 1``.
- ``schedule = sequential`` unless given: with one individual the parallel schedule has
  nothing to overlap, and it would run a test that fell due after the first episode of an
  iteration only after the second one. Sequential tests exactly when the test falls due.

Entry points:

- ``python -m terl_ray.run --algo td3 ...`` (the CLI: pop_size 1, otherwise the flags as given);
- ``python -m terl_ray.baselines.td3 ...``: the same CLI and flags, with the defaults
  above (ratio 1.0, sequential) applied to flags you did not give;
- a Tune grid with ``algo: td3`` (``tune_configs/baselines_*.yaml``; the grid loader sets
  pop_size 1 and ratio 1.0);
- :func:`td3_config` / :func:`run_td3_local` from Python (no Ray).
"""

from __future__ import annotations

import sys
from typing import Any

from terl_ray.algorithms.registry import method
from terl_ray.algorithms.config import RunConfig, run_config
from terl_ray.core.config import to_dict

#: The fields :func:`td3_config` always sets (the registry's td3 entry, and the algo).
TD3_FIXED: dict[str, Any] = {"algo": "td3", **method("td3").fixed}


def td3_config(data: dict[str, Any] | RunConfig | None = None, **overrides: Any) -> RunConfig:
    """A validated TD3-baseline config: ``data`` (a dict or RunConfig) plus dotted
    ``overrides``, then :data:`TD3_FIXED`. The schedule is ``sequential`` unless ``data``
    or ``overrides`` give one (a RunConfig keeps its own)."""
    base = to_dict(data) if isinstance(data, RunConfig) else dict(data or {})
    if "schedule" not in base and "schedule" not in overrides:  # a RunConfig always has one
        overrides = {**overrides, "schedule": "sequential"}
    return run_config(base, **{**overrides, **TD3_FIXED})


def run_td3_local(cfg: RunConfig):
    """Run the TD3 baseline fully in this process (no Ray); returns (coordinator, events).

    The same code path as ``terl_ray.loops.coordinator.run_local`` for TERL, on a one-individual
    config from :func:`td3_config`.
    """
    from terl_ray.loops.coordinator import run_local

    return run_local(td3_config(cfg))


def main(argv: list[str] | None = None) -> int:
    """``python -m terl_ray.baselines.td3 [terl_ray.run flags]``."""
    from terl_ray import run

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--resume" not in argv:  # a resumed run keeps its own config
        args = run.build_parser().parse_args(argv)
        if args.algo not in (None, "td3"):
            print(f"error: --algo {args.algo}: this entry point runs the td3 baseline only", file=sys.stderr)
            return 2
        from terl_ray.core.config import ConfigError, load_yaml

        try:
            in_file = load_yaml(args.config) if args.config else {}
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        argv = ["--algo", "td3"] + argv
        if args.ratio is None and "ratio" not in (in_file.get("terl") or {}):
            argv += ["--ratio", "1.0"]
        if args.schedule is None and "schedule" not in in_file:
            argv += ["--schedule", "sequential"]
    return run.main(argv)


if __name__ == "__main__":
    sys.exit(main())
