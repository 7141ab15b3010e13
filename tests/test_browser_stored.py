"""Stored designs in a real browser: one click stores the paper's Q1–Q4, drawn and tabled."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from playwright.sync_api import Browser, expect

from rip_dash.ui import DashApp
from rip_dash.ui.web.layout import layout_for

pytestmark = pytest.mark.browser
expect.set_options(timeout=30_000)  # a loaded 2-core machine renders WebGL in software

# the legend entries of the alpha plot, as the page shows them
_LEGEND_JS = """() => {
  const plots = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart} of Object.values(plots)) {
    if (chart.root && chart.root.textContent.includes('Pendulum angle')) {
      return [...chart.root.querySelectorAll('.u-legend .u-series .u-label')].map(e => e.textContent.trim());
    }
  }
  return null;
}"""


@pytest.mark.parametrize(("width", "height"), [(1024, 768)])
def test_papers_q1_q4_in_one_click(browser: Browser, app: DashApp, width: int, height: int) -> None:
    page = browser.new_page(viewport={"width": width, "height": height})
    try:
        page.goto(app.url)
        page.wait_for_function(
            "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
            timeout=60_000,
        )
        if layout_for(width).right_minimized:  # open the rail, as a user would
            page.get_by_role("tab", name="Responses", exact=True).click()
        page.get_by_text("Pendulum angle α [°]").wait_for()
        button = page.get_by_role("button", name="Paper's Q1–Q4", exact=True)
        button.scroll_into_view_if_needed()
        button.click()
        page.wait_for_function(f"() => (({_LEGEND_JS})() || []).includes('Q4')", timeout=60_000)
        legend = page.evaluate(_LEGEND_JS)
        assert [x for x in legend if x in ("Q1", "Q2", "Q3", "Q4")] == ["Q1", "Q2", "Q3", "Q4"]
        expect(page.get_by_text("stored the paper's Q1–Q4")).to_be_visible()
        table = page.get_by_text("Stored designs compared")
        table.scroll_into_view_if_needed()
        expect(table).to_be_visible()
        for name in ("Q1", "Q2", "Q3", "Q4"):
            expect(page.locator("td", has_text=name).first).to_be_attached()
        # a projector's screenshot to look at (RIP_SCREENSHOT_DIR), with the controls in view
        out = os.environ.get("RIP_SCREENSHOT_DIR")
        if out:
            button.scroll_into_view_if_needed()
            page.screenshot(path=str(Path(out) / f"stored-{width}x{height}.png"))
            table.scroll_into_view_if_needed()
            page.screenshot(path=str(Path(out) / f"stored-table-{width}x{height}.png"))
    finally:
        page.close()
