"""The registry from --algo name to method (terl_ray.algorithms.registry) agrees with the
names the config validates, and every population method has the interface's shape."""

import inspect

from terl_ray.algorithms import interface, registry
from terl_ray.core import config


def test_registry_names_are_the_configs():
    assert registry.names() == list(config.ALGOS)
    assert registry.population_methods() == list(config.GENERATION_ALGOS)
    assert registry.names(loop="rllib") == list(config.RLLIB_ALGOS)
    for name in registry.population_methods():
        assert registry.method(name).section == config.section_of(name)
        assert hasattr(config.RunConfig(), registry.method(name).section)


def test_the_cli_offers_what_it_runs():
    from terl_ray.run import build_parser

    (algo,) = [a for a in build_parser()._actions if a.dest == "algo"]
    assert list(algo.choices) == registry.names(cli=True) == ["terl", "td3", "erl", "cemrl", "pderl", "erl-re2"]


def _members(proto: type) -> set[str]:
    return {n for n in vars(proto) if not n.startswith("_")} | set(getattr(proto, "__annotations__", {}))


def test_population_methods_have_the_interface():
    for name in registry.population_methods():
        cls = registry.method(name).method_class()
        assert cls.name == name
        missing = {m for m in _members(interface.PopulationMethod) if not hasattr(cls, m)} - {"generation"}
        assert not missing, f"{cls.__name__} lacks {sorted(missing)}"
        assert "generation" in inspect.getsource(cls.__init__)
        for m in ("start", "run_generation"):
            assert list(inspect.signature(getattr(cls, m)).parameters) == ["self", "ops"]


def test_the_generation_loops_ops_have_the_interface():
    from terl_ray.loops.generations import Ops

    missing = {m for m in _members(interface.Ops) if not hasattr(Ops, m)}
    assert not missing, f"Ops lacks {sorted(missing)}"


def test_unknown_names_and_non_population_methods_say_the_choices():
    import pytest

    with pytest.raises(KeyError, match="choose one of terl, td3"):
        registry.method("nope")
    with pytest.raises(KeyError, match="not a population method"):
        registry.method("td3").method_class()
    assert not registry.runs_on("nope", "rllib") and registry.runs_on("sac", "rllib")
