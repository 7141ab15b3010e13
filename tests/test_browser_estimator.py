"""The Estimator folder in a real browser: choose the Kalman filter, see its estimate plotted,
give the observer a speed the engine refuses and see the message, with the last good plot and
the typed value kept."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, Page, expect

from rip_dash.ui import DashApp

pytestmark = pytest.mark.browser
expect.set_options(timeout=30_000)  # a loaded 2-core machine renders WebGL in software

VIEWPORT = {"width": 1280, "height": 800}

# the estimate plot's columns (t, FSF, FSF estimate, LQR, LQR estimate) as the page holds them
_ESTIMATE_JS = """() => {
  const plots = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart} of Object.values(plots)) {
    if (chart.root && chart.root.textContent.includes('Pendulum rate')) {
      return chart.data.map(col => Array.from(col, v => (v === null || Number.isNaN(v)) ? null : v));
    }
  }
  return null;
}"""

# the LQR estimate differs from the LQR's true alpha_dot somewhere (not the 'true' estimator)
_ESTIMATED_JS = f"""() => {{
  const d = ({_ESTIMATE_JS})();
  if (!d) return false;
  return d[3].some((v, i) => v !== null && d[4][i] !== null && Math.abs(v - d[4][i]) > 1e-6);
}}"""


@pytest.fixture()
def page(browser: Browser, app: DashApp) -> Iterator[Page]:
    p = browser.new_page(viewport=VIEWPORT)
    p.goto(app.url)
    p.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    p.get_by_text("Pendulum angle α [°]").first.wait_for()
    p.get_by_role("button", name="Pause").click()  # the test needs no animation
    yield p
    p.close()


def _choose(page: Page, label: str, option: str) -> None:
    page.get_by_role("combobox", name=label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()
    expect(page.get_by_role("combobox", name=label, exact=True)).to_have_value(option)
    page.wait_for_timeout(150)  # the browser sends inputs every 50 ms at most (NOTES.md §4)


def _slider_box(page: Page, label: str):
    """The number box beside the slider labelled ``label``."""
    uuid = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input.mantine-NumberInput-input")


def _type(page: Page, label: str, value: str) -> None:
    box = _slider_box(page, label)
    box.fill(value)
    box.press("Tab")
    page.wait_for_timeout(150)


def _plot_changes(page: Page, before: object) -> object:
    """The estimate plot's data once it differs from ``before`` (a new result arrived)."""
    page.wait_for_function(
        f"(b) => JSON.stringify(({_ESTIMATE_JS})()) !== JSON.stringify(b)", arg=before, timeout=60_000
    )
    return page.evaluate(_ESTIMATE_JS)


def test_kalman_estimate_plotted_and_a_refused_observer_keeps_the_last_good(page: Page) -> None:
    # 'true' on the paper preset: the estimate would be the rate itself, and the plot is hidden
    expect(page.get_by_text("Pendulum rate α̇")).to_be_hidden()
    _choose(page, "estimator", "kalman")
    expect(page.get_by_text("Pendulum rate α̇").first).to_be_visible()
    expect(page.get_by_text("Measurement noise").first).to_be_visible()
    page.wait_for_function(_ESTIMATED_JS, timeout=60_000)
    # an observer ten times faster than the FSF's poles, at 20 ms: past the Nyquist frequency
    kalman = page.evaluate(_ESTIMATE_JS)
    _choose(page, "estimator", "observer")
    expect(page.get_by_text("Measurement noise")).to_be_hidden()
    observer = _plot_changes(page, kalman)
    _type(page, "T_fb (FSF/LQR sample period) [ms]", "20")
    good = _plot_changes(page, observer)  # the observer at 20 ms: the last good results
    _type(page, "observer speed [× closed loop]", "10")
    expect(page.get_by_text("above the Nyquist frequency").first).to_be_visible(timeout=60_000)
    expect(_slider_box(page, "observer speed [× closed loop]")).to_have_value("10")  # the input kept
    assert page.evaluate(_ESTIMATE_JS) == good  # the last good results stay on screen
    _type(page, "observer speed [× closed loop]", "2")
    expect(page.get_by_text("above the Nyquist frequency")).to_have_count(0, timeout=60_000)
