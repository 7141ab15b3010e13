"""Latency from a change in a real browser to the updated gains and plots.

Starts the dashboard in-process, opens it in Debian's ``chromium`` (headless,
software WebGL) through Playwright and changes the LQR weight q22, one change
at a time, in one of two ways:

* arrow keys (default): focus the ``log₁₀ q22`` slider and press an arrow key;
* ``--type``: select the ``q22 (α)`` number box and type a new value, one
  key at a time (every key is an ``input`` event; the box sends each parsed
  value, at most one per 50 ms, as viser's client throttles GUI updates).
  A typist does not wait for the screen: a new value every ``--period``
  (0.3 s), keys ``--key-delay`` apart, in blocks of 8 with ``--gap`` between.

In the page, the time of each change is taken in a capturing ``keydown``
(arrow) or ``input`` (typing: its last key) listener; a MutationObserver
stamps the moment the LQR gains text changes (typing: changes to the gains of
the typed value, known beforehand from a design made in this process), and a
4 ms poll stamps the moment the alpha plot receives new data. All are
``performance.now()`` in the page, so the numbers include the browser's send
throttle, the websocket, the server's redesign and re-simulation of all three
controllers, and the page's rendering, but no Playwright overhead.

``--compare`` alternates blocks of 8 arrow steps and 8 typed changes on one
page, so that both modes see the same machine load.

Attribution (``--attribute``): every change is followed through the chain

    input event -> GuiUpdate posted to the websocket worker (page)
    -> GuiUpdate received by the server -> gains markdown sent by the server
    -> message batch handed to the page's main thread -> gains text in the DOM

with server stamps from wrappers around viser's GUI-update handler and its
outgoing message windows, and page stamps from a wrapper around the client's
websocket ``Worker`` (all on the epoch clock, ``performance.timeOrigin`` in the
page). For each stall it also lists the message batches the page received
meanwhile (scene messages: clips, poses) and the long animation frames /
long tasks that overlapped it. ``--trace out.json`` records a Chrome trace
(CDP ``Tracing``) and adds garbage-collection time per stall.

By default the rig plays the run that was on screen when the page opened and
then, as in normal use, replays the new run once the changes pause
(``REPLAY_AFTER``); ``--gap 1.6`` makes every change land just after such a
replay has started. ``--playing`` first switches to a 30 s swing-up, so the
rig animates through every change (the worst case: software WebGL then
renders continuously and keeps both cores busy); ``--paused`` stops it.

The 3D view's frame rate during the changes is counted from three.js's frame
counter by the same 4 ms poll (no extra animation frames are requested).

What the attribution found (issue 7, 2-core machine shared with other jobs,
software WebGL): from receiving a change to sending its gains the server takes
7-60 ms; every stall is the page's main thread, busy or starved of CPU. A
typed value's last key waits in viser's 50 ms send throttle until the main
thread is free (it is applying the results of the keys before it, ``1`` and
``15`` of ``150``), typically 100-400 ms under load, where an arrow step is
sent at once; then its results wait for the main thread again. The longest
stalls (0.7-2.4 s, at load 9) were single 3D frames around viser's adaptive-DPR
canvas resize and the clip-to-still-rig swap. Garbage collection is under
40 ms per stall; tabs never opened are not mounted. How bad it gets follows
the machine's load: compare modes in one run (``--compare``), and re-measure
on a quiet machine.

Usage::

    python benchmarks/bench_latency.py [--changes 40] [--gap 0.25] [--type | --compare]
        [--period 0.3] [--key-delay 0] [--playing | --paused] [--attribute]
        [--trace trace.json] [--json out.json]

Targets: arrow keys (issue 3): median <= 100 ms, 95th percentile <= 200 ms on
a 2-core machine; typing (issue 7): 95th percentile <= 200 ms, max <= 400 ms.
"""

from __future__ import annotations

import argparse
import bisect
import json
import re
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # tests/chromium.py

from chromium import launch_chromium, text_box
from playwright.sync_api import Page, sync_playwright

from rip_dash.ui import DashApp

BLOCK = 8  # typed changes per block (and arrow steps per block in --compare); --gap pauses between blocks
STALL_MS = 200.0  # a change slower than this is a stall and gets attributed
_LQR_MD = re.compile(r"\*\*LQR\*\* \|([^\n]*)\|")

# Installed before the page's own scripts: stamps the websocket worker's traffic
# (message batches to the main thread, GUI updates to the server) on the epoch clock.
_WIRE_JS = """(() => {
  const now = () => performance.timeOrigin + performance.now();
  const wire = window.__wire = {recv: [], sent: [], lof: [], long: [], dpr: []};
  const log = console.log;
  console.log = (...args) => {  // viser's adaptive DPR announces each canvas resize
    if (typeof args[0] === 'string' && args[0].startsWith('[Performance]')) {
      wire.dpr.push({t: now(), msg: args[0]});
    }
    return log.apply(console, args);
  };
  const lqrOf = (m) => {
    const c = m.updates && m.updates._markdown;
    if (typeof c !== 'string') return null;
    const hit = /\\*\\*LQR\\*\\* \\|([^\\n]*)\\|/.exec(c);
    return hit ? hit[1].split('|').map(s => s.trim()).join(' ') : null;
  };
  const W = window.Worker;
  const desc = Object.getOwnPropertyDescriptor(W.prototype, 'onmessage');
  window.Worker = class extends W {
    constructor(...args) {
      super(...args);
      Object.defineProperty(this, 'onmessage', {
        get: () => desc.get.call(this),
        set: (f) => desc.set.call(this, (e) => {
          const t = now();
          f(e);
          const d = e.data;
          if (d && d.type === 'message_batch') {
            let lqr = null, scene = 0, gui = 0;
            const kinds = {};
            for (const m of d.messages) {
              const k = m.type;
              kinds[k] = (kinds[k] || 0) + 1;
              if (k.startsWith('Gui')) gui++; else scene++;
              if (k === 'GuiUpdateMessage' && lqr === null) lqr = lqrOf(m);
            }
            const queued = window.__viserMutable ? window.__viserMutable.messageQueue.length : -1;
            wire.recv.push({t, done: now(), n: d.messages.length, scene, gui, lqr, kinds, queued});
          }
        }),
      });
    }
    postMessage(data, ...rest) {
      if (data && data.type === 'send' && data.message && data.message.type === 'GuiUpdateMessage') {
        wire.sent.push({t: now(), uuid: data.message.uuid, value: data.message.updates.value});
      }
      return super.postMessage(data, ...rest);
    }
  };
  const observe = (type, into) => {
    try {
      new PerformanceObserver((list) => {
        for (const e of list.getEntries()) {
          const item = {t: performance.timeOrigin + e.startTime, ms: e.duration};
          if (e.scripts) {
            item.render_ms = e.renderStart ? e.startTime + e.duration - e.renderStart : 0;
            item.layout_ms = e.styleAndLayoutStart ? e.startTime + e.duration - e.styleAndLayoutStart : 0;
            item.scripts = e.scripts.map(s => ({
              ms: s.duration, what: s.invoker || s.name, src: (s.sourceFunctionName || '') }));
          }
          into.push(item);
        }
      }).observe({type, buffered: true});
    } catch (err) { /* not supported by this Chromium */ }
  };
  observe('long-animation-frame', wire.lof);
  observe('longtask', wire.long);
})();"""

_PROBE_JS = """() => {
  const lqrRow = () => {
    for (const tr of document.querySelectorAll('tr')) {
      const cells = [...tr.querySelectorAll('td')].map(td => td.textContent.trim());
      if (cells[0] === 'LQR') return cells.slice(1).join(' ');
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
  const now = () => performance.timeOrigin + performance.now();
  const info = window.__viserTestpoints.rendererInfo.render;
  const b = window.__bench = {key: [], input: [], text: [], rows: [], plot: [], frames: [],
                              row: lqrRow(), data: alphaData()};
  let frame = info.frame;
  document.addEventListener('keydown', () => b.key.push(now()), true);
  document.addEventListener('input', () => b.input.push(now()), true);
  new MutationObserver(() => {
    const row = lqrRow();
    if (row !== b.row) { b.row = row; b.text.push(now()); b.rows.push(row); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
  setInterval(() => {
    const d = alphaData();
    if (d !== b.data) { b.data = d; b.plot.push(now()); }
    if (info.frame !== frame) { frame = info.frame; b.frames.push(now()); }
  }, 4);
}"""

# Values typed into the q22 box: none starts with 0, and none equals a prefix of
# another ("1" of "150"), so the gains of each typed value are told apart from
# those of the keys typed before it.
TYPED = ("5", "12", "150", "7.5", "40", "2.5", "90", "25", "8", "300", "1.5", "60")


def _percentile(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def _md_row(content: str) -> str | None:
    hit = _LQR_MD.search(content)
    return " ".join(c.strip() for c in hit.group(1).split("|")) if hit else None


def _expected_rows(values: tuple[str, ...]) -> dict[str, str]:
    """The LQR row the page must show for each typed q22 (a fresh design here)."""
    from rip_dash.design import design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.ui.panel.values import default_values, specs_from_values
    from rip_dash.ui.results.texts import gains_markdown

    base = load_preset("paper")
    rows = {}
    for v in values:
        settings = default_values(base) | {"q22": float(v)}
        params, design, _ = specs_from_values(settings, base)
        row = _md_row(gains_markdown(design_all(params, design)))
        assert row is not None
        rows[v] = row
    return rows


class ServerLog:
    """Epoch stamps [ms] of GUI updates the server receives and of the gains it sends.

    Wraps viser's GUI-update handler and its outgoing message windows (class
    attributes, so it must be installed before the first client connects).
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.received: list[tuple[float, Any]] = []  # (t, value) of every GuiUpdate from the page
        self.windows: list[dict[str, Any]] = []  # outgoing message windows
        self.cycles: list[tuple[float, float, float]] = []  # (start, end, q22) of each recompute

    def install(self) -> None:
        import viser._gui_api as gui_api
        from viser.infra import _async_message_buffer as amb

        log = self
        handler = gui_api.GuiApi._handle_gui_updates

        async def handle(api: Any, client_id: Any, message: Any) -> None:
            with log.lock:
                log.received.append((time.time() * 1000.0, message.updates.get("value")))
            await handler(api, client_id, message)

        gui_api.GuiApi._handle_gui_updates = handle
        window_generator = amb.AsyncMessageBuffer.window_generator

        def logged(buffer: Any, *args: Any, **kwargs: Any) -> Any:
            inner = window_generator(buffer, *args, **kwargs)

            async def gen() -> Any:
                try:
                    async for window in inner:
                        log._window(window)
                        yield window
                finally:
                    await inner.aclose()

            return gen()

        amb.AsyncMessageBuffer.window_generator = logged

        # the recompute itself: wherever the dashboard imported state.compute
        from rip_dash.ui.results import state

        compute = state.compute

        def timed(params: Any, design: Any, *args: Any, **kwargs: Any) -> Any:
            start = time.time() * 1000.0
            try:
                return compute(params, design, *args, **kwargs)
            finally:
                with log.lock:
                    log.cycles.append((start, time.time() * 1000.0, float(design.q[1])))

        for name, module in list(sys.modules.items()):
            if name.startswith("rip_dash.ui") and getattr(module, "compute", None) is compute:
                module.compute = timed

    def _window(self, window: Any) -> None:
        kinds: dict[str, int] = {}
        lqr = None
        for m in window:
            name = type(m).__name__
            kinds[name] = kinds.get(name, 0) + 1
            if name == "GuiUpdateMessage" and lqr is None and isinstance(m.updates.get("_markdown"), str):
                lqr = _md_row(m.updates["_markdown"])
        with self.lock:
            self.windows.append({"t": time.time() * 1000.0, "kinds": kinds, "lqr": lqr})


def _open(app: DashApp, pw: Any, paused: bool, playing: bool, query: str = "") -> tuple[Any, Page]:
    browser = launch_chromium(pw)
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.add_init_script(_WIRE_JS)
    page.goto(app.url + query)
    page.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    page.get_by_text("K_θ").first.wait_for(timeout=30_000)
    if paused:
        page.get_by_role("button", name="Pause").click()
    if playing:  # worst case: a long swing-up animates through every change
        session = next(iter(app.sessions.values()))
        session.apply_values({"scenario": "swingup", "duration": 30.0, "alpha0": 180.0, "alphadot0": 0.0})
        session.player.seek(0.0, play=True)
        assert session.wait_idle(10)
        page.wait_for_function(
            "() => { let n = 0; window.__viserMutable.scene.traverse(o => {"
            " if (o.name === 'pendulum') n++; }); return n > 0; }",
            timeout=20_000,
        )
    time.sleep(1.0)
    page.evaluate(_PROBE_JS)
    return browser, page


def _arrow_step(page: Page, i: int) -> dict[str, Any]:
    thumb = page.locator("label", has_text="log₁₀ q22").locator("xpath=../../..").locator("[role=slider]")
    n_text = page.evaluate("() => window.__bench.text.length")
    n_plot = page.evaluate("() => window.__bench.plot.length")
    thumb.press("ArrowRight" if (i // 10) % 2 == 0 else "ArrowLeft")
    page.wait_for_function(f"() => window.__bench.text.length > {n_text}", timeout=10_000)
    page.wait_for_function(f"() => window.__bench.plot.length > {n_plot}", timeout=10_000)
    b = page.evaluate(
        "() => ({key: window.__bench.key.at(-1), text: window.__bench.text.at(-1),"
        " plot: window.__bench.plot.at(-1)})"
    )
    return {"mode": "arrow", "t0": b["key"], "text": b["text"], "plot": b["plot"]}


def _type_block(
    page: Page, values: list[str], rows: dict[str, str], period: float, key_delay: float
) -> list[dict[str, Any]]:
    """Type ``values`` into the q22 box, one every ``period`` [s], whatever the page shows.

    A user types on without waiting for the screen. A change counts as done when
    the gains text shows its value's gains, or those of a later change typed
    before they arrived (latest wins on the server).
    """
    box = text_box(page, "q22 (α)")
    box.focus()
    starts = []
    begin = time.perf_counter()
    for k, value in enumerate(values):
        time.sleep(max(0.0, begin + k * period - time.perf_counter()))
        page.keyboard.press("Control+a")
        page.keyboard.type(value, delay=key_delay * 1000.0)
        starts.append(page.evaluate("() => window.__bench.input.at(-1)"))
    page.wait_for_function(
        "(r) => window.__bench.row === r", arg=rows[values[-1]], timeout=15_000, polling=10
    )
    time.sleep(0.2)  # the last plot update
    b = page.evaluate(
        "() => ({text: window.__bench.text, rows: window.__bench.rows, plot: window.__bench.plot})"
    )
    steps = []
    for i, (value, t0) in enumerate(zip(values, starts, strict=True)):
        # the row of each change typed from this one on, at its first typing (values repeat)
        later = {rows[values[j]]: starts[j] for j in reversed(range(i, len(values)))}
        text, shown = next(
            (t, r)
            for t, r in zip(b["text"], b["rows"], strict=True)
            if t >= t0 and r in later and t >= later[r]
        )
        plot = next((t for t in b["plot"] if t >= text - 20.0), float("nan"))
        steps.append(
            {
                "mode": "type",
                "value": value,
                "row": rows[value],
                "shown": shown,
                "t0": t0,
                "text": text,
                "plot": plot,
            }
        )
    return steps


def run(
    changes: int = 40,
    gap: float = 0.25,
    warmup: int = 3,
    paused: bool = False,
    playing: bool = False,
    mode: str = "arrow",
    trace: str | None = None,
    server_log: ServerLog | None = None,
    period: float = 0.3,
    key_delay: float = 0.0,
    query: str = "",
) -> dict[str, Any]:
    """Measure ``changes`` changes per mode; returns the per-change stamps and summaries [ms].

    ``mode`` is ``"arrow"``, ``"type"`` or ``"compare"`` (both, in alternating blocks).
    Arrow steps wait for their results and then ``gap`` [s]; typed values
    follow each other every ``period`` [s], their keys ``key_delay`` [s] apart.
    """
    rows = _expected_rows(TYPED)
    app = DashApp(port=0).start()
    try:
        with sync_playwright() as pw:
            browser, page = _open(app, pw, paused, playing, query)
            cdp = page.context.new_cdp_session(page)
            cdp.send("Performance.enable")  # the main thread's busy time, per mode
            busy = {m: dict.fromkeys(_BUSY_METRICS, 0.0) for m in ("arrow", "type")}
            if trace:
                cdp.send(
                    "Tracing.start",
                    {
                        "traceConfig": {
                            "includedCategories": [
                                "toplevel",
                                "devtools.timeline",
                                "v8",
                                "disabled-by-default-v8.gc",
                                "blink.user_timing",
                            ]
                        },
                        "transferMode": "ReturnAsStream",
                    },
                )
                page.evaluate("() => performance.mark('bench-sync')")
                sync = page.evaluate(
                    "() => performance.timeOrigin + performance.getEntriesByName('bench-sync')[0].startTime"
                )
            modes = ("arrow", "type") if mode == "compare" else (mode,)
            total = changes + warmup
            block = BLOCK if mode != "arrow" else total
            steps: list[dict[str, Any]] = []
            done = dict.fromkeys(modes, 0)
            while any(n < total for n in done.values()):
                for m in modes:
                    k = min(block, total - done[m])
                    before = _metrics(cdp)
                    if m == "arrow":
                        new = []
                        for i in range(done[m], done[m] + k):
                            new.append(_arrow_step(page, i))
                            time.sleep(gap)
                    else:
                        values = [TYPED[i % len(TYPED)] for i in range(done[m], done[m] + k)]
                        new = _type_block(page, values, rows, period, key_delay)
                        time.sleep(gap)
                    after = _metrics(cdp)
                    for j, step in enumerate(new):
                        step["warmup"] = done[m] + j < warmup
                    for name in _BUSY_METRICS:
                        busy[m][name] += after[name] - before[name]
                    busy[m]["changes"] = busy[m].get("changes", 0) + k
                    done[m] += k
                    steps += new
            bench = page.evaluate("() => window.__bench")
            wire = page.evaluate("() => window.__wire")
            trace_events = _stop_trace(cdp) if trace else None
            browser.close()
    finally:
        app.stop()
    result = _summarise(steps, bench, changes)
    for m, b in busy.items():  # main-thread work per change [ms], the gaps between changes included
        if b.get("changes") and m in result:
            result[m]["busy_ms_per_change"] = {
                name: 1000.0 * b[name] / b["changes"] for name in _BUSY_METRICS
            }
    result["wire"] = wire
    if server_log is not None:
        result["server"] = {
            "received": server_log.received,
            "windows": server_log.windows,
            "cycles": server_log.cycles,
        }
    if server_log is not None or wire is not None:
        result["stalls"] = attribute(steps, wire, server_log, trace_events, sync if trace else None)
    if trace and trace_events is not None:
        Path(trace).write_text(json.dumps({"traceEvents": trace_events}), encoding="utf-8")
    return result


# Chrome's cumulative main-thread durations [s] (CDP Performance.getMetrics)
_BUSY_METRICS = ("TaskDuration", "ScriptDuration", "LayoutDuration", "RecalcStyleDuration")


def _metrics(cdp: Any) -> dict[str, float]:
    got = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return {name: float(got.get(name, 0.0)) for name in _BUSY_METRICS}


def _stop_trace(cdp: Any) -> list[dict[str, Any]]:
    done = threading.Event()
    handle: dict[str, str] = {}

    def on_complete(event: dict[str, Any]) -> None:
        handle["stream"] = event["stream"]
        done.set()

    cdp.on("Tracing.tracingComplete", on_complete)
    cdp.send("Tracing.end")
    while not done.is_set():
        time.sleep(0.05)
        cdp.send("Runtime.evaluate", {"expression": "1"})  # pumps the event loop
    chunks = []
    while True:
        part = cdp.send("IO.read", {"handle": handle["stream"], "size": 1 << 20})
        chunks.append(part["data"])
        if part.get("eof"):
            break
    cdp.send("IO.close", {"handle": handle["stream"]})
    data = json.loads("".join(chunks))
    return data["traceEvents"] if isinstance(data, dict) else data


def _summarise(steps: list[dict[str, Any]], bench: dict[str, Any], changes: int) -> dict[str, Any]:
    out: dict[str, Any] = {"changes": changes, "steps": steps}
    measured = [s for s in steps if not s["warmup"]]
    for m in ("arrow", "type"):
        these = [s for s in measured if s["mode"] == m]
        if not these:
            continue
        text = [s["text"] - s["t0"] for s in these]
        plot = [s["plot"] - s["t0"] for s in these]
        out[m] = {
            "text_ms": text,
            "plot_ms": plot,
            "text_median_ms": statistics.median(text),
            "text_p95_ms": _percentile(text, 95),
            "text_max_ms": max(text),
            "plot_median_ms": statistics.median(plot),
            "plot_p95_ms": _percentile(plot, 95),
        }
    if measured:
        span = (measured[0]["t0"], measured[-1]["text"])
        inside = [f for f in bench["frames"] if span[0] <= f <= span[1]]
        frame_gaps = np.diff(inside) if len(inside) > 1 else np.array([float("nan")])
        out["fps"] = (len(inside) - 1) / ((span[1] - span[0]) / 1000.0)
        out["frame_gap_p95_ms"] = _percentile(list(frame_gaps), 95)
        out["frame_gap_max_ms"] = float(np.max(frame_gaps))
    return out


def _first(items: list[Any], pred: Any) -> Any:
    return next((x for x in items if pred(x)), None)


def attribute(
    steps: list[dict[str, Any]],
    wire: dict[str, Any],
    server: ServerLog | None,
    trace_events: list[dict[str, Any]] | None = None,
    trace_sync: float | None = None,
) -> list[dict[str, Any]]:
    """Split every slow change (> :data:`STALL_MS`) into the stages of its chain [ms].

    Stages, each measured from the change's input event: ``sent`` (the page posts
    the GuiUpdate of the value it finally showed to the websocket worker; the
    client throttle and a busy main thread delay it), ``srv_in`` (the server
    receives it), ``cycle`` (start and end of the recompute of that value: a
    late start means the worker was busy), ``srv_out`` (the gains leave the
    server; after ``cycle`` end this is the POSE_QUIET wait and the publishing),
    ``recv`` (the page's main thread gets the batch) and ``text`` (the DOM shows
    it; after ``recv`` this is the page applying it, waiting for a frame when
    scene messages are queued). Plus what else happened meanwhile.
    """
    offset = None  # epoch ms minus trace ms
    if trace_events is not None and trace_sync is not None:
        mark = _first(trace_events, lambda e: e.get("name") == "bench-sync")
        if mark is not None:
            offset = trace_sync - mark["ts"] / 1000.0
    main_tid = _main_thread(trace_events) if trace_events else None
    stalls = []
    for s in steps:
        if not s["warmup"] and s["text"] - s["t0"] > STALL_MS:
            stalls.append(_chain(s, wire, server, trace_events, offset, main_tid))
    return stalls


def _chain(
    s: dict[str, Any],
    wire: dict[str, Any],
    server: ServerLog | None,
    trace_events: list[dict[str, Any]] | None,
    offset: float | None,
    main_tid: tuple[int, int] | None,
) -> dict[str, Any]:
    """The stages of one change's chain, and what else happened meanwhile [ms]."""
    total = s["text"] - s["t0"]
    t0, t1 = s["t0"], s["text"]
    item: dict[str, Any] = {"mode": s["mode"], "value": s.get("value"), "total_ms": round(total)}
    stage: dict[str, float] = {}
    want = float(s["shown_value"]) if s.get("shown_value") else None
    sent = _first(
        wire["sent"],
        lambda x: x["t"] >= t0 - 1 and (want is None or x["value"] == want) and x["t"] <= t1,
    )
    if sent is not None:
        stage["sent"] = sent["t"]
        want = sent["value"]
    if server is not None and want is not None:
        with server.lock:
            got = _first(server.received, lambda x: x[0] >= stage.get("sent", t0) - 5 and x[1] == want)
            cyc = _first(server.cycles, lambda c: got is not None and c[0] >= got[0] and c[2] == want)
            out = _first(
                server.windows,
                lambda w: cyc is not None and w["t"] >= cyc[1] and w["lqr"] is not None,
            )
            other = [
                {"at_ms": round(w["t"] - t0), "kinds": w["kinds"]}
                for w in server.windows
                if t0 - 300.0 <= w["t"] <= t1 and any(not k.startswith("Gui") for k in w["kinds"])
            ]
            busy = [c for c in server.cycles if c[0] < t1 and c[1] > t0]
        if got is not None:
            stage["srv_in"] = got[0]
        if cyc is not None:
            stage["cycle_start"], stage["cycle_end"] = cyc[0], cyc[1]
        if out is not None:
            stage["srv_out"] = out["t"]
        item["server_scene_windows"] = other
        item["server_cycles"] = [(round(c[0] - t0), round(c[1] - c[0]), c[2]) for c in busy]
    recv = _first(
        wire["recv"], lambda r: r["lqr"] == s.get("shown") and r["t"] >= stage.get("srv_out", t0) - 5
    )
    if s["mode"] == "arrow":
        recv = _first(wire["recv"], lambda r: r["lqr"] is not None and r["t"] >= stage.get("srv_out", t0) - 5)
    if recv is not None and recv["t"] <= t1 + 1:
        stage["recv"] = recv["t"]
        item["page_handler_ms"] = round(recv["done"] - recv["t"])
        item["queued_behind"] = recv["queued"]
    stage["text"] = t1
    item["stages_ms"] = {k: round(v - t0) for k, v in stage.items()}
    item["page_scene_batches"] = [
        {"at_ms": round(r["t"] - t0), "n": r["n"], "kinds": r["kinds"]}
        for r in wire["recv"]
        if t0 <= r["t"] <= t1 and r["scene"]
    ]
    item["page_batches"] = sum(1 for r in wire["recv"] if t0 <= r["t"] <= t1)
    item["long_frames"] = [
        {
            "at_ms": round(f["t"] - t0),
            "ms": round(f["ms"]),
            "render_ms": round(f.get("render_ms", 0)),
            "scripts": [
                {"ms": round(x["ms"]), "what": x["what"], "fn": x["src"]}
                for x in f.get("scripts", [])
                if x["ms"] >= 10
            ],
        }
        for f in wire["lof"]
        if f["t"] < t1 and f["t"] + f["ms"] > t0
    ]
    item["long_frames_ms"] = round(
        sum(
            min(t1, f["t"] + f["ms"]) - max(t0, f["t"])
            for f in wire["lof"]
            if f["t"] < t1 and f["t"] + f["ms"] > t0
        )
    )
    if offset is not None and main_tid is not None:
        item["trace"] = _trace_breakdown(trace_events, main_tid, t0 - offset, t1 - offset)
    return item


def _main_thread(events: list[dict[str, Any]]) -> tuple[int, int] | None:
    for e in events:
        if e.get("name") == "thread_name" and e.get("args", {}).get("name") == "CrRendererMain":
            return e["pid"], e["tid"]
    return None


# What a main-thread task of Chrome's renderer was doing, by the trace events inside it.
_TASK_KINDS = (
    ("gc", ("MinorGC", "MajorGC")),
    ("input", ("EventDispatch",)),  # keys, input events: React re-renders the typed box
    ("messages", ("HandlePostMessage",)),  # websocket worker batches: GUI updates applied
    ("frame", ("FireAnimationFrame",)),  # requestAnimationFrame: three.js renders the 3D view
    ("timer", ("TimerFire",)),
    ("layout", ("Layout", "UpdateLayoutTree", "PrePaint", "Layerize")),
    ("paint", ("Paint", "Commit", "RasterTask")),
    ("script", ("FunctionCall", "v8.callFunction", "RunMicrotasks")),  # other callbacks (React's scheduler)
)


def _trace_breakdown(
    events: list[dict[str, Any]], main: tuple[int, int], lo: float, hi: float
) -> dict[str, float]:
    """Busy time [ms] of the renderer's main thread in [lo, hi] (trace ms), split by kind of task.

    Each top-level task counts for the kind of its longest child event (see
    :data:`_TASK_KINDS`); ``gc`` is the garbage collection inside any of them.
    """
    mine = sorted(
        (e for e in events if (e.get("pid"), e.get("tid")) == main and e.get("ph") == "X"),
        key=lambda e: e["ts"],
    )
    stamps = [e["ts"] for e in mine]
    out = {k: 0.0 for k, _ in _TASK_KINDS} | {"other": 0.0, "busy": 0.0}
    kind_of = {n: k for k, names in _TASK_KINDS for n in names}
    for i in range(
        bisect.bisect_left(stamps, (lo - 5000.0) * 1000.0), bisect.bisect_right(stamps, hi * 1000.0)
    ):
        e = mine[i]
        start, end = e["ts"] / 1000.0, (e["ts"] + e.get("dur", 0)) / 1000.0
        overlap = min(hi, end) - max(lo, start)
        if overlap <= 0:
            continue
        name = e.get("name")
        if name in ("MinorGC", "MajorGC"):
            out["gc"] += overlap
        if name not in ("RunTask", "ThreadControllerImpl::RunTask"):
            continue
        out["busy"] += overlap
        stop = bisect.bisect_left(stamps, e["ts"] + e.get("dur", 0), lo=i + 1)
        best = max(
            (c for c in mine[i + 1 : stop] if kind_of.get(c.get("name"), "gc") != "gc"),
            key=lambda c: c.get("dur", 0),
            default=None,
        )
        out[kind_of[best["name"]] if best is not None else "other"] += overlap
    return {k: round(v, 1) for k, v in out.items()}


def _stall_line(s: dict[str, Any]) -> str:
    """One stall as a line: its stages and what the page's main thread was doing meanwhile."""
    stages = " ".join(f"{k}={v}" for k, v in s["stages_ms"].items())
    line = f"{s['mode']} {s.get('value') or ''} {s['total_ms']} ms: {stages}"
    if s.get("server_scene_windows"):
        line += f"; scene messages sent {[w['at_ms'] for w in s['server_scene_windows']]}"
    if s.get("trace"):
        busy = {k: v for k, v in s["trace"].items() if v >= 10.0}
        line += f"; main thread {busy}"
    else:
        line += f"; long frames {s['long_frames_ms']} ms"
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--changes", type=int, default=40, help="changes measured per mode (>= 30)")
    parser.add_argument("--gap", type=float, default=0.25, help="pause between changes [s]")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--type", action="store_true", help="type values into the q22 number box")
    which.add_argument("--compare", action="store_true", help="alternate arrow-key and typing blocks")
    parser.add_argument("--period", type=float, default=0.3, help="typing: one value every ... [s]")
    parser.add_argument("--key-delay", type=float, default=0.0, help="typing: pause between keys [s]")
    parser.add_argument("--paused", action="store_true", help="pause the 3D animation while measuring")
    parser.add_argument("--playing", action="store_true", help="a 30 s swing-up animates while measuring")
    parser.add_argument("--attribute", action="store_true", help="explain every change slower than 200 ms")
    parser.add_argument("--trace", help="record a Chrome trace to this file (adds GC time per stall)")
    parser.add_argument("--json", help="also write the raw numbers to this file")
    parser.add_argument(
        "--query", default="", help="URL query of the page, e.g. '?fixedDpr=1' (viser's dev settings)"
    )
    args = parser.parse_args()
    mode = "compare" if args.compare else "type" if args.type else "arrow"
    server_log = None
    if args.attribute or args.trace:
        server_log = ServerLog()
        server_log.install()
    result = run(
        args.changes,
        args.gap,
        paused=args.paused,
        playing=args.playing,
        mode=mode,
        trace=args.trace,
        server_log=server_log,
        period=args.period,
        key_delay=args.key_delay,
        query=args.query,
    )
    for m, how in (("arrow", "arrow-key step"), ("type", "typed value")):
        if m not in result:
            continue
        r = result[m]
        print(
            f"{how} -> gains text: median {r['text_median_ms']:.0f} ms, p95 {r['text_p95_ms']:.0f} ms,"
            f" max {r['text_max_ms']:.0f} ms; -> alpha plot: median {r['plot_median_ms']:.0f} ms,"
            f" p95 {r['plot_p95_ms']:.0f} ms"
        )
        if "busy_ms_per_change" in r:
            b = r["busy_ms_per_change"]
            print(
                f"  page main thread per change: {b['TaskDuration']:.0f} ms busy"
                f" ({b['ScriptDuration']:.0f} script, {b['LayoutDuration'] + b['RecalcStyleDuration']:.0f}"
                " layout and style)"
            )
    print(
        f"({result['changes']} changes per mode; targets: arrow median <= 100 ms, p95 <= 200 ms;"
        " typing p95 <= 200 ms, max <= 400 ms)"
    )
    print(
        f"3D view meanwhile: {result['fps']:.1f} frames/s, frame gap p95 {result['frame_gap_p95_ms']:.0f} ms,"
        f" max {result['frame_gap_max_ms']:.0f} ms"
    )
    if args.attribute or args.trace:
        stalls = result.get("stalls", [])
        print(f"{len(stalls)} changes slower than {STALL_MS:.0f} ms (stages in ms from the input event):")
        for s in stalls:
            print("  " + _stall_line(s))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
