"""Checkpoints that can be trusted: reading without running code, a manifest, choosing one.

No Ray, no torch at import.

**Reading runs no code.** Every file of a TERL or ERL-family checkpoint is read by a
loader that cannot unpickle objects: JSON (``coordinator.json``, ``config.json``,
``manifest.json``), ``.npz``/``.npy`` with ``allow_pickle=False`` (the buffer, the method's
arrays, PSO velocities, the best actor) and ``torch.load(..., weights_only=True)`` for the
individuals (``individuals/<i>.pt``: tensors, and the RNG states and counters as plain
dicts, lists and ints). A file that holds anything else is refused with
:class:`CheckpointError` (one line) before any of it is built. RLlib checkpoints (PPO, SAC)
are RLlib's own pickles; ``python -m terl_ray.baselines.rllib --resume`` reads them only
with ``--trust-checkpoint``.

**A manifest, written last.** :func:`write_manifest` lists every file of a checkpoint
folder (path, size, sha256) in ``manifest.json``, written to a temporary name and renamed
into place after every other file is complete; the folder itself is then renamed from
``.tmp_step_*`` to ``step_*``. :func:`verify` checks a folder against it: a missing,
truncated, changed, deleted or unlisted file, or a missing or unreadable manifest, is a
damaged checkpoint. The manifest catches damage (a disk, a copy, a half-synced share), not
a deliberate forgery: whoever can rewrite the files can rewrite the manifest; the loaders
above are what keep a forged file from running code.

**Choosing one on --resume.** :func:`choose` takes the newest checkpoint that verifies,
reporting each newer damaged one in one line; with none valid it raises
:class:`CheckpointError` and nothing in the run folder is changed. Checkpoints written
before manifests existed (no ``manifest.json`` and no ``checkpoint_format`` in their
``coordinator.json``) are used only with ``trust=True`` (``--trust-checkpoint``); a
checkpoint that says it has a manifest and lacks it is damaged, trusted or not.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from terl_ray.core.config import ConfigError, RunSettings, from_dict, to_dict

MANIFEST = "manifest.json"
#: ``checkpoint_format`` in ``coordinator.json``: 2 = with a manifest (1, implicit: without).
FORMAT = 2
PREFIX = "step_"


class CheckpointError(ConfigError):
    """A checkpoint cannot be used: damaged, of an unsafe or unknown format, or none is
    valid. The message is one line naming the file and the fix."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _files(folder: Path) -> list[str]:
    """Every regular file under ``folder`` but the manifest, as sorted posix paths."""
    out = []
    for p in folder.rglob("*"):
        if p.is_file() or p.is_symlink():
            rel = p.relative_to(folder).as_posix()
            if rel != MANIFEST and not rel.startswith(f".{MANIFEST}."):
                out.append(rel)
    return sorted(out)


def write_manifest(folder: str | Path, t: int | None = None) -> Path:
    """Write ``folder/manifest.json`` (every file: size and sha256), atomically (a
    temporary file, fsynced, then renamed). Call it after every other file is written."""
    folder = Path(folder)
    files = {}
    for rel in _files(folder):
        p = folder / rel
        files[rel] = {"size": p.stat().st_size, "sha256": _sha256(p)}
    doc = {"format": FORMAT, "t": t, "files": files}
    tmp = folder / f".{MANIFEST}.{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, folder / MANIFEST)
    return folder / MANIFEST


def _declared_format(folder: Path, state_file: str) -> int:
    """The ``checkpoint_format`` the driver's state file declares (1 when it has none or
    cannot be read: a checkpoint from before manifests)."""
    try:
        return int(json.loads((folder / state_file).read_text()).get("checkpoint_format", 1))
    except (OSError, ValueError, AttributeError, TypeError):
        return 1


def verify(folder: str | Path, state_file: str = "coordinator.json") -> str | None:
    """What is wrong with the checkpoint ``folder`` (a short phrase naming the file), or
    None if every file matches its manifest and nothing is missing or unlisted."""
    folder = Path(folder)
    mpath = folder / MANIFEST
    if not mpath.is_file():
        if _declared_format(folder, state_file) >= FORMAT:
            return f"{MANIFEST} is missing"
        return f"it has no {MANIFEST} (written before checkpoint manifests)"
    try:
        doc = json.loads(mpath.read_text())
        listed = doc["files"]
        if int(doc["format"]) != FORMAT or not isinstance(listed, dict):
            return f"{MANIFEST} has format {doc['format']!r}, this terl_ray reads {FORMAT}"
    except (OSError, ValueError, KeyError, TypeError):
        return f"{MANIFEST} is unreadable"
    for rel, meta in sorted(listed.items()):
        p = folder / rel
        if not p.is_file():
            return f"{rel} is missing"
        size = p.stat().st_size
        if size != int(meta["size"]):
            return f"{rel} has {size} bytes, the manifest says {int(meta['size'])}"
        if _sha256(p) != meta["sha256"]:
            return f"{rel} does not match its sha256 in the manifest"
    extra = sorted(set(_files(folder)) - set(listed))
    if extra:
        return f"{extra[0]} is not in the manifest"
    return None


def is_legacy(reason: str | None) -> bool:
    """``reason`` (from :func:`verify`) says only that the checkpoint predates manifests."""
    return reason is not None and reason.endswith("(written before checkpoint manifests)")


def step_of(folder: Path) -> int | None:
    try:
        return int(folder.name[len(PREFIX):])
    except ValueError:
        return None


def candidates(run_dir: str | Path) -> list[Path]:
    """Every ``checkpoints/step_<t>`` folder, complete or not, oldest first."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.is_dir() and p.name.startswith(PREFIX) and step_of(p) is not None),
                  key=lambda p: step_of(p))


@dataclass
class Choice:
    """What :func:`choose` decided: the checkpoint to resume from, and the newer ones
    found damaged (folder, reason), newest first; ``unverified``: it was taken without a
    manifest (``trust``)."""

    ckpt: Path
    damaged: list[tuple[Path, str]] = field(default_factory=list)
    unverified: bool = False

    def lines(self) -> list[str]:
        """One line per damaged checkpoint, then one for a checkpoint used unverified."""
        out = [f"warning: checkpoint {d.name} is damaged ({why}); not used" for d, why in self.damaged]
        if self.unverified:
            out.append(f"warning: checkpoint {self.ckpt.name} has no {MANIFEST} (written before checkpoint "
                       "manifests): used unverified, as --trust-checkpoint asks")
        return out


def choose(run_dir: str | Path, trust: bool = False, state_file: str = "coordinator.json",
           flag: str = "--resume") -> Choice:
    """The newest checkpoint of ``run_dir`` that verifies (with ``trust``, a checkpoint
    from before manifests is taken unverified). Raises :class:`CheckpointError` (one line)
    when there is none; reads only, changes nothing."""
    run_dir = Path(run_dir)
    found = candidates(run_dir)
    if not found:
        raise CheckpointError(f"{flag} {str(run_dir)!r}: no checkpoint in {run_dir}/checkpoints; start a fresh run")
    damaged: list[tuple[Path, str]] = []
    legacy = False
    for ckpt in reversed(found):
        why = verify(ckpt, state_file)
        if why is None:
            return Choice(ckpt, damaged)
        if is_legacy(why):
            if trust and (ckpt / state_file).is_file():
                return Choice(ckpt, damaged, unverified=True)
            legacy = True
        damaged.append((ckpt, why))
    names = "; ".join(f"{d.name}: {why}" for d, why in damaged)
    fix = (f"they were written before checkpoint manifests: pass --trust-checkpoint to resume from the newest "
           f"unverified, if you trust whoever could write {run_dir}" if legacy and all(is_legacy(w) for _, w in damaged)
           else "start a fresh run (or restore the folder from a copy); nothing was changed")
    raise CheckpointError(f"{flag} {str(run_dir)!r}: no valid checkpoint ({names}); {fix}")


def set_aside(damaged: list[tuple[Path, str]]) -> list[Path]:
    """Rename each damaged checkpoint folder ``step_<t>`` to ``damaged.step_<t>[.<k>]``
    (kept for a look, never listed, pruned or resumed from). Returns the new paths."""
    out = []
    for d, _ in damaged:
        dst = d.with_name(f"damaged.{d.name}")
        k = 1
        while dst.exists():
            dst = d.with_name(f"damaged.{d.name}.{k}")
            k += 1
        os.replace(d, dst)
        out.append(dst)
    return out


def load_tensors(blob: bytes, what: str, map_location: Any = None) -> Any:
    """``torch.load`` of ``blob`` with ``weights_only=True``: tensors and plain data only,
    no pickled object is built (so none can run code). Raises :class:`CheckpointError`
    naming ``what`` for anything else."""
    import pickle

    import torch

    try:
        return torch.load(io.BytesIO(blob), weights_only=True, map_location=map_location)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError, KeyError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise CheckpointError(f"{what} is not a terl_ray checkpoint of plain tensors and data (refused, nothing in it "
                              f"was run: {first}); resume from a checkpoint this terl_ray wrote") from None


def load_npz(path: str | Path) -> dict:
    """Every array of an ``.npz`` file, read with ``allow_pickle=False``. Raises
    :class:`CheckpointError` for a file holding pickled objects."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as exc:
        raise CheckpointError(f"{path} holds pickled objects (refused, nothing in it was run: {exc}); "
                              "resume from a checkpoint this terl_ray wrote") from None


def load_npy(path: str | Path):
    import numpy as np

    try:
        return np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise CheckpointError(f"{path} holds pickled objects (refused, nothing in it was run: {exc}); "
                              "resume from a checkpoint this terl_ray wrote") from None


def _npy_has_objects(fh) -> bool:
    import numpy as np

    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    _, _, dtype = read(fh)
    return bool(dtype.hasobject)


def probe(ckpt: str | Path) -> None:
    """Check, before anything is built from it, that every file of ``ckpt`` is of a kind
    read without unpickling: the ``.pt`` files load with ``weights_only=True``, no
    ``.npy``/``.npz`` array holds Python objects, the ``.json`` files parse. Raises
    :class:`CheckpointError` (one line) for the first that does not. Reads headers only
    for the arrays (a MuJoCo buffer is not loaded twice)."""
    import zipfile

    ckpt = Path(ckpt)
    for rel in _files(ckpt):
        p = ckpt / rel
        try:
            if rel.endswith(".pt"):
                load_tensors(p.read_bytes(), str(p))
            elif rel.endswith(".npy"):
                with open(p, "rb") as fh:
                    bad = _npy_has_objects(fh)
                if bad:
                    raise ValueError("an object array")
            elif rel.endswith(".npz"):
                with zipfile.ZipFile(p) as z:
                    for name in z.namelist():
                        with z.open(name) as fh:
                            if _npy_has_objects(fh):
                                raise ValueError(f"{name} is an object array")
            elif rel.endswith(".json"):
                json.loads(p.read_text())
        except CheckpointError:
            raise
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
            raise CheckpointError(f"{p} holds pickled objects or is not a terl_ray checkpoint file (refused, nothing "
                                  f"in it was run: {first}); resume from a checkpoint this terl_ray wrote") from None


# The checkpoint folder every loop writes (TERL's, the generation loop): step_<t>, made in a
# temporary folder and moved into place once complete, pruned to keep_checkpoints.
#: The prefix of a checkpoint folder's name (the same as :data:`PREFIX`).
CHECKPOINT_PREFIX = PREFIX


def begin_checkpoint(run_dir: str | Path, t: int, subdirs: tuple[str, ...] = ("individuals",)) -> tuple[Path, Path]:
    """A fresh temporary folder for the checkpoint at step ``t`` (with ``subdirs`` made in
    it), and its final path."""
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{CHECKPOINT_PREFIX}{t:010d}"
    tmp = root / f".tmp_{CHECKPOINT_PREFIX}{t:010d}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for sub in subdirs:
        (tmp / sub).mkdir(parents=True)
    return tmp, final


def commit_checkpoint(tmp: Path, final: Path, run_dir: str | Path, state: dict, cfg: RunSettings,
                      state_file: str = "coordinator.json") -> Path:
    """Write the driver's state (as ``state_file``) and the config, then the manifest, move
    ``tmp`` into place atomically and drop the checkpoints beyond ``keep_checkpoints``.
    Returns the checkpoint folder."""
    # checkpoint_format: this checkpoint has a manifest (one without it is then damaged).
    (tmp / state_file).write_text(json.dumps({**state, "checkpoint_format": FORMAT}))
    (tmp / "config.json").write_text(json.dumps(to_dict(cfg)))
    write_manifest(tmp, int(final.name[len(CHECKPOINT_PREFIX):]))  # last: every other file is complete
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    for old in list_checkpoints(run_dir, state_file)[: -cfg.keep_checkpoints]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(run_dir: str | Path, state_file: str = "coordinator.json") -> list[Path]:
    """Complete checkpoints of a run (those holding ``state_file``), oldest first (not
    verified: ``--resume`` picks the newest that matches its manifest,
    :func:`terl_ray.core.checkpoints.choose`)."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(CHECKPOINT_PREFIX)
                  and (p / state_file).is_file())


def checkpoint_config(ckpt: str | Path, cls: type) -> Any:
    """The config a checkpoint was written with, as a ``cls`` (the run's config class,
    :class:`terl_ray.algorithms.config.RunConfig`; core does not know it)."""
    return from_dict(cls, json.loads((Path(ckpt) / "config.json").read_text()))


__all__ = ["CHECKPOINT_PREFIX", "CheckpointError", "Choice", "FORMAT", "MANIFEST", "begin_checkpoint", "candidates",
           "checkpoint_config", "choose", "commit_checkpoint", "is_legacy", "list_checkpoints", "load_npy", "load_npz",
           "load_tensors", "probe", "set_aside", "verify", "write_manifest"]
