"""Ctrl-C in the first seconds of ``lbw serve``: the terminal sends SIGINT to the whole foreground
process group, the worker processes too, while they still import torch and the pipeline (seconds).
The service stops them itself; they must not die there with ``KeyboardInterrupt`` tracebacks."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

SPAWNED = re.compile(r"worker process \d+ started \(pid (\d+)\)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    status = Path(f"/proc/{pid}/status")
    return not status.exists() or "State:\tZ" in status.read_text()


def test_ctrl_c_while_the_workers_still_import_stops_the_service_quietly(tmp_path) -> None:
    env = {**os.environ, "LBW_RUNS_DIR": str(tmp_path / "runs"), "LBW_WORKERS": "2"}
    env.pop("LBW_API_TOKEN", None)
    cmd = [sys.executable, "-m", "lbw.cli", "serve", "--port", str(_free_port())]
    # its own session: the SIGINT below is what a terminal's Ctrl-C sends to its foreground group
    proc = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        while len(pids := [int(m[1]) for line in list(lines) if (m := SPAWNED.search(line))]) < 2:
            assert proc.poll() is None, "".join(lines)
            assert time.monotonic() < deadline, f"the workers did not start: {''.join(lines)}"
            time.sleep(0.05)
        time.sleep(0.3)  # the workers are importing now: that takes seconds
        assert not any("started (local executor)" in line for line in list(lines)), "too late to test"
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(90)
        reader.join(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = "".join(lines)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert code == 0, err
    deadline = time.monotonic() + 15
    while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert all(_gone(p) for p in pids), f"worker processes left behind: {pids}"
