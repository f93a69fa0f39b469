"""CEM-RL's config section (``cemrl``): the authors' settings, their resolution and the
check."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from terl_ray.core.config import fail

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig


@dataclass(frozen=True)
class CEMRLConfig:
    """CEM-RL (Pourchot & Sigaud, ICLR 2019) with TD3 (algo 'cemrl'; ignored otherwise).

    Defaults are the authors' (``apourchot/CEM-RL``): ``es_grad.py``'s argument parser
    (the paper's runs: ``python es_grad.py --env ENV --use_td3``, README) and ``ES.py``
    class ``sepCEM`` (``tau = 0.95`` is hard-coded there). The code has no per-task table.
    """

    pop_size: int = 10
    """Members sampled per generation (es_grad.py --pop_size 10)."""
    n_grad: int | None = None
    """Members trained by TD3 gradient steps each generation, the first n_grad samples
    (es_grad.py --n_grad 5). None = pop_size // 2 (5 at the default size)."""
    parents: int | None = None
    """Elites the distribution is refit on (es_grad.py passes parents = pop_size // 2).
    None = pop_size // 2."""
    sigma_init: float = 1e-3
    """Initial variance of every weight, cov = sigma_init (es_grad.py --sigma_init 1e-3;
    sepCEM uses it as the variance, not the std)."""
    damp: float = 1e-3
    """Initial noise added to the refit variance (es_grad.py --damp 1e-3)."""
    damp_limit: float = 1e-5
    """Limit the noise decays to (es_grad.py --damp_limit 1e-5)."""
    damp_tau: float = 0.95
    """Decay of the noise per generation: damp = tau damp + (1 - tau) damp_limit (sepCEM.tau)."""
    elitism: bool = False
    """The last sample is replaced by the previous generation's best member (es_grad.py
    --elitism, off by default)."""
    antithetic: bool | None = None
    """Antithetic sampling (pairs mu +- eps). None = on for an even pop_size, as es_grad.py
    passes antithetic = not pop_size % 2."""
    n_episodes: int = 1
    """Noise-free episodes per fitness evaluation (es_grad.py --n_episodes 1)."""


def cemrl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every CEM-RL setting of a run, the None defaults resolved."""
    c = cfg.cemrl
    out = {f.name: getattr(c, f.name) for f in fields(c)}
    half = c.pop_size // 2
    out["n_grad"] = half if c.n_grad is None else c.n_grad
    out["parents"] = half if c.parents is None else c.parents
    out["antithetic"] = (c.pop_size % 2 == 0) if c.antithetic is None else c.antithetic
    return out


def validate_cemrl(c: CEMRLConfig) -> None:
    if c.pop_size < 2:
        fail("cemrl.pop_size", c.pop_size, "use at least 2 members (authors: 10)")
    if c.n_grad is not None and not 0 <= c.n_grad <= c.pop_size:
        fail("cemrl.n_grad", c.n_grad, "use 0..pop_size members trained by gradient steps, or null for pop_size // 2")
    if c.parents is not None and not 1 <= c.parents <= c.pop_size:
        fail("cemrl.parents", c.parents, "use 1..pop_size elites, or null for pop_size // 2")
    if c.parents is None and c.pop_size // 2 < 1:
        fail("cemrl.pop_size", c.pop_size, "use at least 2 members, so pop_size // 2 parents exist")
    if not c.sigma_init > 0:
        fail("cemrl.sigma_init", c.sigma_init, "use a positive initial variance (authors: 1e-3)")
    for name in ("damp", "damp_limit"):
        if getattr(c, name) < 0:
            fail(f"cemrl.{name}", getattr(c, name), "use a non-negative noise (authors: 1e-3, 1e-5)")
    if not 0.0 <= c.damp_tau <= 1.0:
        fail("cemrl.damp_tau", c.damp_tau, "use a decay in [0, 1] (authors: 0.95)")
    for name in ("elitism", "antithetic"):
        v = getattr(c, name)
        if not (isinstance(v, bool) or (v is None and name == "antithetic")):
            fail(f"cemrl.{name}", v, "use true or false" + (", or null for auto" if name == "antithetic" else ""))
    if c.antithetic and c.pop_size % 2:
        fail("cemrl.antithetic", c.antithetic, "antithetic sampling needs an even cemrl.pop_size (or set it false)")
    if c.n_episodes < 1:
        fail("cemrl.n_episodes", c.n_episodes, "use at least 1 episode per evaluation")



__all__ = ["CEMRLConfig", "cemrl_settings", "validate_cemrl"]
