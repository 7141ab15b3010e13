"""Every shipped lab walked through in a real Chromium, as a student does (issue 15).

``rip-dash serve --lab NAME`` runs as a subprocess (its class database in a temporary
``XDG_DATA_HOME``); the test types a name, and at each step checks that the step's locked
inputs are disabled in the page, answers each question with its expected answer
(:func:`rip_dash.lab.grade.expected_answers`, what ``rip-dash lab grade`` computes), sees
"correct", and presses Next. At the last step it reloads the tab and sees the lab resume
there, with the name. Screenshots at 1024 x 768 go to the test's temporary folder.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from chromium import text_box
from playwright.sync_api import Browser, Page, expect
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from rip_dash.lab.grade import expected_answers
from rip_dash.lab.model import load_lab, shipped_labs
from rip_dash.ui import DashApp
from rip_dash.ui.lab.inputs import input_names
from rip_dash.ui.lab.lab_panel import answer_label
from rip_dash.ui.panel.controls import CONTROL_BY_NAME

pytestmark = pytest.mark.browser
expect.set_options(timeout=30_000)

ROOT = Path(__file__).resolve().parent.parent
VIEWPORT = {"width": 1024, "height": 768}  # a classroom projector
SHOTS = os.environ.get("RIP_DASH_SHOTS")  # a folder to keep the screenshots in, if set

# whether the widget labelled ``label`` is disabled (its row's input, slider or select)
_DISABLED_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
  if (!l) { return null; }
  const row = l.parentElement.parentElement.parentElement;
  return [...row.querySelectorAll('input, [role=slider]')].some(
    e => e.disabled === true || e.getAttribute('data-disabled') === 'true');
}"""


def _label(widget: str) -> str:
    return CONTROL_BY_NAME[widget].label.strip() if widget in CONTROL_BY_NAME else widget


_TAB_OF_FOLDER = {"Swing-up & catch": "Swing-up", "Scenario": "Scenario", "Plant": "Scenario"}


def _disabled(page: Page, widget: str) -> bool | None:
    """Whether ``widget`` is disabled in the page, looked at in its own tab (a tab not opened
    yet is not in the page), then back to the Lab tab."""
    folder = CONTROL_BY_NAME[widget].folder if widget in CONTROL_BY_NAME else "Scenario"
    page.get_by_role("tab", name=_TAB_OF_FOLDER.get(folder, "Design"), exact=True).click()
    expect(
        page.locator("label").filter(has_text=re.compile(f"^\\s*{re.escape(_label(widget))}\\s*$"))
    ).not_to_have_count(0)
    disabled = page.evaluate(_DISABLED_JS, _label(widget))
    page.get_by_role("tab", name="Lab", exact=True).click()
    return disabled


@pytest.fixture(scope="module", params=shipped_labs())
def served(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[str, str]]:
    """``rip-dash serve --lab NAME`` on a free port: (lab name, address)."""
    name = request.param
    data = tmp_path_factory.mktemp(f"xdg-{name}")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_DATA_HOME": str(data)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rip_dash", "serve", "--lab", name, "--port", "0", "--workers", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        url = None
        for line in proc.stdout:
            m = re.search(r"open (http://\S+) in a browser", line)
            if m:
                url = m.group(1)
                break
        assert url, "serve did not print its address"
        yield name, url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _open(browser_page: Page, url: str) -> None:
    browser_page.goto(url)
    browser_page.wait_for_function(
        "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
        timeout=60_000,
    )
    expect(browser_page.get_by_role("tab", name="Lab")).to_have_attribute("aria-selected", "true")


def _answer(page: Page, label: str, kind: str, value: object) -> None:
    if kind == "choice":  # a Select: open it, pick the option (again if a re-render closed it)
        for attempt in range(3):
            page.get_by_role("combobox", name=label, exact=True).click()
            try:
                page.get_by_role("option", name=str(value), exact=True).click(timeout=5_000)
                break
            except PlaywrightTimeout:
                if attempt == 2:
                    raise
        expect(page.get_by_role("combobox", name=label, exact=True)).to_have_value(str(value))
    else:
        box = text_box(page, label)
        box.fill(repr(value) if isinstance(value, float) else str(value))
        box.press("Tab")
    page.wait_for_timeout(150)  # the browser sends inputs every 50 ms at most (NOTES.md §4)


@pytest.fixture()
def page(browser: Browser) -> Iterator[Page]:
    p = browser.new_page(viewport=VIEWPORT)
    yield p
    p.close()


def test_walk_every_step_of_the_lab(served: tuple[str, str], page: Page, tmp_path: Path) -> None:
    name, url = served
    lab = load_lab(name)
    expected = expected_answers(lab)
    n = len(lab.steps)
    shots = Path(SHOTS) if SHOTS else tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    _open(page, url)
    # a lab's page starts with the Playback folder closed (the step in view on a projector): open it
    # to pause (software WebGL: no animation to draw meanwhile)
    expect(page.get_by_role("button", name="Pause")).to_be_hidden()
    page.get_by_text("Playback", exact=True).click()
    page.get_by_role("button", name="Pause").click()
    expect(page.get_by_text(f"step 1 of {n}", exact=False)).to_be_visible()
    page.screenshot(path=str(shots / f"{name}-step1.png"))
    student = text_box(page, "your name")
    student.fill("Ada Lovelace")
    student.press("Tab")
    for k, step in enumerate(lab.steps):
        expect(page.get_by_text(f"step {k + 1} of {n}", exact=False)).to_be_visible()
        expect(page.get_by_text(step.title, exact=True).first).to_be_attached()
        for widget in input_names(step.lock):
            if widget in CONTROL_BY_NAME or widget in ("scenario", "preset", "model"):
                assert _disabled(page, widget) is True, (k, widget)
        for j, q in enumerate(step.questions):
            _answer(page, answer_label(j), q.kind, expected[q.id])
            page.get_by_role("button", name=f"Check {answer_label(j).lower()}", exact=True).click()
            expect(page.get_by_text("✔ correct", exact=True)).to_have_count(j + 1)
        if k + 1 < n:
            page.get_by_role("button", name="Next", exact=True).click()
    unlocked = [w for w in ("q11", "R", "omega0") if w not in input_names(lab.steps[-1].lock)]
    assert all(_disabled(page, w) is False for w in unlocked)
    page.screenshot(path=str(shots / f"{name}-last.png"))
    page.reload()  # the progress lives on the server: the tab comes back at the last step
    _open(page, url)
    expect(page.get_by_text(f"step {n} of {n}", exact=False)).to_be_visible()
    expect(text_box(page, "your name")).to_have_value("Ada Lovelace")
    right = len(lab.steps[-1].questions)
    expect(page.get_by_text("✔ correct", exact=True)).to_have_count(right)
    expect(
        page.get_by_text(f"{len(lab.questions)} of {len(lab.questions)} right", exact=False)
    ).to_be_visible()
    page.screenshot(path=str(shots / f"{name}-reloaded.png"))


@pytest.fixture(scope="module")
def plain_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DashApp]:
    """A dashboard without ``--lab`` (its class database in a temporary folder)."""
    app = DashApp(port=0, class_db=str(tmp_path_factory.mktemp("db") / "class.sqlite")).start()
    yield app
    app.stop()


def _file_input(page: Page, button: str):
    """The hidden ``<input type=file>`` of viser's upload button labelled ``button``."""
    return page.get_by_role("button", name=button).locator("xpath=../..").locator("input[type=file]")


def test_an_uploaded_lab_bad_or_good_and_its_notification_ends(
    plain_app: DashApp, page: Page, tmp_path: Path
) -> None:
    page.goto(plain_app.url)
    page.get_by_role("tab", name="Lab").click()
    button = "Upload a lab (.toml)"
    expect(page.get_by_role("button", name=button)).to_be_visible()
    bad = tmp_path / "bad.toml"
    bad.write_text('title = "x"\n\n[[step]]\ntitle = "s"\nset = { nosuch = 1 }\n')
    _file_input(page, button).set_input_files(str(bad))
    expect(page.get_by_text("bad.toml:5: step 1: unknown set name", exact=False)).to_be_visible()
    note = page.locator(".mantine-Notification-root").filter(has_text="Uploading bad.toml")
    expect(note).to_have_count(0)  # the upload's notice reached its done state and closed
    good = tmp_path / "mine.toml"
    good.write_text(
        'title = "Mine"\n\n[[step]]\ntitle = "Only step"\nset = { q = [2, 3, 1, 0] }\nlock = ["q"]\n'
        '[[step.question]]\nid = "k"\nask = "K[1]?"\nanswer = "lqr.K[1]"\n'
    )
    _file_input(page, button).set_input_files(str(good))
    expect(page.get_by_text("step 1 of 1", exact=False)).to_be_visible()
    expect(page.get_by_role("button", name="Check answer 1", exact=True)).to_be_visible()
    assert _disabled(page, "q22") is True
    page.screenshot(path=str((Path(SHOTS) if SHOTS else tmp_path) / "uploaded.png"))


def test_shared_mode_next_moves_every_viewer(browser: Browser, tmp_path: Path) -> None:
    app = DashApp(port=0, shared=True, lab="paper", class_db=str(tmp_path / "class.sqlite")).start()
    pages = [browser.new_page(viewport=VIEWPORT) for _ in range(2)]
    try:
        for p in pages:
            _open(p, app.url)
            expect(p.get_by_text("step 1 of 9", exact=False)).to_be_visible()
        pages[0].get_by_role("button", name="Next", exact=True).click()
        for p in pages:
            expect(p.get_by_text("step 2 of 9", exact=False)).to_be_visible()
        assert _disabled(pages[1], "omega0") is True
    finally:
        for p in pages:
            p.close()
        app.stop()
