"""Screenshot pages of a running dashboard in headless Chromium (pip ``playwright`` driving the
system's Chromium; no ``playwright install``).

    lbw serve --port 8765 &            # with the LBW_RUNS_DIR / database whose results to show
    python scripts/screenshot_dashboard.py --url http://127.0.0.1:8765 \\
        --page "#/results" docs/figures/dashboard_results_quick.png \\
        --page "#/plot" docs/figures/dashboard_plot.png

Each page is loaded, given ``--settle`` seconds after the network is idle (the results table and
plots render from the polled API), and saved as a full-page PNG. Exits non-zero when a page
reports a JavaScript error.
"""

from __future__ import annotations

import argparse
import sys
import time

from screenshot_viewer import CHROMIUM_FLAGS, chromium


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--page", nargs=2, action="append", metavar=("FRAGMENT", "OUT"), required=True)
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--settle", type=float, default=3.0)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), args=CHROMIUM_FLAGS, headless=True)
        page = browser.new_page(viewport={"width": args.width, "height": 900})
        page.on("pageerror", lambda e: errors.append(str(e)))
        for fragment, out in args.page:
            page.goto(args.url.rstrip("/") + "/" + fragment, wait_until="networkidle")
            time.sleep(args.settle)
            page.screenshot(path=out, full_page=True)
            print(f"{fragment} -> {out}", file=sys.stderr)
        browser.close()
    if errors:
        sys.exit("page errors: " + "; ".join(errors))


if __name__ == "__main__":
    main()
