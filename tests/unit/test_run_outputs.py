"""Run-folder outputs from events alone: TensorBoard files and the summary's step counts."""

from __future__ import annotations

import pytest

from terl_ray.core import outputs
from terl_ray.service import trials
from terl_ray.algorithms.config import run_config
from terl_ray.core.outputs import TensorBoardLog, metrics_of_test, read_tensorboard, summarise

TAGS = {"test/return_mean", "test/return_max", "test/return_min", "controller/stage",
        "controller/best_individual", "pso/updates", "perf/env_steps_per_s"}


def _test(t, returns, stage=1, b=0, wall=1.0):
    return {"kind": "test", "t": t, "stage": stage, "individual": b, "returns": returns,
            "return_mean": sum(returns) / len(returns), "wall_time": wall}


def test_one_tag_mapping_for_tune_and_tensorboard():
    assert trials._metrics is outputs.metrics_of_test  # Tune reports what the run folder's files hold
    m = metrics_of_test(_test(1000, [-3.0, -1.0], stage=2, b=4, wall=4.0),
                     [{"kind": "pso"}, {"kind": "evaluation"}, {"kind": "pso"}])
    assert m == {"t": 1000, "test/return_mean": -2.0, "test/return_max": -1.0, "test/return_min": -3.0,
                 "controller/stage": 2, "controller/best_individual": 4, "pso/updates": 2,
                 "perf/env_steps_per_s": 250.0}


def test_tensorboard_files_parse_with_the_tune_tags(tmp_path):
    tb = TensorBoardLog(tmp_path)
    tb.add([{"kind": "evaluation", "t": 200}, _test(400, [-900.0]), {"kind": "pso", "t": 500}])
    tb.add([_test(800, [-500.0, -300.0], stage=2, b=1, wall=2.0)])
    tb.close()
    got = read_tensorboard(tmp_path)
    assert set(got) == TAGS
    assert got["test/return_mean"] == [(400, -900.0), (800, -400.0)]
    assert got["pso/updates"] == [(400, 0.0), (800, 1.0)]
    assert got["controller/stage"] == [(400, 1.0), (800, 2.0)]
    assert got["perf/env_steps_per_s"] == [(400, 400.0), (800, 400.0)]


def test_resumed_run_shows_only_what_its_log_holds(tmp_path):
    """A resume redoes the steps after its checkpoint: the records the first session
    wrote for them must not show beside the redone ones."""
    first = [_test(400, [-900.0]), _test(800, [-700.0]), _test(1200, [-650.0])]
    tb = TensorBoardLog(tmp_path)
    tb.add(first)
    tb.close()
    kept = first[:2]  # the checkpoint counted the tests up to t = 800
    tb = TensorBoardLog(tmp_path, history=kept)
    tb.add([_test(1200, [-600.0])])  # t = 1200 again, another result
    tb.close()
    assert read_tensorboard(tmp_path)["test/return_mean"] == [(400, -900.0), (800, -700.0), (1200, -600.0)]


def test_catch_up_writes_the_tests_the_driver_missed(tmp_path):
    log = [_test(400, [-900.0]), {"kind": "pso", "t": 500}, _test(800, [-700.0]), _test(1200, [-650.0])]
    tb = TensorBoardLog(tmp_path)
    tb.add(log[:1])  # the driver was stopped before the rest came back
    tb.catch_up(log)
    tb.close()
    got = read_tensorboard(tmp_path)
    assert [s for s, _ in got["test/return_mean"]] == [400, 800, 1200]
    assert got["pso/updates"] == [(400, 0.0), (800, 1.0), (1200, 1.0)]


def test_corrupt_file_is_refused(tmp_path):
    tb = TensorBoardLog(tmp_path)
    tb.add([_test(400, [-900.0])])
    tb.close()
    (f,) = (tmp_path / "tb").glob("events.out.tfevents.*")
    raw = bytearray(f.read_bytes())
    raw[-6] ^= 0xFF
    f.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="corrupt record"):
        read_tensorboard(tmp_path)


def test_summary_reports_budget_and_steps_taken_apart():
    cfg = run_config({"total_steps": 40_000})
    events = [{"kind": "evaluation", "t": 39_900}, _test(40_273, [-100.0], wall=100.0)]
    s = summarise(cfg, events, wall_s=100.0)
    assert (s["budget_steps"], s["steps_taken"], s["total_steps"]) == (40_000, 40_273, 40_273)
    assert s["env_steps_per_s"] == 402.7
