"""The panels adapt to small windows: a classroom projector keeps half its width for the 3D view.

The rule itself (:func:`rip_dash.ui.web.layout.layout_for`) is tested directly;
the tests marked ``browser`` load the dashboard in Debian's Chromium at the
two usual projector sizes and measure what is on screen.
"""

from __future__ import annotations

import itertools
import math

import pytest
from chromium import text_box
from playwright.sync_api import Browser, Page, expect

from rip_dash.errors import RipDashError
from rip_dash.ui import DashApp
from rip_dash.ui.web.layout import (
    DESKTOP_LEFT,
    DESKTOP_RIGHT,
    MIN_LEFT,
    MIN_RIGHT,
    RAIL,
    VIEW_SHARE,
    PanelLayout,
    ViewportLayout,
    layout_for,
)

expect.set_options(timeout=30_000)  # a loaded 2-core machine renders WebGL in software

PROJECTORS = ((1024, 768), (1280, 720))

# Share of the window's width, along a horizontal line at 60 % of its height
# (below the toasts, above nothing), where the topmost element is the 3D canvas:
# sampled every 4 px, so the share is exact to 4 px / window width (< 0.4 %).
_VIEW_SHARE_JS = """() => {
  const y = Math.round(window.innerHeight * 0.6);
  let hits = 0, n = 0;
  for (let x = 2; x < window.innerWidth; x += 4, n++) {
    const el = document.elementFromPoint(x, y);
    if (el && el.tagName === 'CANVAS') hits++;
  }
  return hits / n;
}"""

_LQR_ROW_JS = """() => {
  for (const tr of document.querySelectorAll('tr')) {
    const cells = [...tr.querySelectorAll('td')].map(td => td.textContent.trim());
    if (cells[0] === 'LQR') return cells.join(' ');
  }
  return null;
}"""


# ---------------------------------------------------------------------- the rule
def test_wide_windows_keep_the_desktop_widths() -> None:
    wide = math.ceil((DESKTOP_LEFT + DESKTOP_RIGHT) / (1.0 - VIEW_SHARE))
    assert layout_for(wide) == PanelLayout(DESKTOP_LEFT, DESKTOP_RIGHT)
    assert layout_for(3840) == PanelLayout(DESKTOP_LEFT, DESKTOP_RIGHT)
    assert layout_for(wide - 10) != PanelLayout(DESKTOP_LEFT, DESKTOP_RIGHT)


def test_the_view_keeps_its_share_and_panels_their_minimum() -> None:
    for width in range(700, 2600):  # below ~680 px the two minimums alone exceed the budget
        lay = layout_for(width)
        assert MIN_LEFT <= lay.left <= DESKTOP_LEFT and MIN_RIGHT <= lay.right <= DESKTOP_RIGHT, width
        # 1 px: the widths are whole pixels, floored from the budget
        assert width - lay.reserved >= VIEW_SHARE * width - 1.0, width


def test_panels_only_grow_with_the_window() -> None:
    widths = range(700, 2600)
    reserved = [layout_for(w).reserved for w in widths]
    assert all(b >= a for a, b in itertools.pairwise(reserved))


def test_a_1024_projector_minimizes_the_results_panel_and_keeps_full_controls() -> None:
    lay = layout_for(1024)
    assert lay.right_minimized
    assert lay.left == DESKTOP_LEFT
    assert lay.reserved == DESKTOP_LEFT + RAIL


def test_a_1280_projector_narrows_both_panels() -> None:
    lay = layout_for(1280)
    assert not lay.right_minimized
    assert MIN_LEFT <= lay.left < DESKTOP_LEFT and MIN_RIGHT <= lay.right < DESKTOP_RIGHT


@pytest.mark.parametrize("bad", [0, -1024, float("nan"), float("inf"), "1024", None, True])
def test_a_nonsense_width_is_refused(bad: object) -> None:
    with pytest.raises(RipDashError, match="window width"):
        layout_for(bad)  # type: ignore[arg-type]


class _FakePanel:
    """Records the placement commands a viser panel handle would send."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, float | None]] = []

    def set_width(self, width: float) -> None:
        self.calls.append(("set_width", width))

    def minimize(self) -> None:
        self.calls.append(("minimize", None))


def test_the_first_usable_canvas_width_lays_out_once() -> None:
    main, panel = _FakePanel(), _FakePanel()
    viewport = ViewportLayout(main, panel)
    assert viewport.on_canvas(float("nan")) is None and not main.calls  # not usable: waits
    applied = viewport.on_canvas(1024.0)
    assert applied == layout_for(1024)
    assert main.calls == [("set_width", applied.left)]
    assert panel.calls == [("set_width", applied.right), ("minimize", None)]
    # later camera messages (the user orbits, drags a panel) change nothing
    assert viewport.on_canvas(600.0) is None
    assert len(main.calls) == 1 and len(panel.calls) == 2


# ---------------------------------------------------------------------- in a browser
def _open(browser: Browser, app: DashApp, width: int, height: int) -> Page:
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(app.url)
    page.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    page.get_by_text("balanced at the end").first.wait_for(timeout=30_000)  # the first results
    close = page.locator(".mantine-Notification-closeButton")
    for i in range(close.count()):  # the "software WebGL" toast of a headless browser
        close.nth(i).click()
    return page


@pytest.mark.browser
@pytest.mark.parametrize(("width", "height"), PROJECTORS)
def test_projector_keeps_half_the_width_for_the_3d_view(
    browser: Browser, app: DashApp, width: int, height: int
) -> None:
    page = _open(browser, app, width, height)
    try:
        try:  # the layout is applied once the first camera message has reached the server
            page.wait_for_function(f"() => ({_VIEW_SHARE_JS})() >= 0.5", timeout=30_000, polling=200)
        except Exception:
            pass  # the assertion below reports the share actually measured
        share = page.evaluate(_VIEW_SHARE_JS)
        assert share >= 0.5, f"the 3D view has {share:.0%} of a {width}x{height} window"

        # the results stay reachable: on screen, or one click on the minimized panel's rail away
        alpha = page.get_by_text("Pendulum angle α [°]")
        if layout_for(width).right_minimized:
            expect(alpha).to_be_hidden()
            page.get_by_text("Responses").first.click()
        expect(alpha).to_be_visible()

        # and so do the controls: the q22 box is on screen and changes the gains
        box = text_box(page, "q22 (α)")
        box.scroll_into_view_if_needed()
        rect = box.bounding_box()
        assert rect is not None and rect["x"] >= 0 and rect["x"] + rect["width"] <= width
        before = page.evaluate(_LQR_ROW_JS)
        assert before is not None
        box.fill("50")
        box.press("Tab")
        page.wait_for_function(f"(b) => ({_LQR_ROW_JS})() !== b", arg=before, timeout=30_000)
    finally:
        page.close()


# the top of each tab button named in the list, in page pixels (null for one not on the page)
_TAB_TOPS_JS = """(names) => names.map(name => {
  const tab = [...document.querySelectorAll('[role=tab]')].find(t => t.textContent.trim() === name);
  if (!tab) return null;
  const r = tab.getBoundingClientRect();
  return r.width > 0 ? [Math.round(r.top), Math.round(r.left), Math.round(r.right)] : null;
})"""


def _one_row(page: Page, names: list[str]) -> list[list[int]]:
    """The tabs ``names`` are all on the page, on one row (one top), left to right."""
    page.wait_for_function(f"(n) => ({_TAB_TOPS_JS})(n).every(b => b !== null)", arg=names, timeout=30_000)
    boxes = page.evaluate(_TAB_TOPS_JS, names)
    tops = {b[0] for b in boxes}
    assert len(tops) == 1, f"tabs on {len(tops)} rows: {dict(zip(names, boxes, strict=True))}"
    assert all(a[2] <= b[1] + 1 for a, b in itertools.pairwise(boxes)), boxes  # side by side, in order
    return boxes


@pytest.mark.browser
@pytest.mark.parametrize(("width", "height"), (*PROJECTORS, (1680, 1000)))  # 1680: the 540 px panel
def test_the_results_tabs_sit_on_one_row(browser: Browser, app: DashApp, width: int, height: int) -> None:
    from rip_dash.ui.page import RESULTS_LAYOUT

    page = _open(browser, app, width, height)
    try:
        alpha = page.get_by_text("Pendulum angle α [°]")
        if layout_for(width).right_minimized:  # open the rail, as a user would
            page.wait_for_function(f"() => ({_VIEW_SHARE_JS})() >= 0.5", timeout=30_000, polling=200)
            page.get_by_role("tab", name="Responses", exact=True).click()
        expect(alpha).to_be_visible()
        top = [spec.label for spec in RESULTS_LAYOUT]
        boxes = _one_row(page, top)
        panel_right = page.evaluate("() => window.innerWidth")
        assert boxes[-1][2] <= panel_right, boxes  # the last tab is on screen, not cut off
        for spec in RESULTS_LAYOUT:  # and each grouping tab's inner row too
            if spec.inner:
                page.get_by_role("tab", name=spec.label, exact=True).click()
                _one_row(page, [shown for _, shown in spec.inner])
    finally:
        page.close()
