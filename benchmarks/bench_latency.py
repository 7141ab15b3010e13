"""Latency from a slider change in a real browser to the updated gains and plots.

Starts the dashboard in-process, opens it in Debian's ``chromium`` (headless,
software WebGL) through Playwright, focuses the ``log₁₀ q22`` slider and
presses the arrow keys, one change at a time. In the page, the time of each
key press is taken in a capturing ``keydown`` listener; a MutationObserver
stamps the moment the LQR gains text changes, and a 4 ms poll stamps the
moment the alpha plot receives new data. Both are ``performance.now()`` in
the page, so the numbers include the browser's send throttle, the websocket,
the server's redesign and re-simulation of all three controllers, and the
page's rendering, but no Playwright overhead.

By default the rig plays the run that was on screen when the page opened and
then, as in normal use, replays each new run once the changes pause; ``--loop``
keeps it animating throughout (the worst case for software WebGL, which then
keeps both cores busy), ``--paused`` stops it.

Usage::

    python benchmarks/bench_latency.py [--changes 40] [--gap 0.25] [--json out.json]

Target (issue 3): median <= 100 ms, 95th percentile <= 200 ms on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

from playwright.sync_api import sync_playwright

from rip_dash.ui import DashApp
from rip_dash.ui.browser import launch_chromium

_PROBE_JS = """() => {
  const lqrRow = () => {
    for (const tr of document.querySelectorAll('tr')) {
      const cells = [...tr.querySelectorAll('td')].map(td => td.textContent.trim());
      if (cells[0] === 'LQR') return cells.join(' ');
    }
    return null;
  };
  const alphaData = () => {
    const plots = (window.__viserTestpoints || {}).uplots || {};
    for (const {chart} of Object.values(plots)) {
      if (chart.root && chart.root.textContent.includes('Pendulum angle')) return chart.data;
    }
    return null;
  };
  const b = window.__bench = {key: [], text: [], plot: [], row: lqrRow(), data: alphaData()};
  document.addEventListener('keydown', () => b.key.push(performance.now()), true);
  new MutationObserver(() => {
    const row = lqrRow();
    if (row !== b.row) { b.row = row; b.text.push(performance.now()); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
  setInterval(() => {
    const d = alphaData();
    if (d !== b.data) { b.data = d; b.plot.push(performance.now()); }
  }, 4);
}"""


def _percentile(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def run(
    changes: int = 40, gap: float = 0.25, warmup: int = 3, paused: bool = False, loop: bool = False
) -> dict[str, object]:
    """Measure ``changes`` slider steps; returns the latencies and their summary [ms]."""
    app = DashApp(port=0).start()
    try:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(app.url)
            page.wait_for_function(
                "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
                timeout=60_000,
            )
            page.get_by_text("K_θ").first.wait_for(timeout=30_000)
            if paused:
                page.get_by_role("button", name="Pause").click()
            if loop:  # worst case: the rig animates all the time
                page.get_by_label("loop", exact=True).check()
            time.sleep(1.0)
            page.evaluate(_PROBE_JS)
            thumb = (
                page.locator("label", has_text="log₁₀ q22").locator("xpath=../../..").locator("[role=slider]")
            )
            thumb.focus()
            text_ms: list[float] = []
            plot_ms: list[float] = []
            for i in range(changes + warmup):
                n_text = page.evaluate("() => window.__bench.text.length")
                n_plot = page.evaluate("() => window.__bench.plot.length")
                thumb.press("ArrowRight" if (i // 10) % 2 == 0 else "ArrowLeft")
                page.wait_for_function(f"() => window.__bench.text.length > {n_text}", timeout=10_000)
                page.wait_for_function(f"() => window.__bench.plot.length > {n_plot}", timeout=10_000)
                b = page.evaluate("() => window.__bench")
                if i >= warmup:
                    text_ms.append(b["text"][-1] - b["key"][-1])
                    plot_ms.append(b["plot"][-1] - b["key"][-1])
                time.sleep(gap)
            browser.close()
    finally:
        app.stop()
    return {
        "changes": changes,
        "text_ms": text_ms,
        "plot_ms": plot_ms,
        "text_median_ms": statistics.median(text_ms),
        "text_p95_ms": _percentile(text_ms, 95),
        "plot_median_ms": statistics.median(plot_ms),
        "plot_p95_ms": _percentile(plot_ms, 95),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--changes", type=int, default=40, help="slider steps measured (>= 30)")
    parser.add_argument("--gap", type=float, default=0.25, help="pause between steps [s]")
    parser.add_argument("--paused", action="store_true", help="pause the 3D animation while measuring")
    parser.add_argument("--loop", action="store_true", help="keep the 3D animation looping while measuring")
    parser.add_argument("--json", help="also write the raw numbers to this file")
    args = parser.parse_args()
    result = run(args.changes, args.gap, paused=args.paused, loop=args.loop)
    for key, what in (("text", "gains text"), ("plot", "alpha plot")):
        median, p95 = result[f"{key}_median_ms"], result[f"{key}_p95_ms"]
        print(f"slider change -> {what}: median {median:.0f} ms, p95 {p95:.0f} ms")
    print(f"({result['changes']} changes; target: median <= 100 ms, p95 <= 200 ms)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
