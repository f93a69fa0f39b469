"""The learner on CUDA and with CUDA graphs, and the GPU check script.

Without a CUDA device the CUDA tests skip; what can be checked on the CPU is checked
here anyway:

- the graph path's own bookkeeping (batches packed into the static inputs, the noise,
  the warm-up before capture undone, which step kind each update replays, the loss
  sums, recapture after a load), with a fake graph that, as a real one, runs nothing
  when captured and the captured step at each replay, and refuses a replay once the
  learner holds other state tensors than at capture (where a real graph would write
  the stale ones);
- refusing ``cuda_graphs`` on the CPU; ``terl_ray.core.td3`` and ``benchmarks/gpu_check.py``
  working with torch and numpy alone (what the GPU machine has).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import subprocess
import sys
import textwrap
from dataclasses import fields, replace
from pathlib import Path

import pytest
import torch

import terl_ray.core.td3 as td3
from terl_ray.core.config import TD3Config
from terl_ray.core.td3 import TD3Learner
from tests.unit.td3_reference import (
    HOPPER,
    SMALL,
    all_state_tensors,
    check_graphs_match_eager,
    check_host_syncs,
    check_round_trip_with_graphs,
    make_batch,
)

ROOT = Path(__file__).resolve().parents[2]
NO_CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
CFG = TD3Config(hidden_sizes=(32, 24), batch_size=SMALL.batch)
# What the GPU machine lacks: the learner and the GPU check must not need any of it.
BLOCKED = ("gymnasium", "ray", "matplotlib", "yaml", "pytest", "pandas", "tqdm")


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# --------------------------------------------------------------------------- graphs faked on the CPU


class FakeGraph:
    """A captured step that runs at each replay (capture ran nothing), and only on the
    state tensors the learner held at capture."""

    def __init__(self, fn, lrn: TD3Learner):
        self.fn, self.lrn = fn, lrn
        self.bound = self._ptrs()
        self.replays = 0

    def _ptrs(self):
        # The learner's state as torch holds it (modules and optimisers), not its aliases.
        return [t.data_ptr() for t in all_state_tensors(self.lrn)]

    def replay(self):
        assert self._ptrs() == self.bound, "a graph replayed on state tensors the learner no longer holds"
        self.replays += 1
        self.fn()


class _FakeStream:
    def wait_stream(self, other):
        pass


@pytest.fixture
def fake_graphs(monkeypatch):
    """Stand fakes in for the CUDA calls of the graph path. Returns ``make(cfg, seed)``:
    a CPU learner (HOPPER sizes unless told) whose ``cuda_graphs`` runs through the fakes."""
    captured: list[FakeGraph] = []
    owner = {}
    real_capture = TD3Learner._capture

    def capture(self, *args):
        owner["lrn"] = self
        return real_capture(self, *args)

    def record(fn, stream):
        captured.append(FakeGraph(fn, owner["lrn"]))
        return captured[-1]

    monkeypatch.setattr(TD3Learner, "_capture", capture)
    monkeypatch.setattr(td3, "_record_graph", record)
    monkeypatch.setattr(torch.cuda, "Stream", lambda device=None: _FakeStream())
    monkeypatch.setattr(torch.cuda, "current_stream", lambda device=None: _FakeStream())
    monkeypatch.setattr(torch.cuda, "stream", lambda s: contextlib.nullcontext())
    monkeypatch.setattr(torch.cuda, "device", lambda d: contextlib.nullcontext())

    def make(cfg, seed, sp=HOPPER):
        cfg = replace(cfg, device="cpu")
        graphs = cfg.cuda_graphs
        lrn = sp.learner(replace(cfg, cuda_graphs=False), seed)
        if graphs:  # what the constructor sets up on CUDA
            lrn._use_graphs = True
            lrn._acc = torch.zeros(2)
            lrn._bind()
        return lrn

    make.captured = captured
    return make


def test_fake_graphed_path_equals_eager_on_the_cpu(fake_graphs):
    # Packing, static views, noise, warm-up undone, step kinds and loss sums: the graphed
    # path's bookkeeping gives the eager results (up to rounding) on the CPU.
    s = check_graphs_match_eager(TD3Config(), seed=3, make=fake_graphs)
    assert s["max_rel"] < 1e-5
    # Two batch sizes x two step kinds, each captured once and replayed per update.
    assert len(fake_graphs.captured) == 4
    assert sum(g.replays for g in fake_graphs.captured) == 3 + 1 + 4 + 3


def test_fake_graphed_capture_leaves_the_learner_unchanged(fake_graphs):
    # The warm-up steps before a capture run for real, and change the weights, targets,
    # Adam state and loss sums; capturing must leave no trace of them.
    lrn = fake_graphs(replace(CFG, cuda_graphs=True), 0, SMALL)
    lrn.updates(make_batch(SMALL, 0, k=3))  # some Adam state and targets to keep
    lrn._graphs.clear()
    before = [t.clone() for t in all_state_tensors(lrn)]
    acc, gen, it = lrn._acc.clone(), lrn.gen.get_state(), lrn.total_it
    n = SMALL.batch
    st = lrn._static[n]
    st.flat.normal_()  # a batch in the static inputs, as there is after a call
    for actor_step in (False, True):
        lrn._capture(st, lrn._dq[n], actor_step)
    assert len(fake_graphs.captured) == 4  # 2 by the call, 2 here
    for t, b in zip(all_state_tensors(lrn), before):
        assert torch.equal(t, b)
    assert torch.equal(lrn._acc, acc) and torch.equal(lrn.gen.get_state(), gen) and lrn.total_it == it


def test_fake_graphed_state_round_trip_recaptures(fake_graphs):
    check_round_trip_with_graphs(TD3Config(), seed=5, make=fake_graphs)


def test_fake_graph_catches_a_graph_kept_across_a_load(fake_graphs, monkeypatch):
    # The round trip check above would catch a learner that kept its graphs across
    # load_state_dict (its FakeGraph refuses to replay on replaced Adam tensors).
    real_bind = TD3Learner._bind

    def bind_keeping_graphs(self):
        kept = getattr(self, "_graphs", {})
        real_bind(self)
        self._graphs = kept

    monkeypatch.setattr(TD3Learner, "_bind", bind_keeping_graphs)
    with pytest.raises(AssertionError, match="no longer holds"):
        check_round_trip_with_graphs(TD3Config(), seed=5, make=fake_graphs)


# --------------------------------------------------------------------------- CUDA (skipped without one)


@NO_CUDA
@pytest.mark.parametrize("precision", ["float32"])
def test_cuda_graphs_match_eager(precision):
    check_graphs_match_eager(TD3Config(device="cuda", precision=precision))


@NO_CUDA
def test_cuda_graphs_state_round_trip_then_training_matches():
    check_round_trip_with_graphs(TD3Config(device="cuda"))


@NO_CUDA
@pytest.mark.parametrize("graphs", [False, True], ids=["eager", "graphs"])
def test_cuda_updates_sync_with_the_host_once_per_call(graphs):
    check_host_syncs(TD3Config(device="cuda", cuda_graphs=graphs))


@NO_CUDA
def test_cuda_eager_state_round_trip_with_cuda_map_location():
    # Individual.set_state loads with map_location = the learner's device, which moves
    # the generator state (a CPU ByteTensor) to CUDA too.
    import io

    a = SMALL.learner(replace(CFG, device="cuda"), 1)
    a.updates(make_batch(SMALL, 1, k=3))
    bio = io.BytesIO()
    torch.save(a.state_dict(), bio)
    c = SMALL.learner(replace(CFG, device="cuda"), 2)
    c.load_state_dict(torch.load(io.BytesIO(bio.getvalue()), weights_only=False, map_location="cuda"))
    more = make_batch(SMALL, 2, k=4)
    a.updates(more)
    c.updates(more)
    for p, q in zip(all_state_tensors(a), all_state_tensors(c)):
        assert torch.equal(p, q)


# --------------------------------------------------------------------------- the CPU side


def test_cuda_graphs_is_refused_by_the_learner_on_the_cpu():
    with pytest.raises(ValueError, match=r"td3\.cuda_graphs = True needs a CUDA device.*td3\.device: cuda"):
        SMALL.learner(replace(CFG, cuda_graphs=True), 0)
    if not torch.cuda.is_available():  # 'auto' passes validation and resolves here
        with pytest.raises(ValueError, match=r"td3\.device = 'auto' is cpu"):
            SMALL.learner(replace(CFG, cuda_graphs=True, device="auto"), 0)


def _run_blocked(code: str, *args: str, env: dict | None = None, timeout: int = 120):
    """Run ``code`` in a fresh python with the modules of BLOCKED made unimportable."""
    prelude = f"import sys\nfor m in {BLOCKED!r}:\n    sys.modules[m] = None\n"
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


def test_td3_imports_and_trains_with_torch_and_numpy_only():
    r = _run_blocked("""
        import types, numpy as np
        import terl_ray.core.td3 as td3
        assert "terl_ray.core.config" not in sys.modules
        cfg = types.SimpleNamespace(hidden_sizes=(8, 8), actor_lr=3e-4, critic_lr=3e-4, discount=0.99,
                                    tau=0.005, policy_noise=0.2, noise_clip=0.5, policy_delay=2,
                                    device="cpu", precision="float32", cuda_graphs=False)
        lrn = td3.TD3Learner(3, 2, [-1, -1], [1, 1], cfg, 0)
        g = np.random.default_rng(0)
        b = {k: g.normal(size=(2, 16, d)).astype(np.float32)
             for k, d in (("obs", 3), ("act", 2), ("rew", 1), ("next_obs", 3), ("term", 1))}
        assert lrn.updates(b) == 2 and np.isfinite(lrn.last_losses["critic_loss"])
        print("ok")
    """)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def _gpu_check_module():
    spec = importlib.util.spec_from_file_location("gpu_check", ROOT / "benchmarks" / "gpu_check.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("gpu_check", mod)  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_gpu_check_config_has_td3configs_defaults():
    # gpu_check builds its learners from a copy of TD3Config's fields (PyYAML-free).
    bench = _gpu_check_module().BenchConfig()
    names = {f.name for f in fields(bench)}
    assert names <= {f.name for f in fields(TD3Config)}
    assert {"hidden_sizes", "policy_delay", "precision", "cuda_graphs", "device", "tau"} <= names
    for name in names:
        assert getattr(bench, name) == getattr(TD3Config(), name), name


def test_gpu_check_runs_without_cuda_with_torch_and_numpy_only():
    # Its no-CUDA mode, small: CUDA hidden even where there is one.
    r = _run_blocked("""
        import runpy
        sys.argv = ["gpu_check.py"] + sys.argv[1:]
        runpy.run_path("benchmarks/gpu_check.py", run_name="__main__")
    """, "--rounds", "1", "--updates", "2", "--cpu-updates", "2", env={"CUDA_VISIBLE_DEVICES": ""})
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    out = r.stdout
    assert "no CUDA device" in out and "FAIL" not in out
    assert "ok    cpu: two updates = float64 reference, Hopper sizes" in out
    rows = [line for line in out.splitlines() if line.startswith("| CPU eager")]
    from terl_ray.core.td3 import cpu_bf16_units

    # float32, and bf16 only on a CPU with AMX (refused, so not timed, elsewhere)
    assert len(rows) == (2 if cpu_bf16_units()[0] else 1) and all(line.count(" ms") == 2 for line in rows), out


def test_fake_graphed_bf16_capture_restores_the_shadows_and_equals_eager(fake_graphs, monkeypatch):
    # bf16: the step's refreshes write the bfloat16 shadows, so the warm-up before a capture
    # changes them too; capturing must put them back, and the graphed bf16 path must give
    # the eager bf16 results.
    monkeypatch.setenv("TERL_BF16_ANY_CPU", "1")
    lrn = fake_graphs(replace(CFG, cuda_graphs=True, precision="bf16"), 0, SMALL)
    lrn.updates(make_batch(SMALL, 0, k=3))
    lrn._graphs.clear()
    shadows = [t.clone() for dst, _ in lrn._shadows.values() for t in dst]
    n = SMALL.batch
    for actor_step in (False, True):
        lrn._capture(lrn._static[n], lrn._dq[n], actor_step)
    assert all(torch.equal(t, b) for t, b in zip((t for dst, _ in lrn._shadows.values() for t in dst), shadows))
    s = check_graphs_match_eager(replace(TD3Config(), precision="bf16"), seed=3, make=fake_graphs)
    assert s["max_rel"] < 1e-5
