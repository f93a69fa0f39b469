"""The notebooks run top to bottom, unedited, against a results folder the tests made."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"


def execute(name: str, env: dict[str, str], monkeypatch) -> tuple[object, float]:
    for k, v in env.items():
        monkeypatch.setenv(k, v)  # the kernel inherits this process's environment
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    t = time.perf_counter()
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return nb, time.perf_counter() - t


def outputs(nb) -> list[dict]:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


@pytest.mark.slow
def test_analysis_notebook(runset, monkeypatch):
    nb, secs = execute("analysis.ipynb", {"TERL_RESULTS": str(runset.root)}, monkeypatch)
    outs = outputs(nb)
    assert not [o for o in outs if o.output_type == "error"]
    images = [o for o in outs if "image/png" in o.get("data", {})]
    assert len(images) == 3  # Figures 3, 4, 5
    text = "".join(o.get("text", "") for o in outs)
    assert str(runset.root) in text
    md = "".join(o.get("data", {}).get("text/markdown", "") for o in outs)
    assert "| Pendulum-v1 |" in md
    print(f"analysis.ipynb ran in {secs:.1f} s")  # a figure, not a bound: timed asserts fail on busy machines


@pytest.mark.slow
def test_first_run_notebook(monkeypatch, tmp_path):
    run_dir = tmp_path / "first"
    nb, secs = execute("first_run.ipynb", {"TERL_FIRST_RUN_DIR": str(run_dir)}, monkeypatch)
    outs = outputs(nb)
    assert not [o for o in outs if o.output_type == "error"]
    assert (run_dir / "config.yaml").is_file() and (run_dir / "tests.csv").is_file()
    assert len((run_dir / "tests.csv").read_text().splitlines()) > 2
    assert any("image/png" in o.get("data", {}) for o in outs)  # the curve
    print(f"first_run.ipynb ran in {secs:.1f} s")  # 96 s beside two training runs; a figure, not a bound
