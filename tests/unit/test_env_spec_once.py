"""A run resolves its environment once (check_env) and passes the EnvSpec down: the driver,
the coordinator service, the loop, the method, the population and every individual and
its two environments take it instead of re-deriving it from the env name."""

from __future__ import annotations

import sys

import pytest

from terl_ray.core import envs


@pytest.fixture
def counted_checks(monkeypatch):
    """Every module's ``check_env`` (imported by name) replaced by one that counts."""
    calls: list[str] = []
    original = envs.check_env

    def counting(env_id: str):
        calls.append(env_id)
        return original(env_id)

    import terl_ray.service.driver  # noqa: F401 - the modules of a run, so they are patched
    import terl_ray.loops.coordinator_service  # noqa: F401
    import terl_ray.algorithms.erl_re2.method  # noqa: F401

    for mod in list(sys.modules.values()):
        if getattr(mod, "check_env", None) is original:
            monkeypatch.setattr(mod, "check_env", counting)
    return calls


@pytest.mark.parametrize("algo,sets", [
    ("terl", {"terl.pop_size": 2}),
    ("erl-re2", {"erl_re2.pop_size": 2, "erl_re2.encoder_sizes": [16, 16], "erl_re2.critic_sizes": [16, 16],
                 "erl_re2.pevfa_sizes": [16, 16], "erl_re2.pr": 4, "erl_re2.train_min_buffer": 300,
                 "erl_re2.time_steps": 50}),
])
def test_a_run_checks_its_environment_once(tmp_path, counted_checks, algo, sets):
    from terl_ray.algorithms.config import run_config
    from terl_ray.service.driver import apply_algo, execute, prepare_new

    cfg = apply_algo(run_config({"env": "Pendulum-v1", "algo": algo, "total_steps": 600, "checkpoint_every": 0,
                                 "td3": {"learning_starts": 300, "hidden_sizes": [16, 16], "batch_size": 16},
                                 "terl": {"test_every": 600, "test_episodes": 1}}, **sets), False)
    prep = prepare_new(cfg, tmp_path / "run")
    assert counted_checks == ["Pendulum-v1"]  # the pre-flight check, before any work
    assert execute(prep, progress="off", local=True, quiet=True) is not None
    # ... and nothing below re-derived it: the loop, the method (ERL-Re2's reads act_dim), the
    # population, each individual and each of its two environments took the spec.
    assert counted_checks == ["Pendulum-v1"]


def test_without_a_spec_each_layer_still_resolves_it(counted_checks):
    # The layers keep working when built directly (tests, notebooks): then they resolve it.
    from terl_ray.algorithms.config import run_config
    from terl_ray.loops.individual import Individual

    ind = Individual(0, run_config({"env": "Pendulum-v1", "td3": {"hidden_sizes": [8]}}))
    assert counted_checks == ["Pendulum-v1"]  # the individual resolves it; its two environments take it
    envs.make_env("Pendulum-v1", 0)  # an environment made on its own checks its id
    assert counted_checks == ["Pendulum-v1"] * 2
    envs.make_env("Pendulum-v1", 0, spec=ind.spec)
    assert counted_checks == ["Pendulum-v1"] * 2
