"""How every driver starts Ray (terl_ray.raystart.init_ray): the three cases of its rule,
with ray.init replaced by a recorder (no Ray is started here)."""

import pytest


@pytest.fixture()
def fake_ray(monkeypatch):
    import ray

    calls = []
    state = {"up": False}
    monkeypatch.setattr(ray, "is_initialized", lambda: state["up"])
    monkeypatch.setattr(ray, "init", lambda **kw: calls.append(kw))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    return calls, state


def test_no_address_starts_a_fresh_local_ray_of_num_cpus(fake_ray):
    from terl_ray.raystart import init_ray

    calls, _ = fake_ray
    init_ray(None, 3)
    assert calls == [{"address": "local", "num_cpus": 3, "include_dashboard": False, "log_to_driver": True}]


def test_an_address_or_ray_address_joins_that_cluster(fake_ray, monkeypatch):
    from terl_ray.raystart import init_ray

    calls, _ = fake_ray
    init_ray("ray://head:10001", 2)
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    init_ray(None, 2)
    init_ray("auto", 2)  # the flag wins over the environment
    assert [c["address"] for c in calls] == ["ray://head:10001", "10.0.0.1:6379", "auto"]
    assert all("num_cpus" not in c for c in calls)  # a cluster's size is its own


def test_a_ray_already_started_in_this_process_is_used_as_it_is(fake_ray, monkeypatch):
    from terl_ray.raystart import init_ray

    calls, state = fake_ray
    state["up"] = True
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    init_ray(None, 2)
    init_ray("auto", 4)
    assert calls == []


def test_every_driver_starts_ray_through_the_one_rule(fake_ray, monkeypatch, tmp_path):
    import terl_ray.baselines.rllib as rllib
    import terl_ray.raystart as raystart
    import terl_ray.service.driver as driver

    assert driver.init_ray is raystart.init_ray  # the run CLI, terl_ray.train and Tune
    # The RLlib CLI: its flags reach the rule, and the run starts only after it.
    calls, state = fake_ray
    order = []
    monkeypatch.setattr(rllib, "run_rllib", lambda *a, **kw: order.append(("run", list(calls))))
    assert rllib.main(["--algo", "sac", "--env", "Pendulum-v1", "--out", str(tmp_path / "r"),
                       "--num-cpus", "5", "--no-progress"]) == 0
    assert order == [("run", [{"address": "local", "num_cpus": 5, "include_dashboard": False,
                               "log_to_driver": True}])]
    calls.clear()
    order.clear()
    assert rllib.main(["--algo", "ppo", "--env", "Pendulum-v1", "--out", str(tmp_path / "r2"),
                       "--address", "auto", "--no-progress"]) == 0
    assert order == [("run", [{"address": "auto", "log_to_driver": True}])]
    # A Ray already started in this process (a notebook) is used as it is, not started again.
    calls.clear()
    order.clear()
    state["up"] = True
    assert rllib.main(["--algo", "sac", "--env", "Pendulum-v1", "--out", str(tmp_path / "r3"), "--no-progress"]) == 0
    assert order == [("run", [])]
