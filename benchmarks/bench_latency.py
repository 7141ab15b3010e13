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
then, as in normal use, replays the new run once the changes pause
(``REPLAY_AFTER``); ``--gap 1.6`` makes every change land just after such a
replay has started. ``--playing`` first switches to a 30 s swing-up, so the
rig animates through every change (the worst case: software WebGL then
renders continuously and keeps both cores busy); ``--paused`` stops it.

The 3D view's frame rate during the changes is counted from three.js's frame
counter by the same 4 ms poll (no extra animation frames are requested).

Usage::

    python benchmarks/bench_latency.py [--changes 40] [--gap 0.25] [--playing | --paused] [--json out.json]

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
  const info = window.__viserTestpoints.rendererInfo.render;
  const b = window.__bench = {key: [], text: [], plot: [], frames: [], row: lqrRow(), data: alphaData()};
  let frame = info.frame;
  document.addEventListener('keydown', () => b.key.push(performance.now()), true);
  new MutationObserver(() => {
    const row = lqrRow();
    if (row !== b.row) { b.row = row; b.text.push(performance.now()); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
  setInterval(() => {
    const d = alphaData();
    if (d !== b.data) { b.data = d; b.plot.push(performance.now()); }
    if (info.frame !== frame) { frame = info.frame; b.frames.push(performance.now()); }
  }, 4);
}"""


def _percentile(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def run(
    changes: int = 40, gap: float = 0.25, warmup: int = 3, paused: bool = False, playing: bool = False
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
            if playing:  # worst case: a long swing-up animates through every change
                session = next(iter(app.sessions.values()))
                session.apply_values(
                    {"scenario": "swingup", "duration": 30.0, "alpha0": 180.0, "alphadot0": 0.0}
                )
                session._seek(0.0, play=True)
                assert session.wait_idle(10)
                page.wait_for_function(
                    "() => { let n = 0; window.__viserMutable.scene.traverse(o => {"
                    " if (o.name === 'pendulum') n++; }); return n > 0; }",
                    timeout=20_000,
                )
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
            frames = page.evaluate("() => window.__bench.frames")
            span = page.evaluate("() => [window.__bench.key[3], performance.now()]")
            browser.close()
    finally:
        app.stop()
    inside = [f for f in frames if span[0] <= f <= span[1]]
    frame_gaps = np.diff(inside) if len(inside) > 1 else np.array([float("nan")])
    return {
        "changes": changes,
        "fps": (len(inside) - 1) / ((span[1] - span[0]) / 1000.0),
        "frame_gap_p95_ms": _percentile(list(frame_gaps), 95),
        "frame_gap_max_ms": float(np.max(frame_gaps)),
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
    parser.add_argument("--playing", action="store_true", help="a 30 s swing-up animates while measuring")
    parser.add_argument("--json", help="also write the raw numbers to this file")
    args = parser.parse_args()
    result = run(args.changes, args.gap, paused=args.paused, playing=args.playing)
    for key, what in (("text", "gains text"), ("plot", "alpha plot")):
        median, p95 = result[f"{key}_median_ms"], result[f"{key}_p95_ms"]
        print(f"slider change -> {what}: median {median:.0f} ms, p95 {p95:.0f} ms")
    print(f"({result['changes']} changes; target: median <= 100 ms, p95 <= 200 ms)")
    print(
        f"3D view meanwhile: {result['fps']:.1f} frames/s, frame gap p95 {result['frame_gap_p95_ms']:.0f} ms,"
        f" max {result['frame_gap_max_ms']:.0f} ms"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
