"""Load on the service: with two workers busy, N concurrent reads of /api/jobs and /api/results
(latency percentiles), then M concurrent ablation submissions (each must be recorded once).

    python benchmarks/service_load.py --json          # docs/benchmarks.md, "Service under load"

It starts ``lbw serve`` on a free port with a temporary runs/ folder and stops it at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

BUSY = {
    "variants": ["ego"],
    "budgets": [5.0, 4.0],
    "suites": ["nc-empty"],
    "validate_models": False,
    "expert": False,
}
TINY = {
    "variants": ["ego"],
    "budgets": [0.1],
    "suites": ["nc-empty"],
    "episodes": 1,
    "validate_models": False,
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(check, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if check():
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise SystemExit(f"timed out waiting for {what}")


def _percentiles(ms: list[float]) -> dict[str, float]:
    q = statistics.quantiles(ms, n=100)
    return {"p50_ms": round(q[49], 1), "p95_ms": round(q[94], 1), "max_ms": round(max(ms), 1)}


async def _reads(base: str, n: int) -> dict:
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=httpx.Limits(max_connections=n)) as c:

        async def one(path: str) -> float:
            start = time.perf_counter()
            r = await c.get(path)
            r.raise_for_status()
            return 1000 * (time.perf_counter() - start)

        paths = ["/api/jobs", "/api/results"] * (n // 2)
        start = time.perf_counter()
        ms = await asyncio.gather(*(one(p) for p in paths))
        return {"requests": len(ms), "wall_s": round(time.perf_counter() - start, 2), **_percentiles(ms)}


async def _submissions(base: str, n: int) -> dict:
    async with httpx.AsyncClient(base_url=base, timeout=120, limits=httpx.Limits(max_connections=n)) as c:
        start = time.perf_counter()
        rs = await asyncio.gather(
            *(c.post("/api/ablations", json={"spec": TINY, "name": f"load {k}"}) for k in range(n))
        )
        wall = time.perf_counter() - start
        listed = (await c.get("/api/ablations", params={"limit": 1000})).json()
    names = [a["name"] for a in listed if a["name"].startswith("load ")]
    return {
        "submitted": n,
        "accepted": sum(r.status_code == 202 for r in rs),
        "recorded": len(names),
        "unique": len(set(names)),
        "wall_s": round(wall, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--reads", type=int, default=200)
    parser.add_argument("--submissions", type=int, default=50)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    runs = Path(tempfile.mkdtemp(prefix="lbw-load-"))
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    env = {**os.environ, "LBW_RUNS_DIR": str(runs), "LBW_WORKERS": "2"}
    log = open(runs / "service.log", "w")
    service = subprocess.Popen(
        [sys.executable, "-m", "lbw.cli", "serve", "--port", str(port)],
        env=env,
        stdout=log,
        stderr=log,
        start_new_session=True,
    )
    try:
        _wait(lambda: httpx.get(f"{base}/api/health").json()["workers"] == 2, 120, "the service")
        httpx.post(f"{base}/api/ablations", json={"spec": BUSY}).raise_for_status()
        _wait(
            lambda: (
                httpx.get(f"{base}/api/jobs", params={"status": "running", "kind": "collect"}).json()["count"]
                == 2
            ),
            120,
            "two busy workers",
        )
        out = {
            "reads": asyncio.run(_reads(base, args.reads)),
            "submissions": asyncio.run(_submissions(base, args.submissions)),
            "busy_workers": httpx.get(
                f"{base}/api/jobs", params={"status": "running", "kind": "collect"}
            ).json()["count"],
            "cores": os.cpu_count(),
        }
    finally:
        os.killpg(service.pid, signal.SIGTERM)
        service.wait(60)
        print(f"service log: {runs / 'service.log'}", file=sys.stderr)
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
