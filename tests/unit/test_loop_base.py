"""The loops' shared base (terl_ray/loops/base.py) and the outputs every driver writes
(core/outputs.RunOutputs): a toy loop built on RunLoop alone, checked against the rules
worked out by hand; the three real loops are built on it."""

from __future__ import annotations

import csv
import math
from types import SimpleNamespace

import pytest

from terl_ray.core.errors import BufferLostError, NonFiniteError
from terl_ray.core.outputs import RunOutputs, metrics_of_test, read_tensorboard
from terl_ray.loops.base import PopulationLoop, RunLoop


def _cfg(total=2000, test_every=500, checkpoint_every=700):
    return SimpleNamespace(total_steps=total, checkpoint_every=checkpoint_every,
                           terl=SimpleNamespace(test_every=test_every))


class Toy(RunLoop):
    """300 steps an iteration; tests every test point crossed with returns [t, t + 2]."""

    def __init__(self, cfg, fail_at=None, sinks=()):
        self.cfg = cfg
        super().__init__(sinks)
        self.t = 0
        self.next_test_t = cfg.terl.test_every
        self.fail_at = fail_at
        self.saved: list[int] = []

    def _iteration(self, ev):
        self._flush(ev)
        if self.fail_at is not None and self.t >= self.fail_at:
            raise self.fail_at_error
        self.t += 300
        self.emit({"kind": "step", "t": self.t}, ev)
        due = self.tests_due()
        if due:
            self._test(ev, due=due)

    def _test(self, ev, final=False, due=()):
        self.tested(self.test_record(1, 0, [float(self.t), float(self.t + 2)], due=due, final=final), ev)

    def save_checkpoint(self, run_dir):
        self.saved.append(self.t)
        self.advance_checkpoint_mark()
        return self.checkpoint_path(run_dir)


def test_a_toy_loop_follows_the_shared_rules(tmp_path):
    order: list[str] = []

    class Log(list):
        def __call__(self, rec):
            order.append(rec["kind"])
            self.append(rec)

        def sync(self):
            order.append("sync")

    log = Log()
    loop = Toy(_cfg(), sinks=[log])
    events = loop.run(run_dir=tmp_path)
    # t after each iteration: 300, 600, ..., 2100 (the budget, 2000, is crossed by the 7th).
    steps = [e["t"] for e in events if e["kind"] == "step"]
    assert steps == list(range(300, 2101, 300))
    tests = [e for e in events if e["kind"] == "test"]
    # Test points 500, 1000, 1500, 2000: each tested at the first step count past it, the
    # record at the step it ran, due_t the point(s); a final test only if none ran at 2100.
    assert [(e["t"], e.get("due_t"), e.get("final", False)) for e in tests] == [
        (600, [500], False), (1200, [1000], False), (1500, [1500], False), (2100, [2000], False)]
    assert all(e["return_mean"] == e["t"] + 1 for e in tests)
    # Checkpoints: at the end of the iteration that crosses 700, 1400 (t = 900, 1500; 2100
    # is the last), at the end only once; each record is synced to the log before the save.
    assert loop.saved == [900, 1500, 2100]
    assert [e["t"] for e in events if e["kind"] == "checkpoint"] == [900, 1500, 2100]
    for k, kind in enumerate(order):
        if kind == "checkpoint":
            assert order[k + 1] == "sync"
    assert loop.num_events == len(events) == len(log)
    assert all(isinstance(e["wall_time"], float) for e in events)


def test_the_final_test_runs_only_where_no_test_just_ran(tmp_path):
    loop = Toy(_cfg(total=1000, test_every=400, checkpoint_every=0))
    events = loop.run()
    tests = [e for e in events if e["kind"] == "test"]
    # t: 300, 600, 900, 1200; points 400, 800, 1200 tested at 600, 900, 1200: no final one.
    assert [(e["t"], e.get("final", False)) for e in tests] == [(600, False), (900, False), (1200, False)]
    loop = Toy(_cfg(total=1000, test_every=500, checkpoint_every=0))
    tests = [e for e in loop.run() if e["kind"] == "test"]
    assert [(e["t"], e.get("due_t"), e.get("final", False)) for e in tests] == [
        (600, [500], False), (1200, [1000], False)]
    loop = Toy(_cfg(total=1000, test_every=5000, checkpoint_every=0))
    tests = [e for e in loop.run() if e["kind"] == "test"]
    assert [(e["t"], e.get("due_t"), e.get("final", False)) for e in tests] == [(1200, None, True)]


@pytest.mark.parametrize("error, reason", [
    (NonFiniteError(2, "critic loss"), "non-finite critic loss in individual 2 at t=600"),
    (BufferLostError("the replay-buffer actor died"), "the replay-buffer actor died at t=600"),
])
def test_a_failure_stops_the_run_without_a_checkpoint(tmp_path, error, reason):
    loop = Toy(_cfg(checkpoint_every=300), fail_at=600)
    loop.fail_at_error = error
    events = loop.run(run_dir=tmp_path)
    assert loop.done and loop.stopped == reason
    assert events[-1]["kind"] == "stopped" and events[-1]["reason"] == reason and events[-1]["t"] == 600
    # Checkpoints at 300 and 600 (each iteration crosses a mark), none after the stop, no final test.
    assert loop.saved == [300, 600]
    assert not any(e.get("final") for e in events)
    if isinstance(error, NonFiniteError):
        assert events[-1]["individual"] == 2 and events[-1]["quantity"] == "critic loss"


def test_loop_state_round_trips_and_queues_one_resumed_record(tmp_path):
    loop = Toy(_cfg())
    loop.run(until_t=1200)
    st = loop.loop_state()
    other = Toy(_cfg())
    other.t = 1200
    other.load_loop_state(st)
    assert (other.num_events, other.num_tests, other.last_test_t, other.next_checkpoint_t) == (
        loop.num_events, loop.num_tests, loop.last_test_t, loop.next_checkpoint_t)
    assert other.wall_time() >= st["elapsed"]
    other.queue_resumed(tmp_path / "step_0000001200", resources={"x": 1})
    ev: list[dict] = []
    other._flush(ev)
    assert [(e["kind"], e["t"], e["checkpoint"], e["resources"]) for e in ev] == [
        ("resumed", 1200, "step_0000001200", {"x": 1})]
    other._flush(ev)
    assert len(ev) == 1  # emitted once


def test_the_three_loops_share_the_base():
    from terl_ray.baselines.rllib import RLlibRun
    from terl_ray.loops.coordinator import Coordinator
    from terl_ray.loops.generations import GenerationLoop

    assert issubclass(Coordinator, PopulationLoop) and issubclass(GenerationLoop, PopulationLoop)
    assert issubclass(RLlibRun, RunLoop) and not issubclass(RLlibRun, PopulationLoop)
    # What the base writes once is nowhere written again.
    for cls in (Coordinator, GenerationLoop, RLlibRun):
        for name in ("emit", "run", "run_iteration", "finish", "checkpoint", "checkpoint_due", "wall_time",
                     "tests_due", "tested", "load_loop_state"):
            assert name not in vars(cls), f"{cls.__name__} redefines {name}"
        assert "_iteration" in vars(cls) and "_test" in vars(cls)


def _test(t, returns, **extra):
    return {"kind": "test", "t": t, "stage": 1, "individual": 0, "returns": returns,
            "return_mean": sum(returns) / len(returns), "wall_time": t / 100.0, **extra}


def test_run_outputs_write_tests_csv_and_tensorboard(tmp_path):
    out = RunOutputs(tmp_path)
    assert out.add([{"kind": "iteration", "t": 10}]) is False
    assert not (tmp_path / "tests.csv").exists()
    assert out.add([_test(500, [1.0, 3.0], train_return=-4.5)]) is True
    with open(tmp_path / "tests.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(int(r["t"]), float(r["return_mean"])) for r in rows] == [(500, 2.0)]
    # A test the driver never got back (cut off by a stop) is in the log read at the end.
    log = [*out.events, _test(1000, [5.0, 7.0])]
    out.finish(log)
    with open(tmp_path / "tests.csv", newline="") as fh:
        assert [int(r["t"]) for r in csv.DictReader(fh)] == [500, 1000]
    tb = read_tensorboard(tmp_path)
    assert tb["test/return_mean"] == [(500, 2.0), (1000, 6.0)]
    assert tb["test/return_max"] == [(500, 3.0), (1000, 7.0)]
    # train/return_mean: only where a record has the training episodes' return (RLlib).
    assert tb["train/return_mean"] == [(500, -4.5)]


def test_a_resumed_run_outputs_show_only_what_the_log_keeps(tmp_path):
    first = RunOutputs(tmp_path)
    first.add([_test(500, [1.0]), _test(1000, [2.0]), _test(1500, [3.0])])
    first.close()
    # Resumed from a checkpoint at 1000: the log keeps the first two tests; 1500 is redone.
    again = RunOutputs(tmp_path, history=[_test(500, [1.0]), _test(1000, [2.0])])
    again.add([_test(1500, [9.0])])
    again.finish(again.events)
    assert read_tensorboard(tmp_path)["test/return_mean"] == [(500, 1.0), (1000, 2.0), (1500, 9.0)]


def test_metrics_of_a_test_record():
    e = _test(2000, [1.0, 2.0, 6.0])
    m = metrics_of_test(e, [{"kind": "pso"}, {"kind": "pso"}, e])
    assert m["t"] == 2000 and m["test/return_mean"] == 3.0 and m["test/return_min"] == 1.0
    assert m["pso/updates"] == 2 and math.isclose(m["perf/env_steps_per_s"], 2000 / 20.0)
    assert "train/return_mean" not in m
    assert metrics_of_test({**e, "train_return": 7.5}, [e])["train/return_mean"] == 7.5


class _Pop:
    """A population of one whose actor is restored (by Ray, say) during the next call."""

    n = 1

    def __init__(self):
        self.pending: list[dict] = []

    def submit(self, target, method, *args):
        return (target, method)

    def gather(self, handles):
        return [[1.0, 3.0] for _ in handles]

    def restored(self):
        out, self.pending = self.pending, []
        return out


class PopToy(PopulationLoop):
    def __init__(self, cfg):
        self.cfg = cfg
        super().__init__(_Pop())
        self.t = 0
        self.next_test_t = cfg.terl.test_every

    def _iteration(self, ev):
        self._flush(ev)
        self.t += 300
        self.emit({"kind": "step", "t": self.t}, ev)

    def _test(self, ev, final=False, due=()):
        returns = self._call(0, "test")
        self.tested(self.test_record(1, 0, returns, due=due, final=final), ev)


def test_an_actor_restored_during_the_final_test_is_logged():
    loop = PopToy(_cfg(total=600, test_every=5000, checkpoint_every=0))
    events = loop.run_iteration() + loop.run_iteration()
    assert loop.done and [e["kind"] for e in events] == ["step", "step"]
    loop.pop.pending = [{"individual": 0, "reason": "node lost"}]
    ev = loop.finish()
    # The final test, then the restore that happened while it ran (no later iteration
    # would have emitted it: the run ends here).
    assert [e["kind"] for e in ev] == ["test", "restore"]
    assert ev[0]["final"] is True and ev[1] == {**ev[1], "kind": "restore", "t": 600, "individual": 0,
                                                "reason": "node lost"}
