"""Screenshot a recording in the Rerun web viewer, served by ``lbw view`` on loopback, in headless
Chromium (pip ``playwright`` driving the system's Chromium; no ``playwright install``).

    python scripts/screenshot_viewer.py RECORDING.rrd --out docs/figures/rerun_viewer.png

Runs ``python -m lbw.cli view RECORDING --no-browser --port P --web`` as a child process, reads the
URL it prints, opens it with ``renderer=webgl`` (SwiftShader's software WebGL: headless Chromium
has no GPU), waits for the viewer to load the recording, moves the time cursor to ``--seek``
(a fraction of the recording) and saves a screenshot. Exits non-zero when the page shows the
viewer's error screen or never loads.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

SCRUB_LEFT, SCRUB_RIGHT, SCRUB_FROM_BOTTOM = 300, 210, 14  # [px] (rerun 0.41's collapsed time panel)
CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
]


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    sys.exit("no chromium on PATH (Debian: apt-get install -y chromium)")


def start_view(recording: Path, port: int) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "lbw.cli", "view", str(recording), "--web", "--no-browser"]
    cmd += ["--port", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            sys.exit(f"lbw view exited with {proc.returncode}")
        if m := re.search(r"(http://127\.0\.0\.1:\d+/\?url=\S+)", line):
            return proc, m.group(1)
    proc.kill()
    sys.exit("lbw view printed no URL")


def with_webgl(url: str) -> str:
    """The same viewer URL with SwiftShader's WebGL renderer (headless Chromium has no GPU)."""
    from lbw.record.viewer import viewer_url

    parts = urllib.parse.urlsplit(url)
    recording = urllib.parse.parse_qs(parts.query)["url"][0]
    return viewer_url(f"{parts.scheme}://{parts.netloc}", recording, "webgl")


def seek(page, fraction: float, width: int, height: int) -> None:
    """Click the collapsed time panel's scrubber at ``fraction`` of the recording. The viewer
    draws on a canvas, so this goes by position: the scrubber runs between the play controls
    (SCRUB_LEFT px) and the time readout (SCRUB_RIGHT px) on the bottom row."""
    x = SCRUB_LEFT + fraction * (width - SCRUB_LEFT - SCRUB_RIGHT)
    page.mouse.click(x, height - SCRUB_FROM_BOTTOM)


def screenshot(url: str, out: Path, width: int, height: int, wait: float, fraction: float | None) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), args=CHROMIUM_FLAGS, headless=True)
        page = browser.new_page(viewport={"width": width, "height": height})
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(url, wait_until="load", timeout=120_000)
        page.wait_for_selector("canvas", timeout=120_000)
        time.sleep(wait)  # the wasm compiles, then the recording streams in
        if fraction is not None:
            seek(page, fraction, width, height)
            time.sleep(3)
        text = page.inner_text("body")
        page.screenshot(path=str(out))
        browser.close()
    if "error" in text.lower() and "canvas" not in text.lower():
        sys.exit(f"the viewer shows an error: {text[:500]}")
    for e in errors[:10]:
        print(f"console error: {e}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/figures/rerun_viewer.png"))
    ap.add_argument("--port", type=int, default=9097)
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer load")
    ap.add_argument("--seek", type=float, default=None, help="move the time cursor to this fraction")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    proc, url = start_view(args.recording, args.port)
    url = with_webgl(url)
    print(f"viewer at {url}", file=sys.stderr)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        screenshot(url, args.out, args.width, args.height, args.wait, args.seek)
    finally:
        proc.terminate()
        proc.wait(10)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
