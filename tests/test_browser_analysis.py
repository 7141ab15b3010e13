"""The analysis tabs in a real Chromium: a mouse click on a plotly heat-map cell reaches the server.

This is the test of the click bridge (:mod:`rip_dash.ui.analysis.plot_clicks`): the page's own
``plotly_click`` event, from a real mouse click on a cell of the region-of-attraction map,
writes the cell into the "ROA start" box, and the session's initial state becomes that
cell. Every request the page makes, websockets included, is recorded: nothing may go to
any host but 127.0.0.1 (plotly.min.js comes from the installed package, through viser).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from chromium import text_box
from playwright.sync_api import Browser, Page, expect

from rip_dash.ui import DashApp
from rip_dash.ui.analysis.roa_view import START_LABEL

pytestmark = pytest.mark.browser
expect.set_options(timeout=60_000)  # plotly.min.js (4.8 MB) is evaluated on a loaded 2-core machine

# the pixel of (x, y) on subplot k of the ROA figure, in page coordinates
_CELL_PIXEL_JS = """([k, x, y]) => {
  const gd = [...document.querySelectorAll('.js-plotly-plot')].find(
    g => g.layout && g.layout.meta && g.layout.meta.rip_dash_click
      && g.layout.meta.rip_dash_click.label === 'ROA start');
  if (!gd) return null;
  const s = k === 1 ? '' : String(k);
  const xa = gd._fullLayout['xaxis' + s], ya = gd._fullLayout['yaxis' + s];
  const r = gd.getBoundingClientRect();
  return [r.left + xa._offset + xa.d2p(x), r.top + ya._offset + ya.d2p(y)];
}"""

_HAS_ROA_PLOT_JS = """() => [...document.querySelectorAll('.js-plotly-plot')].some(
  g => g.layout && g.layout.meta && g.layout.meta.rip_dash_click && g.__ripDashClick)"""


@pytest.fixture()
def page(browser: Browser, app: DashApp) -> Iterator[Page]:
    p = browser.new_page(viewport={"width": 1400, "height": 900})
    p.requests = []  # type: ignore[attr-defined]
    p.on("request", lambda r: p.requests.append(r.url))  # type: ignore[attr-defined]
    p.on("websocket", lambda ws: p.requests.append(ws.url))  # type: ignore[attr-defined]
    p.goto(app.url)
    p.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    yield p
    p.close()


def _settled_pixel(page: Page, args: list[float]) -> list[float]:
    """The cell's pixel once the plot has stopped moving: the panels settle their widths and the
    tabs their rows after the first render, and plotly redraws to the new size (a click computed
    before that lands on a neighbouring cell)."""
    last = None
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        xy = page.evaluate(_CELL_PIXEL_JS, args)
        if xy is not None and xy == last:
            return xy
        last = xy
        time.sleep(0.5)
    raise AssertionError(f"the heat map kept moving (last pixel {last})")


def _session(app: DashApp):
    deadline = time.monotonic() + 30  # the session is stored once it is built
    while not [s for s in list(app.sessions.values()) if not s.stopped] and time.monotonic() < deadline:
        time.sleep(0.05)
    live = [s for s in list(app.sessions.values()) if not s.stopped]
    assert len(live) == 1, f"{len(live)} live sessions"
    return live[0]


def test_a_mouse_click_on_a_roa_cell_sets_the_initial_state(page: Page, app: DashApp) -> None:
    s = _session(app)
    assert s.wait_idle(30)
    page.get_by_role("tab", name="Analysis", exact=True).click()
    page.get_by_role("tab", name="Attraction", exact=True).click()  # the Region of attraction view
    page.get_by_role("button", name="Map the regions").click()
    page.wait_for_function(_HAS_ROA_PLOT_JS, timeout=120_000)
    assert s.analyses.wait_idle(60) and s.analyses.roa.result is not None
    lqr = s.analyses.roa.result.maps[1]
    i, j = 3, 16  # a cell far from the marked start (5°, 0°/s)
    a, ad = float(lqr.alpha_deg[i]), float(lqr.alpha_dot_deg[j])
    before = s.results.sim.x0
    xy = _settled_pixel(page, [2, a, ad])
    page.mouse.move(xy[0], xy[1])
    page.mouse.click(xy[0], xy[1])
    deadline = time.monotonic() + 30
    while s.results.sim.x0 == before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert s.wait_idle(30)
    x0 = s.results.sim.x0
    assert x0[0] == 0.0
    assert math.degrees(x0[1]) == pytest.approx(a, abs=1e-9) and math.degrees(x0[3]) == pytest.approx(
        ad, abs=1e-9
    )
    expect(text_box(page, START_LABEL)).to_have_value(f"{a:g}°, {ad:g}°/s", timeout=30_000)
    # nothing but the dashboard itself was ever asked for anything
    assert page.requests, "no requests recorded"  # type: ignore[attr-defined]
    outside = [
        u
        for u in page.requests  # type: ignore[attr-defined]
        if not u.startswith(("http://127.0.0.1:", "ws://127.0.0.1:", "blob:http://127.0.0.1:"))
    ]
    assert not outside, outside
