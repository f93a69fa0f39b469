"""Progress lines for logs without a terminal (terl_ray.core.progress)."""

from __future__ import annotations

import io

from terl_ray.core.progress import LineProgress, format_duration, progress_line


def test_line_format_is_rounded_with_speed_and_eta():
    line = progress_line(41_518, 300_000, 1, 169.14, 169.14, 86.2)
    # (300,000 - 41,518) / 86.2 s = 49.98 min
    assert line == "t=41,518/300,000 (13.8%) stage 1 | test 169.1 (best 169.1) | 86 steps/s | ETA 50m"
    assert progress_line(900, 1000, 2, -1429.280976530457, -120.04, 4.94) == (
        "t=900/1,000 (90.0%) stage 2 | test -1429.3 (best -120.0) | 4.9 steps/s | ETA 20s")


def test_line_before_any_test_and_past_the_budget():
    assert progress_line(0, 20_000, 1, None, None, None) == (
        "t=0/20,000 (0.0%) stage 1 | no test yet | - steps/s | ETA -")
    # A run ends up to one episode past its budget: 100%, nothing left.
    assert progress_line(20_150, 20_000, 2, -150.0, -140.0, 120.0).startswith("t=20,150/20,000 (100.0%)")
    assert progress_line(20_150, 20_000, 2, -150.0, -140.0, 120.0).endswith("| 120 steps/s | ETA 0s")


def test_durations():
    assert [format_duration(s) for s in (0, 44.6, 89, 90, 3000, 3599, 3600, 11_520, 47 * 3600, 100 * 3600)] == [
        "0s", "45s", "89s", "2m", "50m", "1h00m", "1h00m", "3h12m", "47h00m", "4d04h"]


def _test(t, r):
    return {"kind": "test", "t": t, "return_mean": r, "returns": [r], "stage": 1, "individual": 0}


def test_one_line_per_test_at_most_every_n_seconds():
    now = [100.0]
    out = io.StringIO()
    p = LineProgress(10_000, every_s=30, stream=out, clock=lambda: now[0])
    now[0] = 110.0
    assert p.update([{"kind": "evaluation", "t": 1000}], 1000, 1) is None  # no test, no line
    line = p.update([_test(1000, -900.0)], 1000, 1)
    assert line is not None and "test -900.0 (best -900.0)" in line and "100 steps/s" in line  # 1000 steps / 10 s
    now[0] = 120.0
    assert p.update([_test(2000, -500.0)], 2000, 1) is None  # 10 s after the last line
    now[0] = 140.5
    line = p.update([_test(3000, -700.0)], 3000, 1)
    assert line is not None and "test -700.0 (best -500.0)" in line  # the skipped test still counts as best
    now[0] = 141.0
    assert p.update([], 10_050, 2, done=True) is not None  # the end always prints
    assert out.getvalue().count("\n") == 3


def test_resumed_run_counts_only_this_sessions_steps_and_keeps_its_best():
    now = [0.0]
    p = LineProgress(10_000, t0=5000, stream=io.StringIO(), clock=lambda: now[0], history=[_test(4000, -10.0)])
    now[0] = 10.0
    line = p.update([_test(6000, -50.0)], 6000, 2)
    assert "(best -10.0)" in line and "100 steps/s" in line and "ETA 40s" in line
