"""Config defaults (TERL-SPEC.md), validation messages, YAML round trips, field help."""

from __future__ import annotations

from dataclasses import fields, is_dataclass

import pytest
import yaml

from terl_ray.algorithms.config import PSOConfig, RunConfig, TERLConfig, run_config, validate
from terl_ray.core.config import ConfigError, ResourceConfig, TD3Config, field_help, from_dict, load_yaml, merge, replace, to_dict


def test_defaults_match_the_spec():
    cfg = RunConfig()
    g, p, t = cfg.terl, cfg.pso, cfg.td3
    assert g.pop_size == 5 and g.ratio == 0.25 and g.sigma == 0.1
    assert g.test_every == 5_000 and g.test_episodes == 5
    assert (p.w, p.c1, p.c2) == (0.0, 1.0, 1.0)
    assert (p.interval_stage1, p.interval_stage2) == (10_000, 1_000)
    assert t.hidden_sizes == (256, 256)
    assert t.actor_lr == t.critic_lr == 3e-4
    assert t.batch_size == 256 and t.discount == 0.99 and t.tau == 0.005
    assert t.policy_noise == 0.2 and t.noise_clip == 0.5 and t.policy_delay == 2
    assert t.buffer_capacity == 1_000_000 and t.learning_starts == 10_000 and t.random_steps == 0
    assert validate(cfg) is cfg


def test_configs_are_frozen():
    with pytest.raises(Exception):
        RunConfig().terl.pop_size = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    "override,field",
    [
        ({"terl.ratio": 1.5}, "terl.ratio"),
        ({"terl.ratio": -0.1}, "terl.ratio"),
        ({"terl.pop_size": 0}, "terl.pop_size"),
        ({"total_steps": 0}, "total_steps"),
        ({"schedule": "async"}, "schedule"),
        ({"algo": "dqn"}, "algo"),
        ({"td3.discount": 1.5}, "td3.discount"),
        ({"td3.tau": 0.0}, "td3.tau"),
        ({"td3.batch_size": 0}, "td3.batch_size"),
        ({"td3.hidden_sizes": [256, 0]}, "td3.hidden_sizes"),
        ({"td3.actor_lr": 0.0}, "td3.actor_lr"),
        ({"td3.policy_delay": 0}, "td3.policy_delay"),
        ({"td3.learning_starts": 2_000_000}, "td3.learning_starts"),
        ({"td3.device": "tpu"}, "td3.device"),
        ({"td3.cuda_graphs": True}, "td3.cuda_graphs"),  # the default device is the CPU
        ({"td3.cuda_graphs": "yes"}, "td3.cuda_graphs"),
        ({"pso.w": -1.0}, "pso.w"),
        ({"pso.c2": -1.0}, "pso.c2"),
        ({"pso.interval_stage2": 0}, "pso.interval_stage2"),
        ({"terl.sigma": -0.1}, "terl.sigma"),
        ({"terl.test_every": 0}, "terl.test_every"),
        ({"resources.placement": "RANDOM"}, "resources.placement"),
        ({"resources.stage2_threads": 0}, "resources.stage2_threads"),
        ({"resources.gpus_per_individual": 0.5}, "td3.device"),
        ({"keep_checkpoints": 0}, "keep_checkpoints"),
    ],
)
def test_validation_errors_name_the_field(override, field):
    with pytest.raises(ConfigError) as exc:
        run_config(**override)
    msg = str(exc.value)
    assert msg.startswith(f"{field} = "), msg
    assert "invalid" in msg and ":" in msg  # "<field> = <value> is invalid: <fix>"


def test_cuda_graphs_is_refused_on_the_cpu_in_one_line_naming_the_fix():
    with pytest.raises(ConfigError) as exc:
        run_config({"td3": {"cuda_graphs": True, "device": "cpu"}})
    msg = str(exc.value)
    assert "\n" not in msg and "td3.device: cuda" in msg and "td3.cuda_graphs: false" in msg, msg
    # A CUDA device, or 'auto' (resolved where the learner runs), passes validation;
    # the learner itself refuses 'auto' on a machine without CUDA (test_td3_gpu.py).
    for device in ("cuda", "cuda:1", "auto"):
        assert run_config({"td3": {"cuda_graphs": True, "device": device}}).td3.cuda_graphs is True
    assert RunConfig().td3.cuda_graphs is False


def test_validate_catches_a_bad_value_built_in_code():
    cfg = replace(RunConfig(), terl=replace(TERLConfig(), ratio=1.5))
    with pytest.raises(ConfigError, match=r"terl\.ratio = 1\.5 is invalid"):
        validate(cfg)


def test_edge_values_are_accepted():
    assert run_config(**{"terl.ratio": 0.0}).terl.ratio == 0.0
    assert run_config(**{"terl.ratio": 1.0}).terl.ratio == 1.0
    assert run_config(**{"terl.pop_size": 1}).terl.pop_size == 1
    assert run_config(**{"td3.learning_starts": 0}).td3.learning_starts == 0


def test_unknown_field_in_yaml_names_it(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("env: Hopper-v5\nterl:\n  popsize: 3\n")
    with pytest.raises(ConfigError, match=r"terl\.popsize") as exc:
        run_config(load_yaml(p))
    assert "pop_size" in str(exc.value)  # lists the valid fields
    p.write_text("totl_steps: 10\n")
    with pytest.raises(ConfigError, match="totl_steps"):
        run_config(load_yaml(p))


def test_wrong_types_name_the_field():
    with pytest.raises(ConfigError, match=r"terl\.pop_size"):
        run_config({"terl": {"pop_size": "five"}})
    with pytest.raises(ConfigError, match=r"td3\.hidden_sizes"):
        run_config({"td3": {"hidden_sizes": 256}})
    with pytest.raises(ConfigError, match="td3"):
        run_config({"td3": 3})
    with pytest.raises(ConfigError, match=r"terl\.ratio"):
        run_config({"terl": {"ratio": "high"}})


def test_yaml_strings_are_coerced():
    cfg = run_config({"td3": {"actor_lr": "1e-3", "hidden_sizes": [64, 64]}, "total_steps": 2e4})
    assert cfg.td3.actor_lr == 1e-3 and isinstance(cfg.td3.actor_lr, float)
    assert cfg.td3.hidden_sizes == (64, 64)
    assert cfg.total_steps == 20_000 and isinstance(cfg.total_steps, int)
    with pytest.raises(ConfigError, match="total_steps"):
        run_config({"total_steps": 1.5})


def test_bad_yaml_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("terl: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML") as exc:
        load_yaml(p)
    assert "bad.yaml" in str(exc.value)
    p.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_yaml(p)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist") as exc:
        load_yaml(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(exc.value)


def test_empty_yaml_is_defaults(tmp_path):
    p = tmp_path / "empty.yaml"
    p.write_text("")
    assert run_config(load_yaml(p)) == RunConfig()


def test_yaml_round_trip(tmp_path):
    cfg = run_config(
        {"env": "Hopper-v5", "td3": {"hidden_sizes": [64, 32], "actor_lr": 1e-3}},
        **{"terl.pop_size": 3, "terl.ratio": 0.5, "pso.w": 0.4, "resources.cpus_per_individual": 0.5,
           "seed": 7, "schedule": "sequential"},
    )
    d = to_dict(cfg)
    assert d["td3"]["hidden_sizes"] == [64, 32]  # tuples become lists
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    back = run_config(load_yaml(p))
    assert back == cfg
    assert from_dict(RunConfig, d) == cfg
    assert to_dict(back) == d


def test_to_dict_covers_every_field():
    def names(cls, prefix=""):
        out = set()
        for f in fields(cls):
            default = f.default_factory() if callable(f.default_factory) else f.default
            if is_dataclass(default):
                out |= names(type(default), f"{prefix}{f.name}.")
            else:
                out.add(prefix + f.name)
        return out

    def flat(d, prefix=""):
        out = set()
        for k, v in d.items():
            out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
        return out

    assert flat(to_dict(RunConfig())) == names(RunConfig)


def test_dotted_overrides_and_merge():
    cfg = run_config({"terl": {"pop_size": 4, "sigma": 0.2}}, **{"terl.pop_size": 2})
    assert cfg.terl.pop_size == 2 and cfg.terl.sigma == 0.2  # override wins, siblings kept
    m = merge({"a": {"b": 1, "c": 2}, "d": 3}, {"a": {"b": 5}, "e": 6})
    assert m == {"a": {"b": 5, "c": 2}, "d": 3, "e": 6}


@pytest.mark.parametrize("cls", [TD3Config, PSOConfig, TERLConfig, ResourceConfig, RunConfig])
def test_field_help_returns_every_docstring(cls):
    h = field_help(cls)
    assert set(h) == {f.name for f in fields(cls)}
    assert all(isinstance(v, str) and v.strip() for v in h.values())


def test_field_help_texts():
    assert field_help(TERLConfig)["pop_size"] == "Number of individuals n, each a full TD3 agent."
    assert field_help(TD3Config)["learning_starts"].startswith("Gradient updates start once the buffer holds")
    assert "gBest" in field_help(PSOConfig)["c2"]
