"""End-to-end tests of the dashboard in a real Chromium (Debian's, through Playwright).

Every test is marked ``browser``. They need ``chromium`` on the PATH and the
``playwright`` Python package (its own browser download is never used).
"""

from __future__ import annotations

import json
import re
import runpy
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from chromium import text_box
from playwright.sync_api import Browser, Page, expect

from rip_dash.design import DesignSpec, design_all
from rip_dash.export import load_json
from rip_dash.plant.params import load_preset
from rip_dash.ui import DashApp

pytestmark = pytest.mark.browser
expect.set_options(timeout=20_000)  # a loaded 2-core CI machine renders WebGL in software

VIEWPORT = {"width": 1280, "height": 800}  # small canvas: software WebGL is the slow part

# the LQR row of the gains table, as text ("LQR -2.4495 27.5834 ...")
_LQR_ROW_JS = """() => {
  for (const tr of document.querySelectorAll('tr')) {
    const cells = [...tr.querySelectorAll('td')].map(td => td.textContent.trim());
    if (cells[0] === 'LQR') return cells.join(' ');
  }
  return null;
}"""

# the LQR series of the alpha plot
_ALPHA_LQR_JS = """() => {
  const plots = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart} of Object.values(plots)) {
    if (chart.root && chart.root.textContent.includes('Pendulum angle')) return Array.from(chart.data[2]);
  }
  return null;
}"""


def open_dashboard(browser: Browser, app: DashApp, pause: bool = False) -> Page:
    """A new tab showing the dashboard, after its first results arrived.

    ``pause`` stops its 3D animation (tests with several tabs need not render them all).
    """
    page = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
    page.requested_urls = []  # type: ignore[attr-defined]
    page.on("request", lambda r: page.requested_urls.append(r.url))  # type: ignore[attr-defined]
    page.goto(app.url)
    page.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    page.wait_for_function(f"() => ({_LQR_ROW_JS})() !== null", timeout=30_000)
    if pause:
        page.get_by_role("button", name="Pause").click()
    return page


@pytest.fixture()
def page(browser: Browser, app: DashApp) -> Iterator[Page]:
    p = open_dashboard(browser, app)
    yield p
    p.close()


def lqr_row(page: Page) -> str:
    return page.evaluate(_LQR_ROW_JS)


def type_weight(page: Page, label: str, value: str) -> None:
    """Type ``value`` into the weight box labelled ``label``, as a user does, and leave the box."""
    box = text_box(page, label)
    box.fill(value)
    box.press("Tab")


def slider_box(page: Page, label: str):
    """The number box beside the slider labelled ``label``."""
    uuid = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input.mantine-NumberInput-input")


def wait_row_change(page: Page, before: str, timeout: float = 30_000) -> str:
    page.wait_for_function(f"(b) => ({_LQR_ROW_JS})() !== b", arg=before, timeout=timeout)
    return lqr_row(page)


def session_with(app: DashApp, name: str, value: float):
    """The one live session of ``app`` whose input ``name`` has ``value`` (the tab under test)."""
    found = [s for s in list(app.sessions.values()) if not s.stopped and s.values().get(name) == value]
    assert len(found) == 1, f"{len(found)} sessions with {name} = {value}"
    return found[0]


def exported_gains(fmt: str, path: Path) -> dict[str, list[float]]:
    """K of FSF and LQR as a downloaded file states them: parsed (MATLAB, C) or executed (Python)."""
    text = path.read_text(encoding="utf-8")
    if fmt == "py":
        namespace = runpy.run_path(str(path))  # the file runs on its own and defines the gains
        return {key: [float(k) for k in namespace[f"K_{key}"]] for key in ("fsf", "lqr")}
    pattern = {
        "m": r"^K_{key} = \[([^\]]*)\];",
        "h": r"^static const double RIP_K_{KEY}\[4\] = \{{([^}}]*)\}};",
    }[fmt]
    gains = {}
    for key in ("fsf", "lqr"):
        match = re.search(pattern.format(key=key, KEY=key.upper()), text, re.MULTILINE)
        assert match, f"no K_{key} in the {fmt} file"
        gains[key] = [float(v) for v in match.group(1).split(",")]
        assert len(gains[key]) == 4
    return gains


def test_page_renders_with_default_gains(page: Page) -> None:
    expect(page.get_by_text("Rotary inverted pendulum")).to_be_visible()
    row = lqr_row(page)
    assert row.split() == ["LQR", "-2.4495", "27.5834", "-2.5505", "3.9198"]
    expect(page.get_by_text("-8.9151").first).to_be_visible()  # FSF K_theta (paper: -8.9144)
    expect(page.get_by_text("balanced at the end").first).to_be_visible()
    for title in ("Pendulum angle α [°]", "Arm angle θ [°]", "Motor voltage V [V]"):
        expect(page.get_by_text(title)).to_be_visible()
    # works offline: everything the page loaded came from the dashboard itself
    outside = [
        u
        for u in page.requested_urls
        if not u.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:"))
    ]
    assert not outside, outside


def test_changing_q22_changes_lqr_gains_and_plot(page: Page) -> None:
    before = lqr_row(page)
    alpha_before = page.evaluate(_ALPHA_LQR_JS)
    type_weight(page, "q22 (α)", "50")
    after = wait_row_change(page, before)
    assert after.split()[2] != before.split()[2]  # K_alpha moved
    page.wait_for_function(
        f"(b) => JSON.stringify(({_ALPHA_LQR_JS})()) !== JSON.stringify(b)", arg=alpha_before
    )


def test_scene_animates(page: Page) -> None:
    """The browser plays the clip by itself: its pendulum turns, and Pause brings the still rig back."""

    def clip_pendulum() -> list[float] | None:  # the GLB's node, as three.js's GLTFLoader built it
        return page.evaluate(
            "() => { let q = null; window.__viserMutable.scene.traverse(o => {"
            " if (o.name === 'pendulum') q = [o.quaternion.x, o.quaternion.w]; }); return q; }"
        )

    def still_visible() -> bool:
        return page.evaluate("() => window.__viserMutable.nodeRefFromName['/rig/arm'].visible")

    page.get_by_role("button", name="Restart").click()
    page.wait_for_function(
        "() => { let n = 0; window.__viserMutable.scene.traverse(o => {"
        " if (o.name === 'pendulum') n++; }); return n > 0; }",
        timeout=20_000,
    )
    seen = set()
    deadline = time.monotonic() + 20
    while len(seen) < 3 and time.monotonic() < deadline:
        q = clip_pendulum()
        if q is not None:
            seen.add(tuple(round(v, 4) for v in q))
        time.sleep(0.1)
    assert len(seen) >= 3, seen  # the pendulum moved while the clip played
    page.wait_for_function("() => !window.__viserMutable.nodeRefFromName['/rig/arm'].visible", timeout=10_000)
    page.get_by_role("button", name="Pause").click()
    page.wait_for_function("() => window.__viserMutable.nodeRefFromName['/rig/arm'].visible", timeout=10_000)
    assert still_visible()
    page.wait_for_function(
        "() => { let n = 0; window.__viserMutable.scene.traverse(o => {"
        " if (o.name === 'pendulum') n++; }); return n === 0; }",
        timeout=10_000,
    )


def test_two_tabs_are_independent(browser: Browser, app: DashApp) -> None:
    a = open_dashboard(browser, app, pause=True)
    b = open_dashboard(browser, app, pause=True)
    try:
        row_b = lqr_row(b)
        before = lqr_row(a)
        type_weight(a, "q22 (α)", "200")
        wait_row_change(a, before)
        # no sleep: a later change in b itself. The server sends b its messages in order, so once b
        # shows the results of its own change, anything a's change had sent to b has arrived too
        type_weight(b, "q11 (θ)", "3")
        shown = wait_row_change(b, row_b).split()[1:]
        fresh = design_all(load_preset("paper"), DesignSpec(q=(3.0, 1.0, 1.0, 0.0))).lqr.K  # q22 = 1
        assert shown == [f"{k:.4f}" for k in fresh]  # b's results are of its own values only
        assert text_box(b, "q22 (α)").input_value() == "1"
    finally:
        a.close()
        b.close()


def test_export_downloads_files_with_the_gains_that_load_back(
    page: Page, app: DashApp, tmp_path: Path
) -> None:
    default = lqr_row(page)
    type_weight(page, "q22 (α)", "12")
    tuned = wait_row_change(page, default)
    page.get_by_role("tab", name="Export").click()
    with page.expect_download() as info:
        page.get_by_role("button", name="JSON", exact=True).click()
    download = info.value
    assert download.suggested_filename == "rip_gains.json"
    path = tmp_path / "saved.json"
    download.save_as(path)
    text = path.read_text()
    state = load_json(text)
    assert state.design.q[1] == 12.0
    assert json.loads(text)["params"]["r"] == pytest.approx(0.215)
    # the other formats carry the same gains: the session's, which the page shows to 4 decimals
    session = session_with(app, "q22", 12.0)
    designs = session.results.designs
    shown = tuned.split()[1:]
    for fmt, label in (("m", "MATLAB"), ("h", "C header"), ("py", "Python")):
        with page.expect_download() as info:
            page.get_by_role("button", name=label, exact=True).click()
        assert info.value.suggested_filename == f"rip_gains.{fmt}"
        saved = tmp_path / f"rip_gains.{fmt}"
        info.value.save_as(saved)
        gains = exported_gains(fmt, saved)
        for key in ("fsf", "lqr"):
            # the files print round-trip digits (repr); 1e-12 relative allows any 13+ digit format
            assert np.allclose(gains[key], getattr(designs, key).K, rtol=1e-12, atol=0.0), (fmt, key)
        assert [f"{k:.4f}" for k in gains["lqr"]] == shown, fmt

    # change the tuning, then load the file back: the dashboard returns to it
    page.get_by_role("tab", name="Design").click()
    type_weight(page, "q22 (α)", "3")
    wait_row_change(page, tuned)
    page.get_by_role("tab", name="Export").click()
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name="Load a saved JSON").click()
    chooser.value.set_files(str(path))
    page.wait_for_function(f"(b) => ({_LQR_ROW_JS})() === b", arg=tuned, timeout=30_000)
    expect(page.get_by_text("loaded saved.json", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Design").click()
    expect(text_box(page, "q22 (α)")).to_have_value("12")


def test_bad_value_shows_a_message_and_server_keeps_serving(
    page: Page, browser: Browser, app: DashApp
) -> None:
    good = lqr_row(page)
    type_weight(page, "R (input) [1/V²]", "-1")
    expect(page.get_by_text("R must be > 0").first).to_be_visible(timeout=30_000)
    expect(page.get_by_text("Showing the last good results").first).to_be_visible()
    assert lqr_row(page) == good  # last good gains stay on screen
    # the server still serves: the same tab recovers and a new tab loads
    type_weight(page, "R (input) [1/V²]", "2")
    wait_row_change(page, good)
    expect(page.get_by_text("R must be > 0")).to_have_count(0)
    other = open_dashboard(browser, app, pause=True)
    assert lqr_row(other) == good
    other.close()


def test_swingup_scenario_and_tap(page: Page) -> None:
    page.get_by_role("tab", name="Scenario").click()
    page.get_by_label("scenario", exact=True).click()
    page.get_by_role("option", name="Swing-up: start hanging at rest").click()
    expect(page.get_by_text("LQR: balanced at the end, caught at t =").first).to_be_visible(timeout=30_000)
    expect(slider_box(page, "α0 [°]")).to_have_value("180")
    page.get_by_role("button", name="Tap pendulum").click()
    expect(page.get_by_text("tap of 3 rad/s at t =").first).to_be_visible(timeout=30_000)
    page.get_by_role("button", name="Clear tap").click()
    expect(page.get_by_text("tap of 3 rad/s")).to_have_count(0, timeout=30_000)


def test_shared_mode_tabs_follow_one_session(browser: Browser) -> None:
    shared = DashApp(port=0, shared=True).start()
    try:
        a = open_dashboard(browser, shared)
        b = open_dashboard(browser, shared, pause=True)  # one shared session: pauses both
        before = lqr_row(b)
        type_weight(a, "q22 (α)", "80")
        after_b = wait_row_change(b, before)
        assert after_b == wait_row_change(a, before)
        expect(text_box(b, "q22 (α)")).to_have_value("80")
        a.close()
        b.close()
    finally:
        shared.stop()


def test_scientific_notation_in_a_text_box(page: Page, app: DashApp) -> None:
    """Typing 1e-3 means 0.001 (Mantine's number box made it 13), and the box says so."""
    from rip_dash.design import DesignSpec, design_all
    from rip_dash.plant.params import load_preset

    before = lqr_row(page)
    type_weight(page, "q22 (α)", "1e-3")
    after = wait_row_change(page, before)
    session = session_with(app, "q22", 0.001)
    assert session.results.designs.spec.q[1] == 0.001
    expected = design_all(load_preset("paper"), DesignSpec().replace(q=(6.0, 0.001, 1.0, 0.0))).lqr.K
    assert after.split()[1:] == [f"{k:.4f}" for k in expected]
    expect(text_box(page, "q22 (α)")).to_have_value("0.001")  # what was understood
    thumb = page.locator("label", has_text="log₁₀ q22").locator("xpath=../../..").locator("[role=slider]")
    expect(thumb).to_have_attribute("aria-valuenow", "-3")
    # text that is no number: a message, and the last good gains stay
    type_weight(page, "q22 (α)", "1e-3x")
    expect(page.get_by_text("is not a number").first).to_be_visible()
    assert lqr_row(page) == after and session.values()["q22"] == 0.001


def _notification(page: Page, title: str):
    """The page's notification whose title starts with ``title`` (a Playwright locator)."""
    return page.locator(".mantine-Notification-root").filter(has_text=title)


def _file_input(page: Page, button: str):
    """The hidden ``<input type=file>`` of viser's upload button labelled ``button``."""
    return page.get_by_role("button", name=button).locator("xpath=../..").locator("input[type=file]")


@pytest.mark.parametrize(
    ("tab", "button", "name", "loaded"),
    [
        ("Rig", "Upload a recording (CSV)", "rec.csv", "loaded rec.csv"),
        ("Export", "Load a saved JSON", "saved.json", "loaded saved.json"),
    ],
)
def test_an_upload_notification_ends(
    page: Page, tmp_path: Path, tab: str, button: str, name: str, loaded: str
) -> None:
    """The page's "Uploading <file>" notification reaches its done state and goes, for each upload button.

    viser's page drives that notification from the upload button's own state; a button removed in
    the same batch of messages as the upload's last acknowledgement never showed the done state, and
    its notification kept spinning for as long as the tab lived.
    """
    from rip_dash import cli

    path = tmp_path / name
    if name.endswith(".csv"):
        assert cli.main(["simulate", "--preset", "paper", "--duration", "2", "--csv", str(path)]) == 0
    else:
        path.write_text('{"params": {}, "design": {"q": [6.0, 9.0, 1.0, 0.0]}}')
    page.get_by_role("tab", name=tab).click()
    expect(page.get_by_role("button", name=button)).to_be_visible()
    _file_input(page, button).set_input_files(str(path))
    expect(page.get_by_text(loaded, exact=False).first).to_be_visible(timeout=30_000)
    note = _notification(page, f"Uploading {name}")
    # Mantine shows the done state for a moment and then closes the notification by itself: its
    # closing is what the old page never did (it spun on for as long as the tab lived). The done
    # state may already be gone by the time the file's result shows on a loaded machine, so the
    # test waits for the closing, which only a done notification does.
    expect(note).to_have_count(0, timeout=30_000)
    # and the button takes the next file: a second upload is loaded and its notification ends too
    _file_input(page, button).set_input_files(str(path))
    expect(note).to_have_count(1, timeout=30_000)
    expect(note).to_have_count(0, timeout=30_000)
