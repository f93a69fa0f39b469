"""Every ``--algo`` name and what runs it: one table instead of if-chains.

Each :class:`Method` says which loop carries it out (``iterations``: TERL's iteration loop,
``terl_ray.loops.coordinator``; ``generations``: the generation loop,
``terl_ray.loops.generations``; ``rllib``: RLlib's driver, ``terl_ray.baselines.rllib``,
through Ray Tune only), the config section that holds its population, what it fixes in a
config, and, for a population method, its class (imported on first use).

The CLI's ``--algo`` choices, ``apply_algo``, the Tune grid runner, ``terl_ray.train``'s
sections, the generation loop and the config all read this table:
:mod:`terl_ray.algorithms.config` validates its names (``ALGOS``, ``GENERATION_ALGOS``,
``RLLIB_ALGOS`` are built from it), ``tests/unit/test_registry.py`` checks each validates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.interface import PopulationMethod

#: The loops a method can run on.
LOOPS = ("iterations", "generations", "rllib")


def _erl() -> type:
    from terl_ray.algorithms.erl import ERL

    return ERL


def _cemrl() -> type:
    from terl_ray.algorithms.cemrl import CEMRL

    return CEMRL


def _pderl() -> type:
    from terl_ray.algorithms.pderl import PDERL

    return PDERL


def _erl_re2() -> type:
    from terl_ray.algorithms.erl_re2 import ERLRe2

    return ERLRe2


@dataclass(frozen=True)
class Method:
    """One ``--algo`` name.

    Attributes:
        name: the ``--algo`` / ``algo:`` value.
        title: how tables and help name it.
        loop: 'iterations', 'generations' or 'rllib' (:data:`LOOPS`).
        section: the config section of its own settings (its ``pop_size`` for a
            population method); None for one that has none.
        fixed: dotted config fields the method always sets (the TD3 baseline: n = 1 and
            ratio 1.0, so it stays in stage 1).
        sequential_unless_given: runs ``schedule: sequential`` unless the user chose one.
        load: its :class:`~terl_ray.algorithms.interface.PopulationMethod` class (the
            generation loop's methods), imported on first use.
    """

    name: str
    title: str
    loop: str
    section: str | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    sequential_unless_given: bool = False
    load: Callable[[], type] | None = None

    @property
    def on_cli(self) -> bool:
        """``python -m terl_ray.run`` runs it (RLlib's baselines run through Tune only)."""
        return self.loop != "rllib"

    def method_class(self) -> "type[PopulationMethod]":
        if self.load is None:
            raise KeyError(f"{self.name!r} is not a population method: choose one of {', '.join(population_methods())}")
        return self.load()


#: The order of ``--algo``'s choices and of ``terl_ray.algorithms.config.ALGOS``.
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("terl", "TERL", "iterations", section="terl"),
    # One individual that always trains: n = 1, and ratio 1.0 keeps it in stage 1 (no stage
    # switch in its log), as the Tune grids do. With one individual there is nothing to
    # overlap: sequential (a test runs right after the episode that crossed its point).
    Method("td3", "TD3 (ours)", "iterations", fixed={"terl.pop_size": 1, "terl.ratio": 1.0},
           sequential_unless_given=True),
    Method("ppo", "PPO (RLlib)", "rllib", section="rllib"),
    Method("sac", "SAC (RLlib)", "rllib", section="rllib"),
    Method("erl", "ERL", "generations", section="erl", load=_erl),
    Method("cemrl", "CEM-RL", "generations", section="cemrl", load=_cemrl),
    Method("pderl", "PDERL", "generations", section="pderl", load=_pderl),
    Method("erl-re2", "ERL-Re2", "generations", section="erl_re2", load=_erl_re2),
)}


def method(name: str) -> Method:
    """The entry of ``name``; KeyError naming the choices for an unknown one."""
    try:
        return METHODS[name]
    except KeyError:
        raise KeyError(f"no method {name!r}: choose one of {', '.join(METHODS)}") from None


def names(loop: str | None = None, cli: bool | None = None) -> list[str]:
    """The names in table order, those of one ``loop`` or (``cli=True``) those
    ``python -m terl_ray.run`` runs."""
    return [m.name for m in METHODS.values()
            if (loop is None or m.loop == loop) and (cli is None or m.on_cli == cli)]


def population_methods() -> list[str]:
    """The generation loop's methods: erl, cemrl, pderl, erl-re2."""
    return names(loop="generations")


def runs_on(name: str, loop: str) -> bool:
    """Whether ``name`` (a known one, or any string: False) runs on ``loop``."""
    m = METHODS.get(name)
    return m is not None and m.loop == loop


def sections() -> list[str]:
    """The method sections of a config, in table order, each once (terl, rllib, erl, cemrl,
    pderl, erl_re2)."""
    return list(dict.fromkeys(m.section for m in METHODS.values() if m.section))


__all__ = ["LOOPS", "METHODS", "Method", "method", "names", "population_methods", "runs_on", "sections"]
