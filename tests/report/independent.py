"""Independent readers of run folders for the tests: plain json/yaml/csv, no terl_ray code."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import yaml


def run_dirs(root: Path) -> list[Path]:
    return sorted({p.parent.resolve() for p in Path(root).rglob("tests.csv") if (p.parent / "config.yaml").is_file()})


def config(run_dir: Path) -> dict:
    return yaml.safe_load((Path(run_dir) / "config.yaml").read_text())


def variant(cfg: dict) -> str:
    algo = cfg.get("algo", "terl")
    if algo != "terl":
        return algo
    r = float(cfg.get("terl", {}).get("ratio", 0.25))
    return {1.0: "exploration-only", 0.0: "exploitation-only", 0.25: "terl"}.get(r, f"ratio={r:g}")


def tests(run_dir: Path) -> list[dict]:
    with open(Path(run_dir) / "tests.csv", newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def stage2_t(run_dir: Path):
    for line in (Path(run_dir) / "events.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec["kind"] == "stage" and rec["stage"] == 2:
            return rec["t"]
    return None


def final_return(run_dir: Path) -> tuple[float, float]:
    """(t, return_mean) of the test with the largest t."""
    rows = tests(run_dir)
    last = max(rows, key=lambda r: r["t"])
    return last["t"], last["return_mean"]


def mean_std(xs: list[float]) -> tuple[float, float]:
    """Mean and sample std (n - 1; NaN for one value), as the report's tables give them."""
    m = sum(xs) / len(xs)
    return m, (math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else float("nan"))


def interp(x: float, xs: list[float], ys: list[float]) -> float:
    """Linear interpolation at x inside [xs[0], xs[-1]] (xs increasing)."""
    for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
        if x0 <= x <= x1:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    if x == xs[0]:
        return ys[0]
    raise ValueError(f"{x} outside [{xs[0]}, {xs[-1]}]")
