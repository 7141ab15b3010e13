"""The Live rig tab in a real Chromium: connect, the 3D arm and the charts follow the rig, send and
arm, Stop; a second tab watches and cannot arm.

The rigs: ``rip-dash emulate`` (the plant in real time, the firmware's own C behind the link), and
hostlink's stand-in device (tests/fake_rig.py: the protocol over TCP, encoders a test sets by
hand, for exact poses), both behind the real :class:`~rip_dash.link.client.RigLink`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from chromium import text_box
from fake_rig import FakeConfig, FakeRig
from playwright.sync_api import Browser, Page, expect

from rip_dash.emulator import spawn
from rip_dash.link.protocol import LinkMode
from rip_dash.ui import DashApp

pytestmark = pytest.mark.browser
expect.set_options(timeout=20_000)
VIEWPORT = {"width": 1280, "height": 800}
#: The emulator's limits in these tests: on a loaded 2-core machine the software-WebGL browser can
#: hold the emulator's loop for more than its default 10 ms and starve the dashboard's heartbeat
#: thread for more than 100 ms, and an armed device then faults (OVERRUN, WATCHDOG), as a real
#: board should; these tests are not about that (test_emulator.py is).
LATE = ("--late-limit", "0.1", "--watchdog-ms", "1000")

# the arm's yaw in the browser's scene [rad] (the node the live tab poses)
_ARM_YAW_JS = """() => {
  const pose = window.__viserMutable.nodePoseData['/rig/arm'];
  if (!pose) return null;
  const [w, x, y, z] = pose.wxyz;
  return 2 * Math.atan2(z, w);
}"""
# the last value of the strip chart titled `title`
_STRIP_LAST_JS = """(title) => {
  const plots = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart} of Object.values(plots)) {
    if (chart.root && chart.root.textContent.includes(title)) {
      const y = chart.data[1]; return y.length ? y[y.length - 1] : null;
    }
  }
  return null;
}"""


@pytest.fixture()
def rig() -> Iterator[FakeRig]:
    r = FakeRig(FakeConfig(ts_us=1000, alpha_counts=8, watchdog_ms=1000))  # near upright, at rest
    yield r
    r.close()


def _open(browser: Browser, app: DashApp) -> Page:
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(app.url)
    page.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    page.get_by_role("tab", name="Rig").click()
    page.get_by_role("tab", name="Live rig").click()
    return page


def _connect(page: Page, url: str) -> None:
    box = text_box(page, "Port")
    box.fill(url)
    box.press("Tab")
    time.sleep(0.2)  # the browser sends inputs every 50 ms (NOTES §4)
    page.get_by_role("button", name="Connect", exact=True).click()


# the device mode shown in the Live rig tab's mode line
_MODE_JS = """() => {
  for (const el of document.querySelectorAll('p')) {
    if (el.textContent.startsWith('Mode: ')) return el.textContent;
  }
  return null;
}"""


def test_on_the_emulator_connect_follow_send_arm_swing_up_and_stop(browser: Browser, app: DashApp):
    page = _open(browser, app)
    try:
        page.get_by_role("tab", name="Scenario").click()  # the dashboard's design with its swing-up
        page.get_by_label("scenario", exact=True).click()
        page.get_by_role("option", name="Swing-up: start hanging at rest").click()
        caught = page.get_by_text("LQR: balanced at the end, caught at t =").first
        expect(caught).to_be_visible(timeout=30_000)
        with spawn(preset="paper", port="tcp://127.0.0.1:0", seed=2, args=LATE) as port:
            _connect(page, port)
            expect(page.get_by_text("This tab holds the rig.")).to_be_visible()
            expect(page.get_by_text("off (disarmed)", exact=False).first).to_be_visible()
            page.get_by_role("button", name="Send controller").click()
            expect(page.get_by_text("✔ sent LQR")).to_be_visible()
            yaw0 = page.evaluate(_ARM_YAW_JS)
            page.get_by_role("button", name="Arm", exact=True).click()
            expect(page.get_by_text("✔ armed")).to_be_visible()
            # the swing-up moves the arm: the 3D rig and the strip chart follow it
            page.wait_for_function(f"() => Math.abs(({_ARM_YAW_JS})() - {yaw0}) > 0.05")
            page.wait_for_function(f"() => Math.abs(({_STRIP_LAST_JS})('Live voltage')) > 0.05")
            page.wait_for_function(f"() => ({_MODE_JS})().includes('balancing')", timeout=40_000)
            stop = page.get_by_role("button", name="■ STOP the rig")
            page.get_by_role("tab", name="Responses").click()  # Stop stays in view on any tab
            stop.click()
            page.get_by_role("tab", name="Rig").click()
            page.wait_for_function(f"() => ({_MODE_JS})().includes('off (disarmed)')")
            assert "+0.00 V" in page.evaluate(_MODE_JS)
    finally:
        page.close()


def test_connect_follow_send_arm_and_stop(browser: Browser, app: DashApp, rig: FakeRig):
    page = _open(browser, app)
    try:
        _connect(page, rig.url)
        expect(page.get_by_text("This tab holds the rig.")).to_be_visible()
        stop = page.get_by_role("button", name="■ STOP the rig")
        expect(stop).to_be_visible()
        rig.cfg.theta_counts = 512  # the arm turns an eighth of a turn
        page.wait_for_function(f"() => Math.abs(({_ARM_YAW_JS})() - {math.pi / 4}) < 1e-3")
        page.wait_for_function(f"() => Math.abs(({_STRIP_LAST_JS})('Live arm angle') - 45) < 1e-6")
        rig.cfg.theta_counts = -256
        page.wait_for_function(f"() => Math.abs(({_ARM_YAW_JS})() + {math.pi / 8}) < 1e-3")
        expect(page.get_by_text("frames/s")).to_be_visible()
        page.get_by_role("button", name="Send controller").click()
        expect(page.get_by_text("✔ sent LQR")).to_be_visible()
        page.get_by_role("button", name="Arm", exact=True).click()
        expect(page.get_by_text("balancing", exact=False).first).to_be_visible()
        assert rig.mode == LinkMode.BALANCE
        page.get_by_role("tab", name="Responses").click()  # Stop stays in view on any tab
        stop.click()
        expect(page.get_by_text("off (disarmed)", exact=False).first).to_be_attached()
        assert rig.mode == LinkMode.OFF
    finally:
        page.close()


def test_a_second_tab_watches_and_cannot_arm(browser: Browser, app: DashApp, rig: FakeRig):
    first, second = _open(browser, app), _open(browser, app)
    try:
        _connect(first, rig.url)
        expect(first.get_by_text("This tab holds the rig.")).to_be_visible()
        _connect(second, rig.url)
        expect(second.get_by_text("Watching:", exact=False)).to_be_visible()
        expect(second.get_by_role("button", name="Arm", exact=True)).to_be_disabled()
        expect(second.get_by_role("button", name="Send controller")).to_be_disabled()
        expect(second.get_by_role("button", name="■ STOP the rig")).to_be_visible()
        first.close()  # the holder leaves: the rig is disarmed, the watcher may take it
        second.get_by_role("button", name="Take the rig").click()
        expect(second.get_by_text("This tab holds the rig.")).to_be_visible()
        expect(second.get_by_role("button", name="Arm", exact=True)).to_be_enabled()
    finally:
        for p in (first, second):
            if not p.is_closed():
                p.close()
