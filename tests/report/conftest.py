"""A small set of REAL short runs, made once per test session.

TERL seed 0 comes through the real CLI (``python -m terl_ray.run`` in a subprocess, its own
local Ray); the others run in-process through the same config resolution
(``terl_ray.run.resolve_config``), ``Coordinator`` + ``LocalPopulation`` and the
``terl_ray.core.outputs`` writers, which is what the CLI does minus Ray, so the folders have
the same layout. The CLI subprocess runs while the in-process runs are made.

Layout of the session's results folder::

    results/
      single/terl-s0/            CLI
      single/terl-s1/, td3-s0/, td3-s1/
      exp/trial_00000_ratio=1.0/run/     exploration only, seed 0 (an "experiment" folder)
      exp/trial_00001_ratio=0.0/run/     exploitation only, seed 0
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: The tiny budget of the issue: 1,200 steps, n = 2, small nets, a test every 300 steps.
TINY_ARGS = [
    "--total-steps", "1200", "--pop-size", "2",
    "--set", "td3.learning_starts=200", "--set", "td3.hidden_sizes=[32,32]",
    "--set", "td3.batch_size=32", "--set", "terl.test_every=300", "--set", "terl.test_episodes=1",
]


def cli_args(out: Path, seed: int, algo: str = "terl", ratio: float | None = None) -> list[str]:
    tiny = list(TINY_ARGS)
    if algo == "td3":  # TD3 is n = 1: the run CLI refuses another --pop-size
        i = tiny.index("--pop-size")
        del tiny[i:i + 2]
    args = ["--out", str(out), "--seed", str(seed), *tiny, "--no-progress"]
    if algo != "terl":
        args += ["--algo", algo]
    if ratio is not None:
        args += ["--ratio", str(ratio)]
    return args


def run_in_process(out: Path, argv: list[str]) -> Path:
    """The CLI's run without Ray: same config resolution, same writers."""
    from terl_ray.loops.coordinator import Coordinator, LocalPopulation
    from terl_ray.core.outputs import EventLog, summarise, write_config, write_summary, write_tests_csv
    from terl_ray.run import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(argv))
    out.mkdir(parents=True)
    write_config(out, cfg)
    log = EventLog(out / "events.jsonl")
    t0 = time.perf_counter()
    try:
        events = Coordinator(cfg, LocalPopulation(cfg), sinks=[log]).run()
    finally:
        log.close()
    write_tests_csv(out, events)
    write_summary(out, summarise(cfg, events, time.perf_counter() - t0))
    return out


@dataclass
class RunSet:
    root: Path          # the whole results folder
    single: Path        # the four TERL/TD3 runs
    exp: Path           # the experiment folder with the two ablation runs
    cli_run: Path       # the run that came through the CLI
    terl: list[Path]
    td3: list[Path]
    exploration_only: Path
    exploitation_only: Path


@pytest.fixture(scope="session")
def runset(tmp_path_factory) -> RunSet:
    root = tmp_path_factory.mktemp("results")
    single, exp = root / "single", root / "exp"
    single.mkdir()
    cli_out = single / "terl-s0"
    env = dict(os.environ, RAY_DEDUP_LOGS="0", PYTHONWARNINGS="ignore")
    proc = subprocess.Popen([sys.executable, "-m", "terl_ray.run", *cli_args(cli_out, 0)], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        terl1 = run_in_process(single / "terl-s1", cli_args(single / "terl-s1", 1))
        td3 = [run_in_process(single / f"td3-s{s}", cli_args(single / f"td3-s{s}", s, algo="td3")) for s in (0, 1)]
        x1 = exp / "trial_00000_ratio=1.0" / "run"
        x0 = exp / "trial_00001_ratio=0.0" / "run"
        run_in_process(x1, cli_args(x1, 0, ratio=1.0))
        run_in_process(x0, cli_args(x0, 0, ratio=0.0))
        out, _ = proc.communicate(timeout=600)
    except BaseException:
        proc.kill()
        raise
    assert proc.returncode == 0, f"the CLI run failed (rc {proc.returncode}):\n{out[-3000:]}"
    return RunSet(root=root, single=single, exp=exp, cli_run=cli_out, terl=[cli_out, terl1], td3=td3,
                  exploration_only=x1, exploitation_only=x0)
