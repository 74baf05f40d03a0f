"""Load on the service: with two workers busy, N concurrent reads of /api/jobs and /api/results
(latency percentiles), then M concurrent ablation submissions (each must be recorded once).

    python benchmarks/service_load.py --json          # docs/benchmarks.md, "Service under load"

It starts ``lbw serve`` on a free port with a temporary runs/ folder (by default holding 1,000
synthetic results and 500 finished jobs, so the reads have a project's worth of rows to return)
and stops it at the end. Reads are timed with a bare asyncio client (``raw``: one connection per
request, the way ``wrk`` or ``hey`` measure) and with httpx's AsyncClient, whose own per-request
cost on the same two cores is most of what it measures.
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

from backend.synthetic import seed_scale

BUSY = {
    "variants": ["ego"],
    "budgets": [30.0, 20.0],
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


def _cpu_s(pid: int) -> float:
    """CPU time the process has used so far (user + system, Linux /proc) [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _running(base: str) -> int:
    """Steps running now (the busy workers; an ablation's own job runs on none)."""
    jobs = httpx.get(f"{base}/api/jobs", params={"status": "running"}).json()["data"]
    return sum(job["kind"] != "ablation" for job in jobs)


def _percentiles(ms: list[float]) -> dict[str, float]:
    q = statistics.quantiles(ms, n=100)
    return {"p50_ms": round(q[49], 1), "p95_ms": round(q[94], 1), "max_ms": round(max(ms), 1)}


REQUEST = (
    "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept-Encoding: gzip, deflate\r\nConnection: close\r\n\r\n"
)
"""What a browser's poll sends, less its cookies; the body is read whole, not decompressed."""


async def _get_raw(port: int, path: str) -> float:
    """One GET on its own connection, written and read with bare asyncio streams [ms]."""
    start = time.perf_counter()
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(REQUEST.format(path=path).encode())
    await writer.drain()
    answer = await reader.read()
    writer.close()
    ms = 1000 * (time.perf_counter() - start)
    head, _, body = answer.partition(b"\r\n\r\n")
    status = head.split(b" ", 2)[1] if head.startswith(b"HTTP/") else b"none"
    length = next((int(h[15:]) for h in head.lower().split(b"\r\n") if h.startswith(b"content-length:")), -1)
    if status != b"200" or length != len(body):
        raise SystemExit(f"GET {path}: HTTP {status.decode()}, {len(body)} of {length} bytes")
    return ms


async def _reads(base: str, port: int, n: int, client: str) -> dict:
    paths = ["/api/jobs", "/api/results"] * (n // 2)
    start = time.perf_counter()
    if client == "raw":
        ms = await asyncio.gather(*(_get_raw(port, p) for p in paths))
    else:
        async with httpx.AsyncClient(base_url=base, timeout=60, limits=httpx.Limits(max_connections=n)) as c:

            async def one(path: str) -> float:
                t = time.perf_counter()
                (await c.get(path)).raise_for_status()
                return 1000 * (time.perf_counter() - t)

            ms = await asyncio.gather(*(one(p) for p in paths))
    return {
        "client": client,
        "requests": len(ms),
        "wall_s": round(time.perf_counter() - start, 2),
        **_percentiles(ms),
    }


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
    parser.add_argument("--rounds", type=int, default=5, help="bursts of reads per client, 2 s apart")
    parser.add_argument(
        "--clients",
        default="raw,httpx",
        help="comma-separated: raw (bare asyncio streams, like wrk) and/or httpx (its AsyncClient)",
    )
    parser.add_argument(
        "--scale",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="first fill the database with 1,000 results and 500 finished jobs (backend/synthetic.py)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    runs = Path(tempfile.mkdtemp(prefix="lbw-load-"))
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    env = {**os.environ, "LBW_RUNS_DIR": str(runs), "LBW_WORKERS": "2"}
    if args.scale:
        seed_scale(f"sqlite:///{runs / 'lbw.db'}", finished_only=True)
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
        _wait(lambda: _running(base) == 2, 120, "two busy workers")
        reads = {}
        for client in args.clients.split(","):
            bursts = []
            for _ in range(args.rounds):
                before = _running(base)
                cpu = time.process_time(), _cpu_s(service.pid)
                burst = asyncio.run(_reads(base, port, args.reads, client))
                burst["client_cpu_s"] = round(time.process_time() - cpu[0], 2)
                burst["service_cpu_s"] = round(_cpu_s(service.pid) - cpu[1], 2)
                burst["busy_workers"] = min(before, _running(base))
                bursts.append(burst)
                time.sleep(2.0)
            reads[client] = {
                "median_p95_ms": statistics.median(b["p95_ms"] for b in bursts),
                "median_p50_ms": statistics.median(b["p50_ms"] for b in bursts),
                "bursts": bursts,
            }
        out = {
            "reads": reads,
            "submissions": asyncio.run(_submissions(base, args.submissions)),
            "cores": os.cpu_count(),
        }
    finally:
        os.killpg(service.pid, signal.SIGTERM)
        service.wait(60)
        print(f"service log: {runs / 'service.log'}", file=sys.stderr)
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
