"""Lose worker nodes under a running population on a local multi-node Ray cluster.

Run as a script (its own process: it starts and connects to its own cluster)::

    python tests/cluster/node_loss.py --out /tmp/terl-node-loss [--default-health-check]
    python tests/cluster/node_loss.py --out /tmp/erl-node-loss --algo erl   # erl, cemrl, pderl, erl-re2

For a generation method (``--algo``) the population is the method's (:data:`GEN_CFG`: 2 or 3
members, plus the RL agent where the method has one) on the same three 1-CPU nodes, the
losses hit the generation in flight, and the log must replay with the method's checker.

A head and two workers (``ray.cluster_utils.Cluster``, 1 CPU each) run a population of 2
(1 CPU each: the auto share, cluster CPUs / n capped at 1), so the individuals must sit on
two different nodes and one node is free. The coordinator and the buffer are pinned to
this driver's node, the head. Then, while an iteration is in flight:

1. after the first checkpoint, the worker that hosts an individual is killed (SIGKILL of
   all its processes): there is room on the free node, the replacement goes there;
2. after the next checkpoint, the other worker (it now hosts the other individual) is
   killed: only the head is left and it is full, so the replacement has to share its core.

The run must finish with a complete event log. The last line of stdout is
``RESULT {json}``: placement before/after, the restore events, and for each loss the
seconds from the node's removal to the failure's detection, to the restore being done, and
to the end of the iteration that restored it, then the next iteration's duration; env
steps collected again by retried calls and updates really lost.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.integration.test_erl_family import TINY  # noqa: E402 - after the path fix

#: Fast failure detection, for tests only: the GCS declares a node dead after ~1.5 s of
#: failed health checks (library and Ray defaults are untouched).
FAST_HEALTH_CHECK = {
    "health_check_initial_delay_ms": 0,
    "health_check_period_ms": 500,
    "health_check_timeout_ms": 500,
    "health_check_failure_threshold": 3,
}

CFG = {
    "env": "Pendulum-v1",
    # Long enough that the second removal (after the checkpoint at 1,600 or 2,400) leaves
    # iterations that call the lost individual: with 3,000 the run could end first.
    "total_steps": 4200,
    "seed": 5,
    "schedule": "sequential",
    "checkpoint_every": 600,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32},
    "terl": {"pop_size": 2, "test_every": 600, "test_episodes": 2},
}


#: The generation methods' runs: test_erl_family's tiny configs, with smaller populations.
#: Three individuals (two members and the RL agent; CEM-RL: three members) on three 1-CPU
#: nodes at the auto share (1 CPU each): no node is free, so every replacement shares a
#: surviving node's core (an explicit share would wait for room instead).
GEN_CFG = {**TINY, "total_steps": 4000, "seed": 5, "checkpoint_every": 800,
           "terl": {**TINY["terl"], "test_every": 800},
           "erl": {**TINY["erl"], "pop_size": 2}, "cemrl": {**TINY["cemrl"], "pop_size": 3},
           "pderl": {**TINY["pderl"], "pop_size": 2}, "erl_re2": {**TINY["erl_re2"], "pop_size": 2}}


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True, help="run folder (created)")
    p.add_argument("--algo", default="terl", choices=["terl", "erl", "cemrl", "pderl", "erl-re2"])
    p.add_argument("--default-health-check", action="store_true",
                   help="keep Ray's default node health checks (slower detection)")
    p.add_argument("--delay", type=float, default=0.05,
                   help="seconds into an iteration at which the node is removed")
    args = p.parse_args()

    import signal

    import ray
    from ray.cluster_utils import Cluster

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a killed test still shuts the cluster down

    from terl_ray.service.actors import start_coordinator
    from terl_ray.algorithms.config import run_config

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = run_config(CFG) if args.algo == "terl" else run_config({**GEN_CFG, "algo": args.algo})
    temp_dir = tempfile.mkdtemp(prefix="terl_nl_", dir="/tmp")
    system_config = {} if args.default_health_check else FAST_HEALTH_CHECK
    cluster = Cluster(initialize_head=True, enable_token_auth=False, head_node_args={
        "num_cpus": 1, "include_dashboard": False, "temp_dir": temp_dir, "_system_config": system_config})
    result: dict = {"health_check": "default" if args.default_health_check else "fast"}
    try:
        workers = [cluster.add_node(num_cpus=1, wait=False) for _ in range(2)]
        cluster.wait_for_nodes(timeout=120)
        ray.init(address=cluster.address, log_to_driver=False)
        head = cluster.head_node.node_id
        result["driver_on_head"] = ray.get_runtime_context().get_node_id() == head
        names = {head: "head", workers[0].node_id: "worker1", workers[1].node_id: "worker2"}
        by_id = {w.node_id: w for w in workers}

        coord = start_coordinator(cfg, out)
        events: list[dict] = []
        nodes = ray.get(coord.individual_nodes.remote())
        result["nodes_before"] = [names[n] for n in nodes]
        result["coordinator_node"] = names[ray.get(coord.__ray_call__.remote(
            lambda self: ray.get_runtime_context().get_node_id()))]
        losses: list[dict] = []
        t_iter: list[float] = []
        ckpts_seen = 0
        after: dict | None = None
        while not ray.get(coord.progress.remote())["done"]:
            n_ckpt = sum(e["kind"] == "checkpoint" for e in events)
            victims = [w for w in by_id if w in nodes and w in {x.node_id for x in cluster.worker_nodes}]
            if len(losses) < 2 and n_ckpt > ckpts_seen and victims:
                ckpts_seen = n_ckpt
                victim = victims[0]
                lost = [i for i, n in enumerate(nodes) if n == victim]
                t_before = ray.get(coord.progress.remote())["t"]
                last_ckpt = max(e["t"] for e in events if e["kind"] == "checkpoint")
                ref = coord.run_iteration.remote()
                time.sleep(args.delay)
                t_rm = time.time()
                cluster.remove_node(by_id[victim], allow_graceful=False)
                print(f"removed {names[victim]} hosting {lost} at t={t_before}", file=sys.stderr, flush=True)
                # Until the lost individuals are restored: the iteration in flight, or a
                # later one if it made no further call to them.
                mine: list[dict] = []
                for k in range(1, 6):
                    new = ray.get(ref)
                    events.extend(new)
                    mine += [e for e in new if e["kind"] == "restore"]
                    if {e["individual"] for e in mine} >= set(lost) or ray.get(coord.progress.remote())["done"]:
                        break
                    ref = coord.run_iteration.remote()
                t_done = time.time()
                nodes = ray.get(coord.individual_nodes.remote())
                loss = {"node": names[victim], "individuals": lost, "t_before": t_before,
                        "last_checkpoint_t": last_ckpt, "restored": [e["individual"] for e in mine],
                        "iterations_until_restored": k,
                        "iteration_done_s_after_removal": round(t_done - t_rm, 3),
                        "nodes_after": [names.get(n, n) for n in nodes]}
                if mine:
                    loss["detected_s_after_removal"] = round(min(e["detected_at"] for e in mine) - t_rm, 3)
                    loss["restore_done_s_after_removal"] = round(max(e["restored_at"] for e in mine) - t_rm, 3)
                    loss["replacement_cpus"] = [e["cpus"] for e in mine]
                losses.append(loss)
                after = loss  # the next ordinary iteration shows the run back at speed
                ckpts_seen = sum(e["kind"] == "checkpoint" for e in events)
                continue
            t0 = time.time()
            events.extend(ray.get(coord.run_iteration.remote()))
            t_iter.append(time.time() - t0)
            if after is not None:
                after["next_iteration_s"], after = round(t_iter[-1], 3), None
        infos = ray.get(coord.perf.remote())["individuals"]
        ray.get(coord.shutdown.remote())

        restores = [e for e in events if e["kind"] == "restore"]
        # Env steps collected again by retried calls (the lost attempt's episode never
        # reached the buffer), as the restore events report them.
        redone = sum(r.get("retried_steps", 0) for r in restores)
        # Updates really lost: those the coordinator saw complete on an individual minus
        # those its (restored) actor holds. Calls in flight at the loss come on top.
        if args.algo == "terl":
            done_by = [sum(e["updates"] for e in events if e["kind"] == "evaluation" and e["trained"] == i)
                       for i in range(cfg.terl.pop_size)]
            lost_true = sum(d - info["updates"] for d, info in zip(done_by, infos))
        else:  # a generation method's log counts no updates per individual
            done_by, lost_true = None, None
        result.update({
            "restores": [{k: v for k, v in r.items() if k != "wall_time"} for r in restores],
            "losses": losses,
            "steps_redone": redone,
            "lost_updates_reported": sum(r.get("lost_updates", 0) for r in restores),
            "lost_updates": lost_true,
            "updates_done": done_by,
            "iteration_s_median": round(sorted(t_iter)[len(t_iter) // 2], 3) if t_iter else None,
            "final_t": max(e["t"] for e in events),
            "test_ts": [e["t"] for e in events if e["kind"] == "test"],
            "num_events": len(events),
        })
        from tests.unit.replay import check_event_log

        try:
            if args.algo == "terl":
                check_event_log(events, pop_size=cfg.terl.pop_size, total_steps=cfg.total_steps,
                                ratio=cfg.terl.ratio, learning_starts=cfg.td3.learning_starts,
                                pso_intervals=(cfg.pso.interval_stage1, cfg.pso.interval_stage2),
                                test_every=cfg.terl.test_every, exact_training=True,
                                copy_rule=cfg.terl.copy_rule)
            else:
                from tests.integration.test_erl_family import replay

                replay(events, cfg)
            result["replay_check"] = "ok"
        except AssertionError as exc:
            result["replay_check"] = f"failed: {exc}"
        (out / "events_collected.json").write_text(json.dumps(events))
    finally:
        ray.shutdown()
        cluster.shutdown()
    if result.get("replay_check") == "ok":  # keep the cluster's logs when something failed
        shutil.rmtree(temp_dir, ignore_errors=True)
    else:
        result["temp_dir"] = temp_dir
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
