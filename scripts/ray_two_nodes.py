"""An ablation on a two-node Ray cluster on this machine, with the second node stopped mid-step.

Starts a Ray head (1 CPU) and a second node (1 CPU, its own process group), points ``lbw serve``
at the head (``LBW_EXECUTOR=ray``, 2 task slots), submits a small ablation, waits until a step is
running on the second node, kills that node's processes (SIGKILL to its process group, as a lost
machine would be), and follows the ablation to its end. Prints every job's node and attempts,
the stopped job's log, and whether nothing was lost (every job succeeded, the stopped one on its
second attempt elsewhere). docs/service.md shows an output.

    pip install '.[ray]'        # in the environment that runs this script
    python scripts/ray_two_nodes.py --runs /tmp/lbw-ray-demo --json

It runs ``ray stop --force`` before and after: that stops every Ray process of this user on the
machine, so do not run it beside a Ray cluster of your own.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

SPEC: dict[str, Any] = {  # long enough steps that one is caught running on the second node
    "variants": ["ego", "lbw"],
    "budgets": [0.5],
    "seeds": [0, 1],
    "suites": ["nc-empty"],
    "episodes": 2,
    "sample_budget": 4000,
    "validate_models": False,
    "record_episodes": 0,
}
FINAL = {"succeeded", "failed", "cancelled"}


def _ray_cli() -> str:
    found = Path(sys.executable).with_name("ray")
    if not found.exists():
        sys.exit("no `ray` next to this Python: pip install '.[ray]' in this environment")
    return str(found)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(what: str, check, timeout: float, every: float = 0.5) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (value := check()) is not None:
            return value
        time.sleep(every)
    raise SystemExit(f"timed out after {timeout:.0f} s waiting for {what}")


def _alive_nodes(address: str) -> list[dict[str, Any]]:
    import ray

    ray.init(address=address, logging_level="ERROR", log_to_driver=False)
    try:
        return [n for n in ray.nodes() if n.get("Alive")]
    finally:
        ray.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True, help="a new or empty runs folder (both nodes see it)")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = ap.parse_args()
    if args.runs.exists() and any(args.runs.iterdir()):
        sys.exit(f"{args.runs} is not empty: give a new folder, so the steps really run")
    args.runs.mkdir(parents=True, exist_ok=True)
    ray = _ray_cli()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "LBW_RUNS_DIR": str(args.runs.resolve())}
    if not (Path.home() / ".ray" / "auth_token").exists() and "RAY_AUTH_TOKEN_PATH" not in env:
        subprocess.run([ray, "get-auth-token", "--generate"], env=env, check=True, capture_output=True)
    gcs, node_port, api_port = _free_port(), _free_port(), _free_port()
    address = f"127.0.0.1:{gcs}"
    logs = args.runs / "cluster-logs"
    logs.mkdir()
    subprocess.run([ray, "stop", "--force"], env=env, capture_output=True)
    started = time.monotonic()
    second: subprocess.Popen | None = None
    service: subprocess.Popen | None = None
    try:
        subprocess.run(
            [ray, "start", "--head", "--num-cpus", "1", "--port", str(gcs), "--include-dashboard", "false",
             "--disable-usage-stats"],
            env=env, check=True, capture_output=True,
        )  # fmt: skip
        second = subprocess.Popen(
            [ray, "start", "--address", address, "--num-cpus", "1", "--node-manager-port", str(node_port),
             "--block"],
            env=env, stdout=open(logs / "second-node.log", "w"), stderr=subprocess.STDOUT,
            start_new_session=True,  # its raylet and task workers share this process group
        )  # fmt: skip

        def two_nodes() -> list[dict[str, Any]] | None:
            alive = _alive_nodes(address)
            return alive if len(alive) == 2 else None

        nodes = _wait("two alive Ray nodes", two_nodes, 120, 2)
        second_id = next(n["NodeID"] for n in nodes if n["NodeManagerPort"] == node_port)
        head_id = next(n["NodeID"] for n in nodes if n["NodeID"] != second_id)
        service_env = {**env, "LBW_EXECUTOR": "ray", "LBW_RAY_ADDRESS": address, "LBW_WORKERS": "2"}
        service = subprocess.Popen(
            [sys.executable, "-m", "lbw.cli", "serve", "--port", str(api_port)],
            env=service_env, stdout=open(logs / "service.log", "w"), stderr=subprocess.STDOUT,
        )  # fmt: skip
        api = httpx.Client(base_url=f"http://127.0.0.1:{api_port}", timeout=30)

        def healthy() -> bool | None:
            try:
                return True if api.get("/api/health").status_code == 200 else None
            except httpx.HTTPError:
                return None

        _wait("the service", healthy, 120)
        ablation = api.post("/api/ablations", json={"spec": SPEC}).json()
        child_ids = [j["id"] for j in ablation["jobs"]]
        seen: dict[int, set[str]] = {}

        def jobs() -> list[dict[str, Any]]:
            out = [api.get(f"/api/jobs/{i}").json() for i in child_ids]
            for j in out:
                if j.get("node"):
                    seen.setdefault(j["id"], set()).add(j["node"])
            return out

        def running_on_second() -> dict[str, Any] | None:
            return next(
                (j for j in jobs() if j["status"] == "running" and second_id[:12] in (j.get("node") or "")
                 and j["kind"] == "train" and 0.05 < j["progress"] < 0.6),  # well inside a long step
                None,
            )  # fmt: skip

        victim = _wait("a step running on the second node", running_on_second, 600)
        os.killpg(second.pid, signal.SIGKILL)  # the second node and every task worker it started
        stopped_at = time.monotonic() - started
        parent = _wait(
            "the ablation",
            lambda: (
                j if (j := api.get(f"/api/jobs/{ablation['job_id']}").json())["status"] in FINAL else None
            ),
            1800,
            2,
        )
        final = jobs()
        log = api.get(f"/api/jobs/{victim['id']}/log").text
        again = next(j for j in final if j["id"] == victim["id"])
        nodes_used = {n for ns in seen.values() for n in ns}
        report = {
            "nodes": {"head": head_id, "second": second_id},
            "ablation": {"status": parent["status"], "error": parent.get("error")},
            "jobs": [
                {
                    "id": j["id"],
                    "label": j["label"],
                    "status": j["status"],
                    "attempts": j["attempts"],
                    "nodes": sorted(seen.get(j["id"], set())),
                }
                for j in final
            ],  # fmt: skip
            "ran_on_both_nodes": any(head_id[:12] in n for n in nodes_used)
            and any(second_id[:12] in n for n in nodes_used),
            "stopped": {
                "job": victim["id"],
                "label": victim["label"],
                "at_s": round(stopped_at, 1),
                "final_status": again["status"],
                "attempts": again["attempts"],
                "final_node": again.get("node"),
                "log": [line for line in log.splitlines() if "lbw" not in line.split(":")[0]][-8:],
            },
            "nothing_lost": parent["status"] == "succeeded"
            and all(j["status"] == "succeeded" for j in final)
            and again["attempts"] == 2
            and head_id[:12] in (again.get("node") or ""),
            "wall_s": round(time.monotonic() - started, 1),
        }
    finally:
        if service is not None:
            service.send_signal(signal.SIGTERM)
            try:
                service.wait(60)
            except subprocess.TimeoutExpired:
                service.kill()
        if second is not None and second.poll() is None:
            os.killpg(second.pid, signal.SIGKILL)
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True)
    for j in report["jobs"]:
        nodes_of = ", ".join(j["nodes"])
        print(f"job {j['id']:>3} {j['status']:<9} attempts {j['attempts']}  {nodes_of:<60} {j['label']}")
    stopped = report["stopped"]
    print(f"stopped the second node at {stopped['at_s']} s during job {stopped['job']} ({stopped['label']})")
    print("\n".join(report["stopped"]["log"]))
    print(f"nothing lost: {report['nothing_lost']}; ran on both nodes: {report['ran_on_both_nodes']}")
    if args.json:
        print(json.dumps(report))
    shutil.rmtree(logs, ignore_errors=True) if report["nothing_lost"] else None
    sys.exit(0 if report["nothing_lost"] and report["ran_on_both_nodes"] else 1)


if __name__ == "__main__":
    main()
