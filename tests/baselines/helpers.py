"""Checks of the shared run-folder format (terl_ray/core/outputs.py) used by every baseline."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import yaml

from terl_ray.core.outputs import TEST_COLUMNS, read_events

TEST_KEYS = {"kind", "t", "stage", "individual", "returns", "return_mean", "wall_time"}


def assert_shared_format(run_dir: Path, algo: str, env: str, seed: int, total_steps: int,
                         test_episodes: int, complete: bool = True) -> list[dict]:
    """config.yaml names algo/env/seed; events.jsonl test records; tests.csv mirrors them
    row for row; summary.json agrees. Returns the test records."""
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert (cfg["algo"], cfg["env"], cfg["seed"]) == (algo, env, seed)
    tests = [e for e in read_events(run_dir / "events.jsonl") if e["kind"] == "test"]
    assert tests, f"{run_dir}: no test records"
    for e in tests:
        assert TEST_KEYS <= set(e), f"test record lacks {TEST_KEYS - set(e)}"
        assert len(e["returns"]) == test_episodes
        assert abs(e["return_mean"] - sum(e["returns"]) / len(e["returns"])) < 1e-6
    ts = [e["t"] for e in tests]
    assert ts == sorted(ts) and len(set(ts)) == len(ts), f"test steps repeat or go back: {ts}"
    with open(run_dir / "tests.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == TEST_COLUMNS
        rows = list(reader)
    assert [int(r["t"]) for r in rows] == ts
    assert [float(r["return_mean"]) for r in rows] == [e["return_mean"] for e in tests]
    if complete:
        assert ts[-1] >= total_steps
        s = json.loads((run_dir / "summary.json").read_text())
        assert (s["algo"], s["env"], s["seed"]) == (algo, env, seed)
        assert s["total_steps"] >= total_steps and s["final_return"] == tests[-1]["return_mean"]
    return tests
