"""Cluster use: a real Ray head with ``ray job submit``, lost worker nodes, and the configs.

Every Ray cluster runs in a subprocess (``job_submit.py``, ``node_loss.py`` here): the rest
of the suite keeps a session-wide ``ray.init(address='local')`` in this process, and a
process can only be connected to one Ray.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
CLUSTER = ROOT / "cluster"

try:  # the independent replay checker of Algorithm 1 (tests/unit/replay.py)
    from tests.unit.replay import check_event_log
except ImportError:  # pragma: no cover
    check_event_log = None


def run_script(name: str, *args: str, timeout: float) -> tuple[dict, str]:
    """Run a helper script; on timeout SIGTERM it (it then shuts its cluster down)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    proc = subprocess.Popen([sys.executable, str(HERE / name), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        pytest.fail(f"{name} timed out after {timeout} s:\n{out[-5000:]}")
    lines = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, f"{name} failed (rc {proc.returncode}):\n{out[-5000:]}"
    return json.loads(lines[-1][len("RESULT "):]), out


def leftover_processes(marker: str) -> list[str]:
    ps = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout
    return [ln for ln in ps.splitlines() if marker in ln]


# --------------------------------------------------------------------------- 1. ray job submit


@pytest.mark.slow
def test_job_submit_to_a_real_head(tmp_path):
    """`ray job submit --working-dir <repo> -- python -m terl_ray.run --out <abs>` on a head
    started with `ray start --head`: the job succeeds and leaves a complete run folder."""
    out = tmp_path / "run"
    r, _ = run_script("job_submit.py", "--out", str(out), timeout=600)
    print(json.dumps({k: v for k, v in r.items() if not k.endswith("tail")}, indent=1))
    assert r["submit_rc"] == 0, r["submit_tail"]
    assert re.search(r"Job 'raysubmit_\w+' succeeded", r["submit_tail"])
    logs = r["logs_tail"]
    assert "Connecting to existing Ray cluster" in logs  # joined the head through $RAY_ADDRESS
    assert "Started a local Ray instance" not in logs
    assert "done: terl on Pendulum-v1 seed 1: 1,200 steps" in logs
    assert not leftover_processes(r["temp_dir"]), "Ray processes outlived the head's shutdown"

    from terl_ray.core.checkpoints import list_checkpoints
    from terl_ray.core.outputs import read_events

    for name in ("config.yaml", "events.jsonl", "tests.csv", "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["total_steps"] == 1200 and cfg["terl"]["pop_size"] == 2 and cfg["td3"]["hidden_sizes"] == [32, 32]
    ckpts = list_checkpoints(out)
    assert [c.name for c in ckpts] == ["step_0000000800", "step_0000001200"]
    last = ckpts[-1]
    for name in ("buffer.npz", "coordinator.json", "config.json", "individuals/0.pt", "individuals/1.pt"):
        assert (last / name).is_file(), name
    events = read_events(out / "events.jsonl")
    # Iteration 0 (4 episodes, t 0-800, parallel) crosses the point 600: b is tested after
    # it, recorded at the step it ran; then the test at 1200, where the run ends.
    tests = [e for e in events if e["kind"] == "test"]
    assert [e["t"] for e in tests] == [800, 1200] and tests[0]["due_t"] == [600]
    assert max(e["t"] for e in events) == 1200
    summary = json.loads((out / "summary.json").read_text())
    assert summary["total_steps"] == 1200
    assert check_event_log is not None, "tests/unit/replay.py is missing"
    check_event_log(events, pop_size=2, total_steps=1200, ratio=cfg["terl"]["ratio"],
                    learning_starts=400, pso_intervals=(cfg["pso"]["interval_stage1"], cfg["pso"]["interval_stage2"]),
                    test_every=600, exact_training=False)  # the default schedule is parallel


# --------------------------------------------------------------------------- 2. lost nodes


def check_losses(losses: list[dict], restores: list[dict]) -> None:
    """One or two node losses, each lost individual restored once, never on its lost node;
    prints each loss's recovery time (a number to read, not a bound: it follows the load)."""
    assert 1 <= len(losses) <= 2, f"{len(losses)} node losses recorded, expected 1 or 2"
    assert len(restores) == sum(len(x["individuals"]) for x in losses), \
        f"{len(restores)} restore events for {sum(len(x['individuals']) for x in losses)} lost individuals"
    for k, loss in enumerate(losses):
        assert loss["individuals"] and sorted(loss["restored"]) == sorted(loss["individuals"]), \
            f"loss {k}: individuals {loss['individuals']} lost, {loss['restored']} restored"
        assert loss["node"] not in loss["nodes_after"], \
            f"loss {k}: a replacement runs on the removed node {loss['node']} ({loss['nodes_after']})"
        print(f"loss {k}: the iteration or generation finished {loss['iteration_done_s_after_removal']:.1f} s "
              f"after the node's removal")


@pytest.mark.slow
def test_lost_worker_nodes_are_survived(tmp_path):
    """Head + 2 workers (1 CPU each), n = 2. After a checkpoint the worker under an
    individual is killed mid-iteration (a free node has room for the replacement), after
    the next one the other worker (no room left: the replacement shares the head's core).
    The run finishes with a valid, complete event log and one restore per lost individual,
    each from the last checkpoint."""
    r, _ = run_script("node_loss.py", "--out", str(tmp_path / "run"), timeout=420)
    print(json.dumps(r, indent=1))
    from tests.cluster.node_loss import CFG

    assert r["driver_on_head"] and r["coordinator_node"] == "head", \
        f"driver on head: {r['driver_on_head']}, coordinator on {r['coordinator_node']!r}"
    assert len(set(r["nodes_before"])) == 2, f"individuals not spread over two nodes: {r['nodes_before']}"
    losses, restores = r["losses"], r["restores"]
    # The second removal needs a surviving worker that still hosts an individual; where
    # the first replacement landed (the free worker or the head) decides whether it does.
    check_losses(losses, restores)
    first = losses[0]
    # The free node has room for the whole share; whether Ray's resource view already
    # shows it free at restore time depends on its update lag under load, and then the
    # replacement shares a core (0.0) instead. Either way it must have been scheduled.
    assert first["replacement_cpus"] in ([1.0], [0.0]), f"first replacement holds {first['replacement_cpus']} CPUs"
    if len(losses) == 2:
        second = losses[1]
        assert second["replacement_cpus"] == [0.0] and second["nodes_after"] == ["head", "head"], \
            f"second replacement: {second['replacement_cpus']} CPUs on {second['nodes_after']}"
    episode = 200  # Pendulum-v1's time limit
    pending = iter(restores)  # in event order, loss by loss
    for loss in losses:
        for _ in loss["individuals"]:
            rec = next(pending)
            assert rec["individual"] in loss["individuals"], f"restore of {rec['individual']}, lost {loss['individuals']}"
            assert rec["restored_from_t"] == loss["last_checkpoint_t"], \
                f"individual {rec['individual']} restored from t={rec['restored_from_t']}, last checkpoint {loss['last_checkpoint_t']}"
            assert rec["reason"] and rec["retried_call"], f"restore record without reason or call: {rec}"
            expected = episode if rec["retried_call"] in ("evaluate", "run_slot") else 0
            assert rec["retried_steps"] == expected, \
                f"{rec['retried_steps']} steps retried for a {rec['retried_call']!r} call, expected {expected}"
    assert r["steps_redone"] <= episode * len(restores), f"{r['steps_redone']} steps redone for {len(restores)} restores"
    # Updates really lost are at most those made since the checkpoint: the loss hit the
    # iteration right after it (4 slots of <= 200 steps, one update per step).
    assert 0 <= r["lost_updates"] <= len(restores) * 4 * episode, f"{r['lost_updates']} updates lost"
    assert r["replay_check"] == "ok", f"the event log does not replay: {r['replay_check']}"
    assert r["final_t"] == CFG["total_steps"], f"the run ended at t={r['final_t']}"
    every = CFG["terl"]["test_every"]
    assert r["test_ts"] == list(range(every, CFG["total_steps"] + 1, every)), f"tests at {r['test_ts']}"


# --------------------------------------------------------------------------- 3. the configs

IMAGE_TAG_RE = re.compile(r"docker build -f cluster/Dockerfile -t (\S+) \.")


def dockerfile() -> dict:
    text = (CLUSTER / "Dockerfile").read_text()
    base = re.search(r"^ARG RAY_IMAGE=(\S+)$", text, re.M).group(1)
    m = re.fullmatch(r"rayproject/ray:(\d+\.\d+\.\d+)-py(\d+)-cpu", base)
    assert m, f"the Dockerfile's base should be an official CPU rayproject/ray image, not {base}"
    assert re.search(r"^FROM \$\{RAY_IMAGE\}$", text, re.M)
    tag = IMAGE_TAG_RE.search(text)
    assert tag, "the Dockerfile documents no `docker build -f cluster/Dockerfile -t NAME:TAG .`"
    return {"text": text, "ray": m.group(1), "py": m.group(2), "image": tag.group(1)}


def pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def load_all(path: Path) -> list[dict]:
    docs = [d for d in yaml.safe_load_all(path.read_text()) if d is not None]
    assert docs, path
    return docs


def test_dockerfile_matches_the_project():
    from packaging.requirements import Requirement

    d = dockerfile()
    proj = pyproject()
    ray_req = next(Requirement(r) for r in proj["dependencies"] if Requirement(r).name == "ray")
    assert ray_req.specifier.contains(d["ray"]), f"Ray {d['ray']} does not satisfy pyproject's {ray_req}"
    assert d["py"] == "311"
    assert d["image"] == f"terl-ray:{proj['version']}"  # the image is tagged with the project version
    for src in ("pyproject.toml", "scripts/", "terl_ray/", "tune_configs/"):
        assert re.search(rf"^COPY .*\b{re.escape(src)}", d["text"], re.M), src
        assert (ROOT / src.rstrip("/")).exists(), src
    assert re.search(r"^RUN .*scripts/install\.sh", d["text"], re.M)
    ignore = (CLUSTER / "Dockerfile.dockerignore").read_text().split()
    assert "runs" in ignore and ".git" in ignore


def test_aws_cluster_yaml_is_valid_for_the_launcher():
    from ray.autoscaler._private.util import prepare_config, validate_config

    cfg = load_all(CLUSTER / "aws.yaml")[0]
    validate_config(cfg)  # the installed Ray's cluster-launcher schema
    validate_config(prepare_config(cfg))
    d = dockerfile()
    assert cfg["docker"]["image"] == f"rayproject/ray:{d['ray']}-py{d['py']}-cpu"
    types = cfg["available_node_types"]
    head = types[cfg["head_node_type"]]
    assert head["resources"] == {"CPU": 0}  # no individual competes with driver/coordinator/buffer
    workers = {k: v for k, v in types.items() if k != cfg["head_node_type"]}
    cpu = [v for v in workers.values() if "docker" not in v]
    gpu = [v for v in workers.values() if "docker" in v]
    assert cpu and all(v["max_workers"] > v["min_workers"] for v in cpu)  # autoscaling CPU workers
    assert len(gpu) == 1 and gpu[0]["min_workers"] == 0  # optional GPU type
    assert gpu[0]["docker"]["worker_image"] == f"rayproject/ray:{d['ray']}-py{d['py']}-gpu"
    (remote, local), = cfg["file_mounts"].items()
    assert local == "."  # the project directory (ray up runs from the repository root)
    assert any(re.fullmatch(rf"cd {re.escape(remote)} && scripts/install\.sh", c) for c in cfg["setup_commands"])
    assert ".gitignore" in cfg["rsync_filter"]  # runs/ and virtualenvs are not synced
    assert cfg.get("auth_mode", "token") == "token"
    with pytest.raises(Exception):  # the schema check is real
        validate_config({**cfg, "no_such_field": 1})


def _containers(spec: dict) -> list[dict]:
    groups = [spec["headGroupSpec"]] + list(spec.get("workerGroupSpecs", []))
    return [c for g in groups for c in g["template"]["spec"]["containers"]]


def _mounts(group: dict) -> dict[str, str]:
    """mountPath -> claimName of a group's PVC mounts."""
    pod = group["template"]["spec"]
    claims = {v["name"]: v["persistentVolumeClaim"]["claimName"] for v in pod.get("volumes", [])
              if "persistentVolumeClaim" in v}
    return {m["mountPath"]: claims[m["name"]] for c in pod["containers"] for m in c.get("volumeMounts", [])
            if m["name"] in claims}


def _under(path: str, mounts: dict[str, str]) -> bool:
    return any(path == m or path.startswith(m.rstrip("/") + "/") for m in mounts)


def test_kuberay_manifests_are_consistent():
    d = dockerfile()
    storage = load_all(CLUSTER / "kuberay" / "storage.yaml")
    (pvc,) = storage
    assert pvc["kind"] == "PersistentVolumeClaim" and "ReadWriteMany" in pvc["spec"]["accessModes"]
    found = {}
    for name in ("raycluster.yaml", "rayjob-run.yaml", "rayjob-tune.yaml"):
        (doc,) = load_all(CLUSTER / "kuberay" / name)
        assert doc["apiVersion"] == "ray.io/v1"
        spec = doc["spec"] if doc["kind"] == "RayCluster" else doc["spec"]["rayClusterSpec"]
        assert spec["rayVersion"] == d["ray"], name
        assert spec["authOptions"]["mode"] == "token", name  # Ray 2.61 needs a token
        images = {c["image"] for c in _containers(spec)}
        assert images == {d["image"]}, f"{name}: {images} != the Dockerfile's {d['image']}"
        assert spec["headGroupSpec"]["rayStartParams"]["num-cpus"] == "0", name
        head_mounts = _mounts(spec["headGroupSpec"])
        assert set(head_mounts.values()) == {pvc["metadata"]["name"]}, name
        assert all(w["maxReplicas"] > w["minReplicas"] for w in spec["workerGroupSpecs"]), name
        found[name] = (doc, spec, head_mounts)
    assert found["raycluster.yaml"][0]["kind"] == "RayCluster"

    from terl_ray import run as run_cli
    from terl_ray.service import tune as tune_cli
    from terl_ray.core.envs import check_env
    from terl_ray.service.experiment import load_experiment

    # The RayJob of one run: the project's CLI accepts it and its config is valid.
    doc, spec, head_mounts = found["rayjob-run.yaml"]
    assert doc["kind"] == "RayJob"
    argv = shlex.split(doc["spec"]["entrypoint"])
    assert argv[:3] == ["python", "-m", "terl_ray.run"], argv
    args = run_cli.build_parser().parse_args(argv[3:])
    cfg = run_cli.resolve_config(args)  # validates every field ...
    check_env(cfg.env)  # ... and the environment (a known id with a Box action space)
    assert cfg.resources.cpus_per_individual == 1.0  # autoscaling cluster: a real CPU demand
    assert args.out and Path(args.out).is_absolute() and _under(args.out, head_mounts), args.out

    # The RayJob of the grid: an existing tune_configs file, --storage on the shared volume.
    doc, spec, head_mounts = found["rayjob-tune.yaml"]
    argv = shlex.split(doc["spec"]["entrypoint"])
    assert argv[:3] == ["python", "-m", "terl_ray.tune"], argv
    targs = tune_cli.build_parser().parse_args(argv[3:])
    workdir = re.search(r"^WORKDIR (\S+)$", d["text"], re.M).group(1)
    assert targs.config == f"{workdir}/tune_configs/paper_mujoco.yaml"
    local = ROOT / Path(targs.config).relative_to(workdir)
    exp = load_experiment(str(local))
    assert len(exp.trials) == 30
    for group in [spec["headGroupSpec"], *spec["workerGroupSpecs"]]:  # every pod sees --storage
        assert _under(targs.storage, _mounts(group)), group.get("groupName", "head")


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["erl", "cemrl", "pderl", "erl-re2"])
def test_lost_worker_node_under_a_generation_method(tmp_path, algo):
    """The same 3-node cluster under a population method: a worker hosting members is
    killed in the generation after the first checkpoint (and, where one is left hosting a
    member, the other after the next). The run finishes at its budget, every lost member
    is restored from the last checkpoint on a surviving node, and the log replays with
    the method's checker (nothing counted twice, no generation lost)."""
    r, _ = run_script("node_loss.py", "--out", str(tmp_path / "run"), "--algo", algo, timeout=600)
    print(json.dumps(r, indent=1))
    from tests.cluster.node_loss import GEN_CFG

    losses, restores = r["losses"], r["restores"]
    check_losses(losses, restores)
    for rec in restores:
        assert rec["reason"] and rec["retried_call"], f"restore record without reason or call: {rec}"
    assert r["replay_check"] == "ok", f"the event log does not replay: {r['replay_check']}"
    assert r["final_t"] >= GEN_CFG["total_steps"], f"the run ended at t={r['final_t']}"
