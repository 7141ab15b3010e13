"""Make ``assets/screenshot.png``: the dashboard in a real (headless) Chromium.

Starts the dashboard in-process on a free port, opens it in Debian's
``chromium`` through Playwright, waits for the first results and a few
animation frames, and saves a screenshot. The panels adapt to the window
(:func:`rip_dash.ui.web.layout.adapt_to_viewport`), so the projector sizes are::

    python scripts/screenshot.py --width 1024 --height 768 --out assets/projector-1024x768.png
    python scripts/screenshot.py --width 1280 --height 720 --out assets/projector-1280x720.png

Usage::

    python scripts/screenshot.py [--out assets/screenshot.png] [--width 1680] [--height 1000]
        [--swingup] [--wait 2.5] [--tab Analysis/Attraction] [--expand]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # tests/chromium.py


from chromium import launch_chromium

from rip_dash.ui import DashApp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parents[1] / "assets" / "screenshot.png"
    )
    parser.add_argument("--width", type=int, default=1680)
    parser.add_argument("--height", type=int, default=1000)
    parser.add_argument(
        "--tab",
        default="Responses",
        help="right-panel tab to show; an inner tab after a slash (e.g. 'Analysis/Attraction')",
    )
    parser.add_argument(
        "--expand", action="store_true", help="open the results panel when it starts minimized (a projector)"
    )
    parser.add_argument("--wait", type=float, default=2.5, help="seconds of animation before the shot")
    parser.add_argument("--press", help="a button of that tab to press first (e.g. 'Map the regions')")
    parser.add_argument("--swingup", action="store_true", help="show the swing-up scenario")
    parser.add_argument("--lab", help="start every tab in this lab (as `rip-dash serve --lab NAME`)")
    parser.add_argument("--paper-q", action="store_true", help="store the paper's Q1-Q4 first (Responses)")
    args = parser.parse_args()

    tmp = tempfile.TemporaryDirectory()  # the lab's class database: not the user's
    app = DashApp(port=0, lab=args.lab, class_db=Path(tmp.name) / "class.sqlite").start()
    assert app.server is not None
    try:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(app.url)
            page.wait_for_function(
                "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
                timeout=60_000,
            )
            page.get_by_text("balanced at the end").first.wait_for(timeout=30_000)  # the first results
            close = page.locator(".mantine-Notification-closeButton")
            for i in range(close.count()):  # the "software WebGL" toast of a headless browser
                close.nth(i).click()
            if args.swingup:
                page.get_by_role("tab", name="Scenario").click()
                page.get_by_label("scenario", exact=True).click()
                page.get_by_role("option", name="Swing-up: start hanging at rest").click()
                page.get_by_text("caught at t =").first.wait_for(timeout=30_000)
                page.get_by_role("tab", name="Design").click()
            if args.lab:
                page.get_by_text("right").first.wait_for(timeout=30_000)  # "step 1 of N · 0 of M right"
            if args.paper_q:
                page.get_by_role("tab", name="Responses", exact=True).click()
                page.get_by_role("button", name="Paper's Q1–Q4").click()
                page.get_by_text("Q4", exact=True).locator("visible=true").first.wait_for(timeout=60_000)
            if args.expand and page.get_by_text("Pendulum angle α [°]").first.is_hidden():
                page.get_by_role("tab", name="Responses", exact=True).click()  # the minimized panel's rail
            if args.tab != "Responses":
                for name in args.tab.split("/"):
                    page.get_by_role("tab", name=name, exact=True).click()
            if args.press:  # an analysis: wait for its plotly figure
                page.get_by_role("button", name=args.press).click()
                page.locator(".js-plotly-plot").first.wait_for(timeout=60_000)
            time.sleep(args.wait)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        app.stop()
        tmp.cleanup()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
