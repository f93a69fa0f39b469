"""Submit a short TERL run to a real local Ray head with ``ray job submit``.

Run as a script (all Ray processes are its subprocesses; nothing here connects to Ray)::

    python tests/cluster/job_submit.py --out /abs/path/run [--keep-head]

It does what cluster/README.md tells a user to do, on one machine:

1. ``ray start --head --block ...`` on free ports, with a private ``--temp-dir`` and a
   private auth token (``RAY_AUTH_TOKEN_PATH``), in its own process group;
2. waits until ``ray job list`` answers;
3. ``ray job submit --address http://127.0.0.1:<dashboard> --working-dir <repo> --
   python -m terl_ray.run --out <abs path> ...`` (the job's cwd is a temporary copy of
   the repo, hence the absolute ``--out``);
4. ``ray job logs <id>`` (what ``ray job logs -f`` follows while it runs);
5. stops the head: SIGTERM to ``ray start`` (it shuts its processes down), then SIGKILL to
   whatever is left in its process group. Never ``ray stop``, which would stop every Ray
   on the machine, other users' included.

The last line of stdout is ``RESULT {json}``: return codes, the submission id, timings,
and the tails of the submit output and of the job logs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: The run the job makes: tiny, but with tests, a PSO step and checkpoints.
RUN_ARGS = [
    "--total-steps", "1200", "--pop-size", "2", "--seed", "1",
    "--set", "td3.hidden_sizes=[32,32]", "--set", "td3.batch_size=32", "--set", "td3.learning_starts=400",
    "--set", "terl.test_every=600", "--set", "terl.test_episodes=2", "--set", "checkpoint_every=600",
    "--no-progress",
]


def free_ports(n: int) -> list[int]:
    """n distinct free ports (all bound at once, so none repeats)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def tail(text: str, n: int = 4000) -> str:
    return text[-n:]


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True, help="absolute run folder for the job (must not exist)")
    p.add_argument("--timeout", type=float, default=300, help="seconds for the job")
    args = p.parse_args()
    out = Path(args.out)
    if not out.is_absolute():
        raise SystemExit("--out must be absolute: the job runs in a temporary copy of the repo")

    bindir = str(Path(sys.executable).parent)
    ray = str(Path(bindir) / "ray")
    tmp = Path(tempfile.mkdtemp(prefix="terl_js_", dir="/tmp"))  # short: socket paths are limited
    token = tmp / "auth_token"
    token.write_text(uuid.uuid4().hex)
    token.chmod(0o600)
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    # RAY_DASHBOARD_STARTUP_TIMEOUT_S: Ray gives the dashboard 60 s to register; on a loaded
    # 2-core machine (the suite beside two training runs) it took longer, and `ray start`
    # failed with "start_api_server ... Exception". The test's own timeout bounds the wait.
    env.update(PATH=bindir + os.pathsep + env.get("PATH", ""), RAY_AUTH_TOKEN_PATH=str(token),
               RAY_USAGE_STATS_ENABLED="0", RAY_DASHBOARD_STARTUP_TIMEOUT_S="240",
               PYTHONUNBUFFERED="1")  # head.log shows "Ray runtime started" when it is printed
    def start_head() -> subprocess.Popen:
        # Every port fixed: with a port of 0 the raylet waits for the agent to write it to a
        # file and aborts after 15 s, which a loaded machine misses (ray-project/ray#65983:
        # "Timed out waiting for file .../metrics_agent_port_...", seen here at load 8).
        gcs, dash, client, agent, agent_grpc, metrics, renv = free_ports(7)
        result["address"] = f"http://127.0.0.1:{dash}"
        return subprocess.Popen(
            [ray, "start", "--head", f"--port={gcs}", f"--dashboard-port={dash}", "--include-dashboard=true",
             "--dashboard-host=127.0.0.1", f"--ray-client-server-port={client}",
             f"--dashboard-agent-listen-port={agent}", f"--dashboard-agent-grpc-port={agent_grpc}",
             f"--metrics-export-port={metrics}", f"--runtime-env-agent-port={renv}", "--num-cpus=2",
             f"--temp-dir={tmp}", "--disable-usage-stats", "--block"],
            env=env, stdout=open(tmp / "head.log", "a"), stderr=subprocess.STDOUT, start_new_session=True,
        )

    def kill_head(head: subprocess.Popen) -> None:
        if head.poll() is None:
            head.send_signal(signal.SIGTERM)  # ray start --block shuts its own processes down
            try:
                head.wait(60)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(head.pid, signal.SIGKILL)  # anything left in the head's process group
        except ProcessLookupError:
            pass

    result: dict = {"temp_dir": str(tmp), "head_starts": 1}
    head = start_head()

    def stop(*_):
        raise SystemExit(143)

    signal.signal(signal.SIGTERM, stop)
    t0 = time.time()
    try:
        # Up means `ray start` says so (raylet and the job agent on it registered) and the
        # jobs API answers. The API alone is not enough: on a loaded machine it answered
        # while the head node was not yet in the GCS, and the submit then timed out
        # waiting for a job agent. Ray gives its raylet a fixed 30 s to register; a head
        # that misses it (load 50 here) exits, and gets two more tries.
        while True:
            started = "Ray runtime started" in (tmp / "head.log").read_text(errors="replace")
            if started and subprocess.run([ray, "job", "list", "--address", result["address"]], env=env,
                                          capture_output=True, text=True).returncode == 0:
                break
            if head.poll() is not None and result["head_starts"] < 3 and time.time() - t0 < 240:
                kill_head(head)
                head = start_head()
                result["head_starts"] += 1
            elif head.poll() is not None or time.time() - t0 > 240:
                result["head_log"] = tail((tmp / "head.log").read_text())
                raise RuntimeError("the Ray head did not come up")
            time.sleep(2)
        result["head_up_s"] = round(time.time() - t0, 1)

        t1 = time.time()
        sub = subprocess.run(
            [ray, "job", "submit", "--address", result["address"], "--working-dir", str(ROOT), "--",
             "python", "-m", "terl_ray.run", "--out", str(out), *RUN_ARGS],
            env=env, capture_output=True, text=True, timeout=args.timeout,
        )
        result["job_s"] = round(time.time() - t1, 1)
        result["submit_rc"] = sub.returncode
        result["submit_tail"] = tail(sub.stdout) + "\n--- stderr ---\n" + tail(sub.stderr, 2000)
        m = re.search(r"raysubmit_\w+", sub.stdout + sub.stderr)
        result["submission_id"] = m.group(0) if m else None
        if m:
            logs = subprocess.run([ray, "job", "logs", "--address", result["address"], m.group(0)],
                                  env=env, capture_output=True, text=True, timeout=60)
            result["logs_rc"] = logs.returncode
            result["logs_tail"] = tail(logs.stdout)
    finally:
        t2 = time.time()
        kill_head(head)
        result["stop_s"] = round(time.time() - t2, 1)
        if result.get("submit_rc") == 0:  # keep the head's logs when something failed
            shutil.rmtree(tmp, ignore_errors=True)
        print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
