"""One Ray session for every test that needs one: ray.init(num_cpus=2), never local_mode."""

import os

import pytest


@pytest.fixture(scope="session")
def ray_session():
    import ray

    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    # address="local": always a fresh Ray of our own, never a `ray start` cluster that a
    # bare ray.init() would join.
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


# ----------------------------------------------------------------------------- the two tiers
# `python -m pytest -q` (the README's test command, what CI runs) runs the default tier: every
# unit test, the float64 references, the replay checkers and one real run of each kind
# through Ray. Tests marked `slow` (learning checks, multi-node clusters, long fault drills,
# Tune grids, RLlib runs) run with `--all` (or any explicit `-m` expression).


def pytest_addoption(parser):
    parser.addoption("--all", action="store_true", default=False,
                     help="also run the tests marked slow (learning checks, clusters, long integration runs)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--all") or config.getoption("markexpr"):
        return
    slow = [item for item in items if item.get_closest_marker("slow") is not None]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if item.get_closest_marker("slow") is None]
        config._terl_slow_deselected = len(slow)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    n = getattr(config, "_terl_slow_deselected", 0)
    if n:
        terminalreporter.write_line(f"{n} slow tests not run (learning checks, clusters, long integration runs): "
                                    f"python -m pytest -q --all runs them too")
