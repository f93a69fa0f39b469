"""Run-folder outputs: the event log, the test table, the learning curve, the summary.

No Ray here: the driver (``run.py``), the Tune trainable and the tests all write runs
through these functions, so every run folder has the same layout:

    config.yaml          the resolved config (what the run really used)
    events.jsonl         one JSON record per event (TERL-SPEC, "The event log")
    tests.csv            t, stage, individual, return_mean, return_std, wall_time (ERL, PDERL: also
                         rl_return, rl_return_std: the RL agent's own test, not the score)
    learning_curve.png   test return against environment steps
    summary.json         final numbers; written when the run completes
    policy.pt            the deployed actor (TERL's b) as of the last checkpoint (the final one at the end)
    policy_best.pt       the deployed actor at the test with the highest return_mean
    tb/                  TensorBoard event files (the metric tags of Tune trials)
    checkpoints/step_*/  the whole run state, for --resume
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any, Iterable

import yaml

from terl_ray.core.config import RunSettings, to_dict

TEST_COLUMNS = ["t", "stage", "individual", "return_mean", "return_std", "wall_time"]
#: tests.csv columns of ERL and PDERL only: their RL agent's own test at each test point
#: (mean and std of its returns), recorded beside the champion's, never the method's score.
RL_TEST_COLUMNS = ["rl_return", "rl_return_std"]


def _num(x: Any) -> float:
    """A logged number as a float, null as NaN."""
    return float("nan") if x is None else float(x)


def _clean(x: Any) -> Any:
    if isinstance(x, float) and (math.isinf(x) or math.isnan(x)):
        return None
    return x


class EventLog:
    """Append-only JSONL writer, flushed after every record (nothing lost on a crash).

    The coordinator owns it and calls :meth:`sync` before every checkpoint, so a
    checkpoint never counts an event that is not on disk (``--resume`` keeps exactly the
    events the checkpoint counts and sets the later ones aside).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fh = open(self.path, "a", encoding="utf-8")

    def __call__(self, rec: dict) -> None:
        self._fh.write(json.dumps({k: _clean(v) for k, v in rec.items()}) + "\n")
        self._fh.flush()

    def sync(self) -> None:
        """Flush and fsync: every record written so far survives a crash of the machine."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self.sync()
            self._fh.close()


def default_out(cfg: RunSettings) -> Path:
    """The default run folder of a new run: ``runs/<env>-<algo>-s<seed>-<time>``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env}-{cfg.algo}-s{cfg.seed}-{stamp}"


def hold_run_dir(run_dir: str | Path, wait_s: float = 0.0) -> int:
    """Hold the run folder for this process: an exclusive ``flock`` on the folder itself,
    kept until the returned descriptor is closed (``os.close``), and dropped by the system
    when the process ends however it ends (no stale lock file). Raises ConfigError when
    another process on this machine holds it (still after ``wait_s`` seconds): a run or
    trial still writing there, which a resume would otherwise cut back under it. Where the
    folder cannot be locked (no ``fcntl``, a filesystem without ``flock``) it is used
    unlocked: the descriptor is then of ``os.devnull``. ``flock`` does not reach across the
    machines that share a network filesystem."""
    from terl_ray.core.config import ConfigError

    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return os.open(os.devnull, os.O_RDONLY)
    try:
        fd = os.open(run_dir, os.O_RDONLY)
    except OSError:  # not readable as a folder: the writers say why where it matters
        return os.open(os.devnull, os.O_RDONLY)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                raise ConfigError(f"run folder {str(run_dir)!r} is being written by another process (a run or "
                                  "Tune trial still going): let it finish, or stop it (Ctrl-C) before resuming "
                                  "it") from None
            time.sleep(0.5)
        except OSError:  # e.g. ENOLCK: this filesystem does not lock
            return fd


def check_new_run_dir(run_dir: str | Path, flag: str = "--out") -> Path:
    """A path a new run folder may be made at: not a file, no file where a parent folder
    would be, not inside a run folder (one holding ``config.yaml`` and an event log, as
    exported results keep it too). Raises ConfigError naming ``flag``; returns the path.
    Whether it already holds a run is the caller's check."""
    from terl_ray.core.config import ConfigError

    p = Path(run_dir)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {str(p)!r} is a file, not a folder: give a fresh folder path")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"{flag} {str(p)!r}: {str(parent)!r} is a file, not a folder: give a fresh folder path")
        if (parent / "config.yaml").is_file() and events_path(parent) is not None:
            raise ConfigError(f"{flag} {str(p)!r} lies inside the run folder {str(parent)!r}: give a folder "
                              "outside any run")
    return p


def events_path(run_dir: str | Path) -> Path | None:
    """A run folder's event log: ``events.jsonl``, else ``events.jsonl.gz`` (how result
    folders committed to a repository keep it), else None."""
    for name in ("events.jsonl", "events.jsonl.gz"):
        p = Path(run_dir) / name
        if p.is_file():
            return p
    return None


def read_events(path: str | Path) -> list[dict]:
    """All records of an ``events.jsonl`` file, plain or gzipped (``.gz``); a torn last
    line is ignored."""
    import gzip

    out = []
    p = Path(path)
    if not p.exists():
        return out
    opener = gzip.open if p.suffix == ".gz" else open
    with opener(p, "rt", encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return out


def truncate_events(path: str | Path, keep: int) -> int:
    """Keep the first ``keep`` records; the rest move to ``events.discarded.<k>.jsonl``.

    Used by ``--resume``: events after the checkpoint are redone, and the originals
    are kept beside the log rather than deleted. Returns how many records moved.
    """
    p = Path(path)
    events = read_events(p)
    tail = events[keep:]
    if tail:
        k = 0
        while (p.parent / f"events.discarded.{k}.jsonl").exists():
            k += 1
        with open(p.parent / f"events.discarded.{k}.jsonl", "w", encoding="utf-8") as fh:
            for rec in tail:
                fh.write(json.dumps(rec) + "\n")
    tmp = p.with_suffix(".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for rec in events[:keep]:
            fh.write(json.dumps(rec) + "\n")
    os.replace(tmp, p)
    return len(tail)


def remove_partial_checkpoints(run_dir: str | Path) -> int:
    """Delete the half-written checkpoint folders (``checkpoints/.tmp_*``) a killed run
    leaves; complete checkpoints are never touched. Returns how many went."""
    import shutil

    root = Path(run_dir) / "checkpoints"
    gone = 0
    for p in root.glob(".tmp_*") if root.is_dir() else ():
        shutil.rmtree(p, ignore_errors=True)
        gone += 1
    return gone


def test_rows(events: Iterable[dict]) -> list[dict]:
    """The tidy test table from a list of events."""
    import numpy as np

    rows = []
    for e in events:
        if e.get("kind") == "test":
            rows.append({
                # Logs written before tests were recorded when they ran kept that step in
                # `tested_at_t` (and the due point in `t`): read the step it ran at.
                "t": int(e.get("tested_at_t", e["t"])),
                "stage": int(e["stage"]),
                "individual": int(e["individual"]),
                # A non-finite return is logged as null: it reads back as NaN, and every
                # reader (summary, plots, report) skips it rather than failing.
                "return_mean": _num(e.get("return_mean")),
                "return_std": float(np.std([_num(x) for x in e.get("returns") or [None]])),
                "wall_time": float(e.get("wall_time", float("nan"))),
            })
            if "rl_return" in e:  # ERL's and PDERL's RL agent, tested beside the champion
                rows[-1]["rl_return"] = _num(e.get("rl_return"))
                rows[-1]["rl_return_std"] = float(np.std([_num(x) for x in e.get("rl_returns") or [None]]))
    return rows


def metrics_of_test(e: dict, events_so_far: list[dict]) -> dict[str, Any]:
    """The namespaced metrics of one ``test`` record: what Tune trials report, what the
    run folder's TensorBoard files hold and what ``terl_ray.train(progress=...)`` gets.

    Args:
        e: the test record.
        events_so_far: the run's events up to (at least) ``e``; ``pso/updates`` counts
            the ``pso`` records among them.

    Returns:
        ``{"t": steps, "test/return_mean": ..., "controller/stage": ..., ...}``.
    """
    wall = max(float(e.get("wall_time", 0.0)), 1e-9)
    pso = sum(1 for x in events_so_far if x.get("kind") == "pso")
    m = {
        "t": int(e["t"]),
        "test/return_mean": float(e["return_mean"]),
        "test/return_max": float(max(e["returns"])),
        "test/return_min": float(min(e["returns"])),
        "controller/stage": int(e["stage"]),
        "controller/best_individual": int(e["individual"]),
        "pso/updates": pso,
        "perf/env_steps_per_s": float(e["t"]) / wall,
    }
    if e.get("train_return") is not None:  # an RLlib run: its training episodes' mean return
        m["train/return_mean"] = float(e["train_return"])
    return m


#: Subfolder of a run folder that holds its TensorBoard event files. A folder of its own:
#: a Tune trial folder also holds Tune's event files, and the purge marker a resumed run
#: writes (see :class:`TensorBoardLog`) must only ever hide this run's own records.
TENSORBOARD_DIR = "tb"


class TensorBoardLog:
    """The run's metrics as TensorBoard scalars, written by the driver as events arrive.

    One scalar per :func:`metrics_of_test` tag (all but ``t``, which is the step) at every
    test, with ``global_step`` = the test's ``t``. The coordinator stays the only writer
    of ``events.jsonl``; this reads the records the driver gets back. Uses tensorboardX
    (no TensorFlow).

    A writer given a ``history`` (a resumed run: the events its log keeps) starts a new
    file with a purge marker at step 0, then writes that history again: the folder may
    hold records of steps the resume redoes (set aside from the log), and TensorBoard
    drops every earlier record at or after a purge step, so the folder then shows exactly
    what the log holds (also where the earlier files are missing, e.g. a Tune trial
    restored on another node).

    Args:
        run_dir: the run folder (files go to ``run_dir/tb/``).
        history: events logged before this writer started (a resumed run's log).
    """

    def __init__(self, run_dir: str | Path, history: Iterable[dict] = ()):
        from tensorboardX import SummaryWriter

        self.dir = Path(run_dir) / TENSORBOARD_DIR
        self.seen: list[dict] = []
        self.num_tests = 0
        history = list(history)
        # flush_secs: the writer's own thread flushes at least this often (add() also
        # flushes), so `tensorboard --logdir` follows a live run.
        self._w = SummaryWriter(str(self.dir), purge_step=0 if history else None, flush_secs=10)
        self.add(history)

    def add(self, events: Iterable[dict]) -> None:
        """Write the tests among ``events`` (the records after those already given)."""
        wrote = False
        for e in events:
            self.seen.append(e)
            if e.get("kind") == "test":
                self._write(e, self.seen)
                wrote = True
        if wrote:
            self._w.flush()

    def _write(self, e: dict, so_far: list[dict]) -> None:
        m = metrics_of_test(e, so_far)
        t = m.pop("t")
        for tag, v in m.items():
            self._w.add_scalar(tag, v, global_step=t)
        self.num_tests += 1

    def catch_up(self, events: list[dict]) -> None:
        """Write the tests of the complete log ``events`` beyond the ones written so far.

        The driver re-reads the log at the end (it is the whole truth): a stop can cut
        off the events of the iteration it interrupted, which the driver then never got.
        Tests come in log order and only ever after the driver's last batch, so counting
        them is enough to find the missing ones.
        """
        k = 0
        for i, e in enumerate(events):
            if e.get("kind") == "test":
                k += 1
                if k > self.num_tests:
                    self._write(e, events[:i + 1])
        self.seen = list(events)
        self._w.flush()

    def close(self) -> None:
        self._w.close()


class RunOutputs:
    """What a driver writes from the events it gets back, for every kind of run: the test
    table (``tests.csv``) after each batch with a test, the TensorBoard files (``tb/``) as
    tests arrive, and, at the end, both again from the whole log.

    The event log itself is written by whoever emits the events (the coordinator, the
    RLlib run); this only reads records, so stopping the driver at any moment loses none.

    Args:
        run_dir: the run folder.
        history: the events the log already holds (a resumed run's).
    """

    def __init__(self, run_dir: str | Path, history: Iterable[dict] = ()):
        self.run_dir = Path(run_dir)
        self.events: list[dict] = list(history)
        self.tb = TensorBoardLog(self.run_dir, history=self.events)

    def add(self, new: list[dict]) -> bool:
        """The records of one batch; returns whether a test was among them."""
        self.events.extend(new)
        self.tb.add(new)
        tested = any(e.get("kind") == "test" for e in new)
        if tested:
            write_tests_csv(self.run_dir, self.events)
        return tested

    def finish(self, events: list[dict]) -> None:
        """The run's whole log ``events`` (read back once the writer closed it): the tests
        the driver never got back (cut off by a stop) join ``tb/``; ``tests.csv`` is
        written from it; the TensorBoard files are closed."""
        self.events = list(events)
        self.tb.catch_up(self.events)
        self.tb.close()
        write_tests_csv(self.run_dir, self.events)

    def close(self) -> None:
        """Close the TensorBoard files (on an error; :meth:`finish` closes them too)."""
        self.tb.close()


def read_tensorboard(run_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """The scalars of a run folder's TensorBoard files: ``{tag: [(step, value), ...]}``
    in file order, honouring purge markers as TensorBoard does. Reads the TFRecord
    framing (with its CRCs) and tensorboardX's protobuf messages: no TensorFlow.
    """
    import struct

    from tensorboardX.crc32c import crc32c
    from tensorboardX.proto.event_pb2 import Event

    def masked(data: bytes) -> int:
        c = crc32c(data)
        return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF

    out: dict[str, list[tuple[int, float]]] = {}
    for f in sorted((Path(run_dir) / TENSORBOARD_DIR).glob("events.out.tfevents.*")):
        raw = f.read_bytes()
        i = 0
        while i + 12 <= len(raw):
            header = raw[i:i + 8]
            (n,) = struct.unpack("<Q", header)
            (hcrc,) = struct.unpack("<I", raw[i + 8:i + 12])
            data = raw[i + 12:i + 12 + n]
            (dcrc,) = struct.unpack("<I", raw[i + 12 + n:i + 16 + n])
            if hcrc != masked(header) or dcrc != masked(data):
                raise ValueError(f"{f}: corrupt record at byte {i}")
            i += 16 + n
            ev = Event.FromString(data)
            if ev.HasField("session_log") and ev.session_log.status == ev.session_log.START:
                for tag in out:  # TensorBoard's purge: drop records at or after this step
                    out[tag] = [(s, v) for s, v in out[tag] if s < ev.step]
            for v in ev.summary.value:
                out.setdefault(v.tag, []).append((int(ev.step), float(v.simple_value)))
    return out


def write_tests_csv(run_dir: str | Path, events: Iterable[dict]) -> Path:
    import csv

    path = Path(run_dir) / "tests.csv"
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        rows = test_rows(events)
        # ERL's and PDERL's logs add the RL agent's own test (two columns no other method has)
        extra = [c for c in RL_TEST_COLUMNS if any(c in r for r in rows)]
        w = csv.DictWriter(fh, fieldnames=[*TEST_COLUMNS, *extra], restval="")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)
    return path


def write_config(run_dir: str | Path, cfg: RunSettings) -> Path:
    path = Path(run_dir) / "config.yaml"
    path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return path


def plot_learning_curve(run_dir: str | Path, events: list[dict], title: str) -> Path | None:
    """``learning_curve.png``: test return vs steps, stage 2 start marked."""
    rows = test_rows(events)
    if not rows:
        return None
    # A bare Figure on the Agg canvas: no pyplot, so no global backend switch (notebooks).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = [r["t"] for r in rows]
    m = [r["return_mean"] for r in rows]
    s = [r["return_std"] for r in rows]
    fig = Figure(figsize=(6.4, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, m, marker="o", ms=3, label="best individual, test return")
    ax.fill_between(t, [a - b for a, b in zip(m, s)], [a + b for a, b in zip(m, s)], alpha=0.2)
    for e in events:
        if e.get("kind") == "stage":
            ax.axvline(e["t"], color="grey", ls="--", lw=1, label="exploitation stage begins")
    ax.set_xlabel("environment steps (all individuals)")
    ax.set_ylabel("test return (mean of episodes)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path = Path(run_dir) / "learning_curve.png"
    fig.savefig(path)
    return path


def summarise(cfg: RunSettings, events: list[dict], wall_s: float) -> dict:
    """The summary of a finished run (``summary.json``).

    ``budget_steps`` is the configured budget (``total_steps`` of the config);
    ``steps_taken`` the environment steps the run really took, which may exceed the
    budget by up to one episode (the run stops after the evaluation that reaches it).
    ``total_steps`` repeats ``steps_taken``: the key summaries had before the two were
    split, kept for the scripts and tests that read it.
    """
    rows = test_rows(events)
    # A method that deploys two actors (ERL-Re2: champion and RL agent) writes two records at
    # a test point; it reports the better one, as its authors' code does.
    last = [r["return_mean"] for r in rows if rows and r["t"] == rows[-1]["t"] and math.isfinite(r["return_mean"])]
    final = _clean(max(last)) if last else (_clean(rows[-1]["return_mean"]) if rows else None)
    best = max((r["return_mean"] for r in rows if math.isfinite(r["return_mean"])), default=None)
    t = max((e.get("t", 0) for e in events), default=0)
    return {
        "env": cfg.env,
        "algo": cfg.algo,
        "seed": cfg.seed,
        "pop_size": cfg.population_size,
        "ratio": cfg.exploration_ratio,
        "schedule": cfg.schedule,
        "budget_steps": int(cfg.total_steps),
        "steps_taken": int(t),
        "total_steps": int(t),
        "final_return": final,
        "best_return": best,
        "num_tests": len(rows),
        "wall_s": round(wall_s, 2),
        "env_steps_per_s": round(t / wall_s, 1) if wall_s > 0 else None,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def summary_line(s: dict, run_dir: str | Path) -> str:
    def f(x):
        return "n/a" if x is None else f"{x:.1f}"

    mins, secs = divmod(int(s["wall_s"]), 60)
    return (f"done: {s['algo']} on {s['env']} seed {s['seed']}: {s['steps_taken']:,} steps in "
            f"{mins}m{secs:02d}s ({s['env_steps_per_s']} steps/s); final test return {f(s['final_return'])}, "
            f"best {f(s['best_return'])}; outputs in {run_dir}")


def write_summary(run_dir: str | Path, summary: dict) -> Path:
    """``summary.json``, strict JSON (a NaN or inf is written as null)."""
    path = Path(run_dir) / "summary.json"
    path.write_text(json.dumps(_json_safe(summary), indent=2, allow_nan=False))
    return path


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return _clean(x)


def finish_run(run_dir: str | Path, cfg: RunSettings, events: list[dict], wall_s: float,
               *, echo: bool = True, **extra: Any) -> dict:
    """The tail of every finished run: summary.json (``summarise`` plus ``extra`` keys),
    tests.parquet beside tests.csv, and (if ``echo``) the one-line summary on stdout."""
    summary = summarise(cfg, events, wall_s) | extra
    try:
        import pandas as pd

        pd.read_csv(Path(run_dir) / "tests.csv").to_parquet(Path(run_dir) / "tests.parquet", index=False)
    except Exception:  # noqa: BLE001 - parquet is a convenience copy of tests.csv
        pass
    write_summary(run_dir, summary)
    if echo:
        print(summary_line(summary, run_dir), flush=True)
    return summary
