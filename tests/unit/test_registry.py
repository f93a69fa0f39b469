"""The registry from --algo name to method (terl_ray.algorithms.registry) is what the
config validates, every section it names is a config section, and every population method
has the interface's shape."""

import inspect

from terl_ray.algorithms import interface, registry
import pytest

from terl_ray.algorithms import config
from terl_ray.core.config import ConfigError


def test_registry_names_are_the_configs():
    assert registry.names() == list(config.ALGOS)
    assert registry.population_methods() == list(config.GENERATION_ALGOS)
    assert registry.names(loop="rllib") == list(config.RLLIB_ALGOS)
    for name in registry.names():
        config.run_config(algo=name)  # every registered name validates...
        section = registry.method(name).section
        if section is not None:
            assert hasattr(config.RunConfig(), section)
    for name in registry.population_methods():
        assert registry.method(name).section == config.section_of(name)
        # ...and a run summary's pop_size is the method's own section's
        cfg = config.run_config(algo=name, **{f"{config.section_of(name)}.pop_size": 7})
        assert cfg.population_size == 7
    assert config.run_config(algo="terl", **{"terl.pop_size": 3}).population_size == 3
    with pytest.raises(ConfigError, match="algo = 'nope' is invalid: choose one of terl, td3"):
        config.run_config(algo="nope")  # ...and nothing else does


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
