"""The trained policy as a small file of its own, and the callable that plays it.

Every run folder gets (written by the coordinator, beside ``events.jsonl``):

    policy.pt        the deployed actor as of the last checkpoint: at the end of a run
                     the final actor (the one of the final test); at a stop, the actor at
                     the stop's checkpoint
    policy_best.pt   the deployed actor at the test with the highest return_mean so far

The deployed actor is what a method's tests run: TERL's (and TD3's) tested individual b,
ERL's and PDERL's champion, CEM-RL's mean actor, and ERL-Re2's better of its champion and
its RL agent in the last test (its champion between tests). Every method's actor is the
TD3 MLP (``arch`` "mlp") except ERL-Re2's, the shared encoder plus a linear head
(``arch`` "encoder_head", :mod:`terl_ray.algorithms.erl_re2.learner`), and ERL's / PDERL's with
``actor: authors``, the authors' 128-128 LayerNorm tanh actor (``arch`` "authors",
:class:`terl_ray.core.nets.AuthorsActor`).

A file is ``torch.save`` of plain data (ints, floats, strings, lists, a dict of float32
tensors), so ``torch.load(..., weights_only=True)`` reads it: no pickled code runs.
:func:`load_policy` gives the callable ``obs -> action`` (numpy in, numpy out).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: Which policy -> its file name in a run folder.
POLICY_FILES = {"final": "policy.pt", "best": "policy_best.pt"}

#: Written into every policy file of the TD3 MLP actor; :func:`load_policy` refuses
#: formats it does not know.
FORMAT = "terl_ray.core.policy/1"
#: ERL-Re2's encoder + head files: a format of their own, so that a terl_ray from before
#: them refuses such a file in one line instead of failing to load it as an MLP.
FORMAT_ENCODER_HEAD = "terl_ray.core.policy/2"
#: ERL's / PDERL's authors' actor (``actor: authors``, :class:`terl_ray.core.nets.AuthorsActor`): a
#: format of its own for the same reason.
FORMAT_AUTHORS = "terl_ray.core.policy/3"
FORMATS = (FORMAT, FORMAT_ENCODER_HEAD, FORMAT_AUTHORS)

#: The actor architectures a policy file may hold.
ARCHS = ("mlp", "encoder_head", "authors")


def actor_state_from_flat(flat: np.ndarray, obs_dim: int, act_dim: int,
                          hidden_sizes: Sequence[int]) -> dict[str, Any]:
    """The ``state_dict`` layout of :class:`terl_ray.core.td3.Actor` (``net.<2k>.weight``,
    ``net.<2k>.bias``) from the flat vector of ``TD3Learner.get_actor_flat``.

    Built from shapes alone, without constructing an ``Actor``: construction would draw
    from torch's global RNG, which an in-process run shares with its learners.
    """
    import torch

    dims = [int(obs_dim), *[int(h) for h in hidden_sizes], int(act_dim)]
    flat = np.asarray(flat, np.float32)
    need = sum(b * a + b for a, b in zip(dims, dims[1:]))
    if flat.shape != (need,):
        raise ValueError(f"actor vector has shape {flat.shape}, expected ({need},) for layers {dims}")
    out: dict[str, Any] = {}
    i = 0
    for k, (a, b) in enumerate(zip(dims, dims[1:])):  # parameters() order: weight, bias per Linear
        out[f"net.{2 * k}.weight"] = torch.tensor(flat[i:i + a * b].reshape(b, a))
        i += a * b
        out[f"net.{2 * k}.bias"] = torch.tensor(flat[i:i + b])
        i += b
    return out


def encoder_head_actor(obs_dim: int, act_dim: int, encoder_sizes: Sequence[int], layer_norm: bool,
                       scale: np.ndarray, bias: np.ndarray):
    """ERL-Re2's policy as a module: the shared state encoder, then a linear head, tanh,
    scaled to the action box (what ``ERLRe2Learner.act`` computes)."""
    import torch
    from torch import nn

    from terl_ray.core.nets import Encoder

    if len(encoder_sizes) == 0:
        raise ValueError("an encoder_head policy needs at least one encoder layer (hidden_sizes is empty)")

    class _Module(nn.Module):
        def __init__(self):
            super().__init__()
            self.encoder = Encoder(int(obs_dim), [int(h) for h in encoder_sizes], bool(layer_norm))
            self.head = nn.Linear(int(encoder_sizes[-1]), int(act_dim))
            self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
            self.register_buffer("bias", torch.as_tensor(bias, dtype=torch.float32))

        def forward(self, obs):
            return torch.tanh(self.head(self.encoder(obs))) * self.scale + self.bias

    # Construction draws initial weights: from a forked RNG (the caller's stays as it was).
    with torch.random.fork_rng(devices=[]):
        return _Module()


def encoder_head_state_from_flat(flat: np.ndarray, obs_dim: int, act_dim: int, encoder_sizes: Sequence[int],
                                 layer_norm: bool) -> dict[str, Any]:
    """The module's weights (``encoder.*``, ``head.*``) from the flat policy vector of
    ``ERLRe2Learner.get_actor_flat`` (encoder parameters, then the head's)."""
    import torch
    from torch import nn

    one = np.ones(int(act_dim), np.float32)
    m = encoder_head_actor(obs_dim, act_dim, encoder_sizes, layer_norm, one, 0 * one)
    flat = np.asarray(flat, np.float32)
    n_enc = sum(p.numel() for p in m.encoder.parameters())
    need = n_enc + sum(p.numel() for p in m.head.parameters())
    if flat.shape != (need,):
        raise ValueError(f"policy vector has shape {flat.shape}, expected ({need},) for an encoder "
                         f"{[int(obs_dim), *map(int, encoder_sizes)]} and a head to {int(act_dim)}")
    vec = torch.from_numpy(flat.copy())
    with torch.no_grad():
        nn.utils.vector_to_parameters(vec[:n_enc], m.encoder.parameters())
        nn.utils.vector_to_parameters(vec[n_enc:], m.head.parameters())
    return {k: v.clone() for k, v in m.state_dict().items() if k not in ("scale", "bias")}


def authors_actor_module(obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], scale: np.ndarray,
                         bias: np.ndarray):
    """ERL's / PDERL's authors' actor as a module, built from a forked RNG (the caller's
    stays as it was; the weights are replaced next)."""
    import torch

    from terl_ray.core.nets import AuthorsActor

    with torch.random.fork_rng(devices=[]):
        return AuthorsActor(int(obs_dim), int(act_dim), scale, bias, [int(h) for h in hidden_sizes])


def authors_state_from_flat(flat: np.ndarray, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> dict[str, Any]:
    """The authors' actor's weights (``net.*``) from its flat vector (``get_actor_flat``)."""
    import torch
    from torch import nn

    one = np.ones(int(act_dim), np.float32)
    m = authors_actor_module(obs_dim, act_dim, hidden_sizes, one, 0 * one)
    flat = np.asarray(flat, np.float32)
    need = sum(p.numel() for p in m.parameters())
    if flat.shape != (need,):
        raise ValueError(f"actor vector has shape {flat.shape}, expected ({need},) for the authors' actor "
                         f"{[int(obs_dim), *map(int, hidden_sizes), int(act_dim)]}")
    with torch.no_grad():
        nn.utils.vector_to_parameters(torch.from_numpy(flat.copy()), m.parameters())
    return {k: v.clone() for k, v in m.state_dict().items() if k not in ("scale", "bias")}


def policy_record(flat: np.ndarray, env_id: str, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int],
                  act_low: Sequence[float], act_high: Sequence[float], arch: str = "mlp",
                  layer_norm: bool = False, **meta: Any) -> dict[str, Any]:
    """What a policy file holds: the actor's weights, sizes, action bounds, env id, and
    ``meta`` (``which``, ``t``, ``individual``, ``return_mean``, ``algo``, ``seed``, ...).

    ``arch`` "mlp": the TD3 actor, ``hidden_sizes`` its hidden layers. "encoder_head":
    ERL-Re2's policy, ``hidden_sizes`` the encoder's layers and ``layer_norm`` whether it
    normalises them.
    """
    if arch not in ARCHS:
        raise ValueError(f"arch = {arch!r} is unknown: use one of {ARCHS}")
    if arch == "mlp":
        actor = actor_state_from_flat(flat, obs_dim, act_dim, hidden_sizes)
        extra: dict[str, Any] = {}
    elif arch == "authors":
        actor = authors_state_from_flat(flat, obs_dim, act_dim, hidden_sizes)
        extra = {"arch": arch}
    else:
        actor = encoder_head_state_from_flat(flat, obs_dim, act_dim, hidden_sizes, layer_norm)
        extra = {"arch": arch, "layer_norm": bool(layer_norm)}
    return {
        "format": {"mlp": FORMAT, "authors": FORMAT_AUTHORS}.get(arch, FORMAT_ENCODER_HEAD),
        "env": str(env_id),
        "obs_dim": int(obs_dim),
        "act_dim": int(act_dim),
        "hidden_sizes": [int(h) for h in hidden_sizes],
        "action_low": [float(x) for x in act_low],
        "action_high": [float(x) for x in act_high],
        "actor": actor,
        **extra,
        **meta,
    }


def write_policy(path: str | Path, record: dict[str, Any]) -> Path:
    """``torch.save`` the record atomically (a reader never sees half a file)."""
    import torch

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(record, tmp)
    os.replace(tmp, path)
    return path


class BestTest:
    """The best test of a run so far and the actor it tested: what ``policy_best.pt``
    holds. The drivers (TERL's coordinator, the ERL-family generation loop) offer every
    test; a checkpoint keeps it (``best_actor.npy`` beside the driver's state), so a
    resumed run keeps its best.

    Attributes:
        test: the best test's summary (``t``, ``return_mean``, ``individual``, and for a
            population method ``actor``), or None before the first test.
        actor: the tested actor's flat float32 weights, or None with ``test``.
        version: how many new bests there were (the policy writer rewrites the file when
            it changes).
    """

    FILE = "best_actor.npy"

    def __init__(self) -> None:
        self.test: dict | None = None
        self.actor: np.ndarray | None = None
        self.version = 0

    def offer(self, summary: dict, actor: Any) -> bool:
        """Keep ``summary`` if its ``return_mean`` beats the best (strictly: a tie keeps the
        earlier test). ``actor`` is the weights or a callable giving them, so a remote
        actor is fetched only for a new best. Returns whether it was kept."""
        if self.test is not None and not summary["return_mean"] > self.test["return_mean"]:
            return False
        self.actor = np.array(actor() if callable(actor) else actor, np.float32)
        self.test = dict(summary)
        self.version += 1
        return True

    def state(self) -> dict:
        """The JSON part of a checkpoint (the weights go to :meth:`save`)."""
        return {"best_test": self.test, "best_version": self.version}

    def save(self, ckpt: str | Path) -> None:
        if self.actor is not None:
            np.save(Path(ckpt) / self.FILE, self.actor)

    def load(self, state: dict, ckpt: str | Path) -> None:
        """From a checkpoint's state and folder. A checkpoint written before the best test
        was kept has neither: the best then restarts from the first test after the resume."""
        path = Path(ckpt) / self.FILE
        self.test = state.get("best_test")
        from terl_ray.core.checkpoints import load_npy

        self.actor = load_npy(path) if (self.test is not None and path.exists()) else None
        if self.actor is None:
            self.test = None
        self.version = int(state.get("best_version", 0))


class Policy:
    """A trained actor as a function ``obs -> action``, noise-free.

    ``policy(obs)`` takes one observation of shape ``(obs_dim,)`` or a batch
    ``(n, obs_dim)`` (anything ``numpy.asarray`` reads) and returns float32 actions of
    shape ``(act_dim,)`` or ``(n, act_dim)``, clipped to the action bounds. It computes
    what the learner's ``act`` computes (the same torch modules and operations), so a
    single observation gives the learner's action bit for bit.

    Attributes:
        env_id: the gymnasium id the policy was trained on.
        obs_dim, act_dim: observation and action sizes.
        hidden_sizes: the MLP's hidden layers, or for ``arch`` "encoder_head" (ERL-Re2)
            the encoder's layers.
        arch: "mlp" (the TD3 actor), "encoder_head" (ERL-Re2's encoder and head) or "authors"
            (ERL's / PDERL's authors' actor).
        action_low, action_high: the action bounds (float32 arrays).
        info: the rest of the file: ``which`` ('final' / 'best'), ``t`` (steps when it
            was saved), ``individual``, ``return_mean`` (of its test), ``algo``, ``seed``,
            and for a population method ``deployed`` (its tests' ``actor``: ``champion``,
            ``mu``, ``rl``).
    """

    def __init__(self, record: dict[str, Any], source: str = "<record>"):
        import torch

        from terl_ray.core.td3 import Actor

        if record.get("format") not in FORMATS:
            raise ValueError(f"{source} is not a terl_ray policy file this version reads (format "
                             f"{record.get('format')!r}, expected one of {FORMATS}): upgrade terl_ray if "
                             "a newer one wrote it")
        self.env_id = record["env"]
        self.obs_dim, self.act_dim = int(record["obs_dim"]), int(record["act_dim"])
        self.hidden_sizes = tuple(int(h) for h in record["hidden_sizes"])
        self.arch = record.get("arch", "mlp")
        if self.arch not in ARCHS:
            raise ValueError(f"{source} holds an actor of architecture {self.arch!r}, which this version "
                             f"cannot play (it knows {ARCHS}): upgrade terl_ray")
        self.action_low = np.asarray(record["action_low"], np.float32)
        self.action_high = np.asarray(record["action_high"], np.float32)
        scale = (self.action_high - self.action_low) / 2.0
        bias = (self.action_high + self.action_low) / 2.0
        if self.arch == "encoder_head":
            self._actor = encoder_head_actor(self.obs_dim, self.act_dim, self.hidden_sizes,
                                                 bool(record.get("layer_norm", False)), scale, bias)
        elif self.arch == "authors":
            self._actor = authors_actor_module(self.obs_dim, self.act_dim, self.hidden_sizes, scale, bias)
        else:
            # Construction draws random initial weights: from a forked RNG, so loading a
            # policy leaves the caller's torch RNG as it was. The weights are replaced next.
            with torch.random.fork_rng(devices=[]):
                self._actor = Actor(self.obs_dim, self.act_dim, self.hidden_sizes, scale, bias)
        state = dict(record["actor"])
        state["scale"] = torch.as_tensor(scale, dtype=torch.float32)
        state["bias"] = torch.as_tensor(bias, dtype=torch.float32)
        self._actor.load_state_dict(state)
        self._actor.eval()
        self.info = {k: v for k, v in record.items()
                     if k not in ("format", "env", "obs_dim", "act_dim", "hidden_sizes", "action_low",
                                  "action_high", "actor", "arch", "layer_norm")}
        self.source = source

    def __call__(self, obs: Any) -> np.ndarray:
        import torch

        x = np.asarray(obs, np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise ValueError(f"observation of shape {x.shape}: this policy ({self.env_id}) takes "
                             f"({self.obs_dim},) or (batch, {self.obs_dim})")
        single = x.ndim == 1
        with torch.no_grad():
            a = self._actor(torch.from_numpy(np.ascontiguousarray(x.reshape(-1, self.obs_dim)))).numpy()
        a = np.clip(a, self.action_low, self.action_high)
        return a[0] if single else a

    def __repr__(self) -> str:
        extra = ", ".join(f"{k}={self.info[k]!r}" for k in ("which", "t", "return_mean") if k in self.info)
        return f"Policy({self.env_id}, obs {self.obs_dim} -> act {self.act_dim}, {extra})"


def policy_path(run_dir: str | Path, which: str = "final") -> Path:
    """The file of policy ``which`` ('final' or 'best') in a run folder."""
    if which not in POLICY_FILES:
        raise ValueError(f"which = {which!r} is invalid: use 'final' (policy.pt) or 'best' (policy_best.pt)")
    return Path(run_dir) / POLICY_FILES[which]


def run_algo(run_dir: Path) -> str | None:
    """The ``algo`` a run folder's ``config.yaml`` names, or None where it cannot say."""
    try:
        import yaml

        cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    except Exception:  # noqa: BLE001 - no or unreadable config: the generic message
        return None
    return cfg.get("algo") if isinstance(cfg, dict) else None


def load_policy(run_dir: str | Path, which: str = "final") -> Policy:
    """The trained policy of a run folder as a callable ``obs -> action``.

    Args:
        run_dir: a run folder (``python -m terl_ray.run``, ``terl_ray.train``, a Tune
            trial folder), or a policy file itself.
        which: 'final' (``policy.pt``: the deployed actor at the end, or at the last
            checkpoint of a stopped run) or 'best' (``policy_best.pt``: the deployed actor
            at the best test).

    Raises:
        FileNotFoundError: the folder has no such file (one line saying how to get one).
        ValueError: the file is not a policy file, or ``which`` is unknown.
    """
    import torch

    p = Path(run_dir)
    if p.is_file():
        path = p
    else:
        path = policy_path(p, which)
        if not p.is_dir():
            raise FileNotFoundError(f"{str(p)!r} is not a run folder (no such directory)")
        if not path.is_file():
            when = "at every checkpoint and at its end" if which == "final" else "at its first test"
            raise FileNotFoundError(
                f"{str(path)!r} does not exist: a run writes {path.name} {when}; finish this one "
                f"(python -m terl_ray.run --resume {p}) or train one (runs made before policy files "
                "existed have none)")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file: one line naming it
        raise ValueError(f"{str(path)!r} is not a readable policy file: {str(exc).splitlines()[0][:200]}") from exc
    if not isinstance(record, dict):
        raise ValueError(f"{str(path)!r} is not a terl_ray policy file")
    return Policy(record, source=str(path))
