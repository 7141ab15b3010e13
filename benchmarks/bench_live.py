"""The dashboard's CPU share while its Live rig tab streams a 1 kHz rig, against the same tab idle.

``rip-dash emulate`` (paper preset, 1 kHz, a process of its own) is the rig. The dashboard runs in
this process (a :class:`~rip_dash.ui.DashApp` on a free port) with one real browser tab open on it
(Debian's Chromium, headless, tests/chromium.py), so every pose, chart and statistic the tab sends
goes over the websocket as it would to a student's browser. Blocks of ``--seconds`` alternate:

* ``idle``: the tab open, not connected to the rig;
* ``link only``: the tab idle, and a :class:`~rip_dash.link.client.RigLink` of this process open to
  the rig (its reader decoding 1 kHz telemetry, its heartbeat), for what the link itself costs;
* ``streaming``: connected, the rig disarmed, telemetry at 1 kHz into the tab (the 3D rig posed
  30 times a second, the strip charts 7.5 times, the link's figures twice);
* ``balancing``: the tab's LQR with swing-up sent and armed, the rig balancing (a 1 kHz stream of
  a moving rig, the heartbeat, and the gain-change plots idle).

The figure is the dashboard process's CPU share (``time.process_time()`` over wall time, in % of
one core) of each block, the median over ``--rounds``, and its excess over ``idle`` and over the
link alone in the same run (the tab's own part); the emulator's own CPU is not counted. Also the
telemetry frames the tab received per second and its refreshes per second.

    PYTHONPATH=$PWD python benchmarks/bench_live.py [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from chromium import launch_chromium

from rip_dash.emulator import spawn
from rip_dash.link.client import RigLink
from rip_dash.link.protocol import LinkMode
from rip_dash.ui import DashApp

#: The emulator's limits here: a software-WebGL Chromium on the same 2 cores can starve this process
#: (and its link's heartbeat thread) for over 100 ms, and the device then faults (WATCHDOG) as it
#: must; the benchmark measures the host's CPU, so the device is told to be patient.
EMULATOR_ARGS = ("--late-limit", "0.1", "--watchdog-ms", "1000")


def _block(seconds: float, live) -> tuple[float, float, float]:
    """CPU share [% of a core], frames/s, refreshes/s over ``seconds`` of wall time."""
    feed = live.rig.feed if live.rig is not None else None
    pushed0 = feed.pushed if feed is not None else 0
    ref0 = live.refreshes
    c0, w0 = time.process_time(), time.perf_counter()
    time.sleep(seconds)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    frames = (feed.pushed - pushed0) / wall if feed is not None else 0.0
    return 100.0 * cpu / wall, frames, (live.refreshes - ref0) / wall


def _wait(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def _balance(live, attempts: int = 3) -> None:
    """Arm and wait for the catch; after a fault (a loaded machine), disarm, let it settle, retry."""
    for _ in range(attempts):
        assert live.arm(), live.message.content
        if _wait(lambda: live.rig.feed.latest().mode in (LinkMode.BALANCE, LinkMode.FAULT), 30):
            if live.rig.feed.latest().mode == LinkMode.BALANCE:
                return
        print(f"  (retrying: {live.mode_md.content.splitlines()[-1]})", file=sys.stderr)
        live.disarm()
        time.sleep(6.0)
    raise SystemExit("the rig did not balance: the machine is too loaded")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of one block [s]")
    ap.add_argument("--rounds", type=int, default=3, help="blocks per setting, interleaved")
    args = ap.parse_args()
    app = DashApp(port=0).start()
    names = ("idle", "link only", "streaming", "balancing")
    figures: dict[str, list[tuple[float, float, float]]] = {name: [] for name in names}
    with spawn(preset="paper", port="tcp://127.0.0.1:0", args=EMULATOR_ARGS) as port:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(app.url)
            page.wait_for_function(
                "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
                timeout=60_000,
            )
            page.get_by_role("tab", name="Rig").click()
            page.get_by_role("tab", name="Live rig").click()
            assert _wait(lambda: len(app.sessions) == 1, 30)
            session = next(iter(app.sessions.values()))
            session.apply_values({"scenario": "swingup"})
            assert session.wait_idle(60)
            live = session.live
            for _ in range(args.rounds):
                live.disconnect()
                time.sleep(0.5)
                figures["idle"].append(_block(args.seconds, live))
                with RigLink(port) as link:
                    time.sleep(0.5)
                    n0 = link.telemetry_count
                    share, _, _ = _block(args.seconds, live)
                    figures["link only"].append((share, (link.telemetry_count - n0) / args.seconds, 0.0))
                assert live.connect(port), live.message.content
                time.sleep(0.5)
                figures["streaming"].append(_block(args.seconds, live))
                assert live.send() is not None, live.message.content
                _balance(live)
                figures["balancing"].append(_block(args.seconds, live))
                live.disarm()
                _wait(lambda: live.rig.feed.latest().mode == LinkMode.OFF, 5)
                time.sleep(4.0)  # the pendulum settles hanging (the next arm needs it at rest)
            live.disconnect()
            browser.close()
    app.stop()
    base = statistics.median(f[0] for f in figures["idle"])
    link = statistics.median(f[0] for f in figures["link only"])
    print(f"dashboard process CPU share, median of {args.rounds} blocks of {args.seconds:g} s (% of a core):")
    for name, rows in figures.items():
        share = statistics.median(r[0] for r in rows)
        fps = statistics.median(r[1] for r in rows)
        ref = statistics.median(r[2] for r in rows)
        print(
            f"  {name:10s} {share:6.1f} %  (+{share - base:5.1f} over idle, "
            f"{share - link:+5.1f} over the link alone)"
            f"  telemetry {fps:6.0f} frames/s  refreshes {ref:5.1f}/s"
        )


if __name__ == "__main__":
    main()
