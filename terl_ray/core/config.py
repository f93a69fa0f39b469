"""Configuration machinery and the settings every method shares (core: knows no method).

A run's config is one frozen dataclass per concern, validated before any work starts:
this module holds the machinery (YAML and dict conversion, ``--set`` parsing, field help,
:class:`ConfigError`) and the sections every method runs on, TD3's learner
(:class:`TD3Config`) and the Ray resources (:class:`ResourceConfig`). Each method's own
section lives in its package (``terl_ray.algorithms.<method>.config``), and the whole run's
config, :class:`terl_ray.algorithms.config.RunConfig`, composes them. Defaults are the ones
fixed by ``TERL-SPEC.md`` (TD3 defaults from Fujimoto et al. 2018). Every field carries a
docstring underneath it; :func:`field_help` reads them for the CLI.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import textwrap
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Protocol

import yaml


class ConfigError(ValueError):
    """A configuration value is invalid. The message names the field and the fix."""


@dataclass(frozen=True)
class TD3Config:
    """TD3 learner settings (Fujimoto et al. 2018, sfujim/TD3 defaults)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and critics (ReLU MLPs)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin critics."""
    batch_size: int = 256
    """Transitions per gradient update."""
    discount: float = 0.99
    """Discount factor gamma of the TD target."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    policy_noise: float = 0.2
    """Std of target policy smoothing noise, as a fraction of max_action."""
    noise_clip: float = 0.5
    """Clip of target policy smoothing noise, as a fraction of max_action."""
    policy_delay: int = 2
    """Actor and target updates happen every policy_delay-th critic update."""
    buffer_capacity: int = 1_000_000
    """Capacity of the shared replay buffer, in transitions."""
    learning_starts: int = 10_000
    """Gradient updates start once the buffer holds this many transitions."""
    random_steps: int = 0
    """Total environment steps at the start taken with uniform random actions."""
    sample_chunk: int = 1_000
    """Most updates whose batches are fetched from the buffer in one call."""
    device: str = "cpu"
    """Torch device of the learners: 'cpu', 'cuda', 'cuda:1', or 'auto'."""
    torch_threads: int = 1
    """Torch intra-op threads per learner process (1 is fastest for 256-wide nets)."""
    precision: str = "float32"
    """Matrix products of the TD3 update: 'float32' (exact TD3; the default), 'bf16'
    (bfloat16 operands with float32 master weights, gradients, Adam state and critic output
    layer, so Q and the TD error are float32; needs a CPU with AMX, refused elsewhere, or a
    GPU), or 'auto' (bf16 on a CPU with AMX, float32 on any other CPU and on CUDA), resolved
    where the learner runs. Acting is float32 in all three. Not the default: bf16's learning
    parity with float32 at the study budget is not measured yet (docs/performance.md)."""
    cuda_graphs: bool = False
    """CUDA only (td3.device 'cuda', 'cuda:N', or 'auto' on a GPU machine): run each update as
    one CUDA-graph replay (captured once per batch size and step kind, Adam and targets
    inside) instead of launching its kernels one by one; the same maths as eager."""


@dataclass(frozen=True)
class ResourceConfig:
    """Ray resources of the population service."""

    cpus_per_individual: float | None = None
    """CPUs reserved per individual actor; None = cluster CPUs / pop_size, capped at 1."""
    gpus_per_individual: float = 0.0
    """GPUs per individual actor (fractional allowed); > 0 also needs td3.device != 'cpu'."""
    cpus_buffer: float = 0.0
    """CPUs reserved for the shared replay-buffer actor."""
    placement: str = "SPREAD"
    """Placement strategy of individuals over nodes: 'SPREAD' or 'PACK'."""
    stage2_threads: int | None = None
    """Torch threads of b in stage 2, where b is the only individual that trains (the
    others only run episodes). None = auto: under Ray, the CPUs the population's
    individuals hold on b's node, rounded, within [td3.torch_threads, 4]; in-process,
    td3.torch_threads. (At 256-wide layers 2 threads make an update ~1.5x faster.)"""


TD3_PRECISIONS = ("float32", "bf16", "auto")


class RunSettings(Protocol):
    """What core reads of a run's config (:class:`terl_ray.algorithms.config.RunConfig`
    has it all): the task, the budget, the seed, the learner, the resources and the
    checkpoint policy, and the population size whichever method it is."""

    env: str
    algo: str
    seed: int
    total_steps: int
    schedule: str
    checkpoint_every: int
    keep_checkpoints: int
    td3: TD3Config
    resources: ResourceConfig

    @property
    def population_size(self) -> int: ...

    @property
    def exploration_ratio(self) -> float: ...


def task_name(env: str) -> str:
    """'Hopper-v5' -> 'Hopper' (the key of the per-task tables)."""
    return env.split("-v")[0] if "-v" in env else env


def task_settings(section: Any, env: str, table: Mapping[str, Mapping[str, Any]],
                  other: Mapping[str, Any]) -> dict[str, Any]:
    """Every field of a method's ``section`` as a dict, the fields left at None filled from
    the per-task ``table`` (by :func:`task_name` of ``env``; ``other`` for an unlisted task)."""
    task = table.get(task_name(env), other)
    out = {f.name: getattr(section, f.name) for f in fields(section)}
    for k, v in task.items():
        if out[k] is None:
            out[k] = v
    return out


def fail(path: str, value: Any, fix: str) -> None:
    """Raise :class:`ConfigError` for field ``path`` holding ``value``, saying the ``fix``."""
    raise ConfigError(f"{path} = {value!r} is invalid: {fix}")


_fail = fail


def validate_td3(t: TD3Config) -> None:
    """Check the learner section (``td3.*``)."""
    if not t.hidden_sizes or any(int(h) < 1 for h in t.hidden_sizes):
        fail("td3.hidden_sizes", t.hidden_sizes, "give positive layer widths, e.g. [256, 256]")
    for name in ("actor_lr", "critic_lr"):
        if not getattr(t, name) > 0:
            fail(f"td3.{name}", getattr(t, name), "use a positive learning rate such as 3e-4")
    if t.batch_size < 1:
        fail("td3.batch_size", t.batch_size, "use a positive batch size such as 256")
    if not 0.0 <= t.discount <= 1.0:
        fail("td3.discount", t.discount, "use a value in [0, 1], e.g. 0.99")
    if not 0.0 < t.tau <= 1.0:
        fail("td3.tau", t.tau, "use a value in (0, 1], e.g. 0.005")
    for name in ("policy_noise", "noise_clip"):
        if getattr(t, name) < 0:
            fail(f"td3.{name}", getattr(t, name), "use a non-negative fraction of max_action")
    if t.policy_delay < 1:
        fail("td3.policy_delay", t.policy_delay, "use a positive integer, e.g. 2")
    if t.buffer_capacity < t.batch_size:
        fail("td3.buffer_capacity", t.buffer_capacity, "make it at least td3.batch_size")
    if t.learning_starts < 0:
        fail("td3.learning_starts", t.learning_starts, "use a non-negative step count")
    if t.learning_starts > t.buffer_capacity:
        fail("td3.learning_starts", t.learning_starts, "it cannot exceed td3.buffer_capacity")
    if t.random_steps < 0:
        fail("td3.random_steps", t.random_steps, "use a non-negative step count")
    if t.sample_chunk < 1:
        fail("td3.sample_chunk", t.sample_chunk, "use a positive number of updates")
    if not (t.device in ("cpu", "cuda", "auto") or t.device.startswith("cuda:")):
        fail("td3.device", t.device, "use 'cpu', 'cuda', 'cuda:N' or 'auto'")
    if t.torch_threads < 1:
        fail("td3.torch_threads", t.torch_threads, "use at least 1 thread")
    if t.precision not in TD3_PRECISIONS:
        fail("td3.precision", t.precision, f"choose one of {', '.join(map(repr, TD3_PRECISIONS))}")
    if not isinstance(t.cuda_graphs, bool):
        fail("td3.cuda_graphs", t.cuda_graphs, "use true or false")
    # 'auto' is resolved where the learner runs (a driver without a GPU may start workers
    # with one): the learner refuses cuda_graphs there if 'auto' turns out to be the CPU.
    if t.cuda_graphs and t.device == "cpu":
        fail("td3.cuda_graphs", t.cuda_graphs,
              f"it needs td3.device: cuda (or cuda:N, or auto on a GPU machine), not {t.device!r}; "
              "on the CPU set td3.cuda_graphs: false")


def validate_resources(r: ResourceConfig, t: TD3Config) -> None:
    """Check the resources section (``resources.*``; a GPU needs ``td3.device`` off the CPU)."""
    if r.cpus_per_individual is not None and r.cpus_per_individual <= 0:
        fail("resources.cpus_per_individual", r.cpus_per_individual, "use a positive CPU count or null for auto")
    if r.gpus_per_individual < 0:
        fail("resources.gpus_per_individual", r.gpus_per_individual, "use 0 or a positive (fractional) GPU count")
    if r.gpus_per_individual > 0 and t.device == "cpu":
        fail("td3.device", t.device, "set td3.device to 'cuda' or 'auto' when resources.gpus_per_individual > 0")
    if r.cpus_buffer < 0:
        fail("resources.cpus_buffer", r.cpus_buffer, "use a non-negative CPU count")
    if r.placement not in ("SPREAD", "PACK"):
        fail("resources.placement", r.placement, "choose 'SPREAD' or 'PACK'")
    if r.stage2_threads is not None and not (isinstance(r.stage2_threads, int) and 1 <= r.stage2_threads <= 256):
        fail("resources.stage2_threads", r.stage2_threads, "use a thread count >= 1, or null for auto")


# --------------------------------------------------------------------------- dict / YAML


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML/JSON-ready dict of a config dataclass (tuples become lists)."""

    def conv(v: Any) -> Any:
        if is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


def _coerce(path: str, ftype: Any, value: Any) -> Any:
    """Coerce a YAML scalar to the field's declared type, or fail with the field named."""
    tname = ftype if isinstance(ftype, str) else getattr(ftype, "__name__", str(ftype))
    if value is None:
        if "None" in tname:
            return None
        _fail(path, value, f"give a value of type {tname}")
    if tname.startswith("tuple"):
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, int) and not isinstance(x, bool) for x in value):
            _fail(path, value, "give a list of integers, e.g. [256, 256]")
        return tuple(int(x) for x in value)
    base = tname.replace(" | None", "").strip()
    if base == "int":
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            _fail(path, value, "give a whole number")
        return int(value)
    if base == "float":
        if isinstance(value, bool):
            _fail(path, value, "give a number, not true/false")
        try:
            out = float(value)  # YAML reads "3e-4" as a string
        except (TypeError, ValueError):
            _fail(path, value, "give a number")
        if not math.isfinite(out):
            _fail(path, value, "give a finite number")
        return out
    if base == "str":
        if not isinstance(value, str):
            _fail(path, value, "give a string")
        return value
    return value


def from_dict(cls: type, data: dict[str, Any] | None, path: str = "") -> Any:
    """Build a (nested) config dataclass from a dict; unknown keys are an error."""
    data = dict(data or {})
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a mapping of field names to values")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(
            f"unknown config field {where}{unknown[0]!s}: valid fields here are {', '.join(sorted(known))}"
        )
    kwargs = {}
    for name, value in data.items():
        f = known[name]
        sub = f"{path}.{name}" if path else name
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        if is_dataclass(default):
            if not isinstance(value, dict):
                raise ConfigError(f"{sub} must be a mapping, got {value!r}")
            kwargs[name] = from_dict(type(default), value, sub)
        else:
            kwargs[name] = _coerce(sub, f.type, value)
    return cls(**kwargs)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, with a clear error if the file is missing or unreadable."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"config file {str(p)!r} is a folder: give the path of a YAML file")
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist: check the path")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid YAML: {str(exc).splitlines()[0]}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r} is not a text file (not UTF-8): give a YAML file") from exc
    except OSError as exc:
        raise ConfigError(f"config file {str(p)!r} cannot be read ({exc.strerror or exc}): check its permissions") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r} must hold a mapping of field names to values")
    return data


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: values of ``override`` win, nested mappings merge."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` items as dotted overrides (each value read as YAML). Raises
    ConfigError for an item without ``=``."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item or not item.split("=", 1)[0].strip():
            raise ConfigError(f"--set {item!r} is invalid: write FIELD=VALUE, e.g. --set td3.batch_size=128")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = yaml.safe_load(v)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item!r}: the value is not valid YAML ({str(exc).splitlines()[0]}): "
                              "quote it, e.g. --set 'td3.hidden_sizes=[256, 256]'") from None
    return out


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Write ``value`` at the dotted field ``key`` (``td3.batch_size``) of a nested config
    dict, creating sections as needed. Raises ConfigError where a part of the path names
    a field that is not a section (``td3.batch_size.x``)."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{key} is invalid: {'.'.join(parts[:i + 1])} is a field, not a section of the config")
    node[parts[-1]] = value


def field_help(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass (used as CLI help)."""
    src = textwrap.dedent(inspect.getsource(cls))
    body = ast.parse(src).body[0].body  # type: ignore[attr-defined]
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(getattr(b, "value", None), ast.Constant):
            out[a.target.id] = str(b.value.value)  # type: ignore[union-attr]
    return out



__all__ = [
    "ConfigError",
    "ResourceConfig",
    "RunSettings",
    "TD3Config",
    "TD3_PRECISIONS",
    "fail",
    "field_help",
    "from_dict",
    "load_yaml",
    "merge",
    "parse_set",
    "replace",
    "set_dotted",
    "task_name",
    "task_settings",
    "to_dict",
    "validate_resources",
    "validate_td3",
]
