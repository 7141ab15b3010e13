"""The dashboard's Rig tab: a recording against the model, its fit, the fitted plant used and exported.

A :class:`~rip_dash.ui.session.Session` runs on a real viser server (no browser) with the real
engine, driven through its public seams (``session.rig_view``: ``load_recording``, ``fit``,
``cancel``, ``use``, ``export``); its fit run (:class:`~rip_dash.ui.rig.fit_panel.FitPanel`) is also
driven alone, with an injected engine. The recording is a ``rip-dash simulate --csv`` file of a
swing-up and LQR balance on the SRV02 + ROTPEN with four parameters changed (the secret); the
expected values come from the engine (:func:`rip_dash.identify.compare`,
:func:`rip_dash.design.design_all`), never typed in. One test uploads the file through a real
Chromium page.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser
from playwright.sync_api import Browser, expect

from rip_dash import cli
from rip_dash.design import default_design, design_all
from rip_dash.export import load_json
from rip_dash.identify import compare
from rip_dash.plant.params import load_preset, preset_info
from rip_dash.recording import MIN_ROWS, read_recording
from rip_dash.ui import DashApp
from rip_dash.ui.rig import rig_plots
from rip_dash.ui.rig.fit_job import JOIN_TIMEOUT
from rip_dash.ui.rig.rig_view import DEFAULT_FIT, MAX_RECORDING_BYTES
from rip_dash.ui.session import Session

SECRET = {
    "Jeq": 0.0029,
    "eta": 0.66,
    "Beq": 0.004,
    "Bp": 0.0015,
}  # the preset's: 3.27e-3, 0.621, 2.4e-3, 2.4e-3
PRESET = "rotpen-srv02"
CANCEL_WITHIN = (
    2.0  # s: the engine polls the flag before every model run (a few ms); 2 s allows a busy machine
)


@pytest.fixture(scope="module")
def recording_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``rip-dash simulate --csv`` of an 8 s swing-up and balance on the secret plant (the CLI test's)."""
    path = tmp_path_factory.mktemp("rig") / "rec.csv"
    sets = [a for k, v in SECRET.items() for a in ("--set", f"{k}={v}")]
    argv = ["simulate", "--preset", PRESET, *sets, "--swingup", "--x0", "0,3.14159,0,0", "--duration", "8"]
    assert cli.main([*argv, "--csv", str(path)]) == 0
    return path


@pytest.fixture()
def session(server: viser.ViserServer) -> Iterator[Session]:
    s = Session(server.gui, server.scene, preset=PRESET)
    assert s.wait_idle(30)
    yield s
    s.stop()
    server.gui.reset()


def _upload(session: Session, path: Path) -> None:
    assert session.rig_view.load_recording(path.name, path.read_bytes()), session.rig_view.message.content


def _fit(session: Session) -> None:
    rv = session.rig_view
    run = rv.fit()
    assert run is not None, rv.status.content
    assert rv.wait(120), "the fit did not end"
    assert rv.result is not None, rv.status.content


def _works(session: Session) -> None:
    """The session still recomputes: a new weight gives new gains and no error."""
    before = session.results.designs.lqr.K.copy()
    session.apply_values({"q22": 7.0})
    assert session.wait_idle(30)
    assert session.error is None and not np.array_equal(session.results.designs.lqr.K, before)


# --- the overlay: sim against hardware ---------------------------------------------------


def test_an_upload_overlays_the_recording_on_the_current_plant(session: Session, recording_csv: Path) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    rec = read_recording(recording_csv)
    expected = compare(session.plant, rec, model="paper")  # the current plant, the default model
    assert (rv.current.rmse_theta, rv.current.rmse_alpha) == (expected.rmse_theta, expected.rmse_alpha)
    assert np.array_equal(rv.current.X, expected.X)
    assert rv.message.content == "✔ loaded **rec.csv**"
    text = rv.summary.content
    assert f"RMSE θ = {expected.rmse_theta:.3g} rad" in text and f"α = {expected.rmse_alpha:.3g} rad" in text
    assert f"{rec.n} samples" in text and f"{expected.segments} segments" in text
    # the plots: the recording and the replay (degrees, decimated), no fitted curve yet
    theta = rv.plots["theta"].data
    k = int(np.ceil(rec.n / rig_plots.OVERLAY_POINTS))
    assert np.allclose(theta[0], rec.t[::k] - rec.t[0]) and theta[0].size <= rig_plots.OVERLAY_POINTS
    assert np.allclose(theta[1], np.degrees(rec.theta[::k]))
    assert np.allclose(theta[2], np.degrees(expected.X[::k, 0]))
    assert np.all(np.isnan(theta[3]))
    alpha = rv.plots["alpha"].data  # drawn at the wrapped difference the RMSE takes
    err = np.radians(alpha[2] - alpha[1])
    assert np.allclose(err, (expected.X[::k, 1] - rec.alpha[::k] + np.pi) % (2 * np.pi) - np.pi, atol=1e-9)
    assert not rv.fit_button.disabled and rv.use_button.disabled and rv.export_button.disabled


def test_the_overlay_follows_a_change_of_plant(session: Session, recording_csv: Path) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    first = rv.current
    session.apply_values({"preset": "paper"})
    assert session.wait_idle(30)
    rec = read_recording(recording_csv)
    expected = compare(load_preset("paper"), rec)
    assert rv.current is not first and rv.current.rmse_alpha == expected.rmse_alpha
    assert (
        f"α = {expected.rmse_alpha:.3g} rad" in rv.summary.content
        and "(paper, paper model)" in rv.summary.content
    )


# --- the fit -------------------------------------------------------------------------------


def test_fit_recovers_the_parameters_with_progress_to_100(session: Session, recording_csv: Path) -> None:
    """The engine's bound for a ``simulate --csv`` recording (tests/test_identify.py): 1e-5 relative.

    The file prints 10 digits, so only that rounding separates it from the replay (2e-10 measured).
    """
    rv = session.rig_view
    _upload(session, recording_csv)
    assert rv.fit_names() == list(DEFAULT_FIT)
    before = rv.current
    seen: set[str] = set()
    run = rv.fit()
    assert run is not None and run.thread.name == "rip-dash-fit"  # its own thread, not the recompute worker's
    assert run.thread is not threading.current_thread()
    while rv.running is not None:  # watch the status line as the fit runs
        seen.add(rv.status.content)
        time.sleep(0.005)
    assert rv.wait(120)
    res = rv.result
    assert res is not None, rv.status.content
    for k, v in SECRET.items():
        assert res.fitted[k] == pytest.approx(v, rel=1e-5)
    assert any("iteration" in s and "cost RMSE θ" in s for s in seen), seen
    assert rv.progress.value == 100.0 and not rv.progress.animated
    assert rv.status.content.startswith(f"✔ fitted in {res.iterations} iterations")
    # the overlay: measured against the fitted replay, whose RMSE is the fit's
    assert (rv.fitted.rmse_theta, rv.fitted.rmse_alpha) == (res.rmse_theta, res.rmse_alpha)
    k = int(np.ceil(res.samples / rig_plots.OVERLAY_POINTS))
    assert np.allclose(rv.plots["theta"].data[3], np.degrees(rv.fitted.X[::k, 0]))
    # the table: every value, its interval, the RMSE before and after
    table = rv.fit_md.content
    for k, v in res.fitted.items():
        assert f"| {k} |" in table and f"**{v:.5g}**" in table
    assert f"{before.rmse_theta:.3g} → **{res.rmse_theta:.3g}** rad" in table
    assert f"{before.rmse_alpha:.3g} → **{res.rmse_alpha:.3g}** rad" in table
    assert not rv.use_button.disabled and not rv.export_button.disabled


def test_a_fit_of_no_parameter_is_a_message(session: Session, recording_csv: Path) -> None:
    rv = session.rig_view
    assert rv.fit() is None and rv.status.content == "✖ upload a recording first"
    _upload(session, recording_csv)
    for box in rv.fit_boxes.values():
        box.value = False
    assert rv.fit() is None and "name at least one parameter to fit" in rv.status.content
    _works(session)


def _wait_for_progress(session: Session, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while "⏳ fitting" not in (text := session.rig_view.status.content) or "iteration" not in text:
        assert time.monotonic() < deadline, session.rig_view.status.content
        time.sleep(0.005)


def test_cancel_stops_the_fit_within_a_bounded_time(session: Session, recording_csv: Path) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    run = rv.fit()
    _wait_for_progress(session)
    t0 = time.monotonic()
    assert rv.cancel()
    assert rv.job.wait(run, CANCEL_WITHIN), "the fit ran on after Cancel"
    assert time.monotonic() - t0 < CANCEL_WITHIN
    assert rv.result is None and rv.running is None and not rv.cancel()
    assert rv.status.content == "■ the fit was stopped: cancelled" and rv.progress.value == 0.0
    assert not rv.fit_button.disabled and rv.cancel_button.disabled
    _works(session)


def test_a_new_upload_cancels_the_fit_in_flight(session: Session, recording_csv: Path) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    run = rv.fit()
    _wait_for_progress(session)
    _upload(session, recording_csv)
    assert run.cancelled.is_set() and rv.job.wait(run, CANCEL_WITHIN)
    assert rv.result is None and rv.fitted is None and rv.running is None


def test_a_closed_tab_stops_its_fit(server: viser.ViserServer, recording_csv: Path) -> None:
    s = Session(server.gui, server.scene, preset=PRESET)
    try:
        assert s.wait_idle(30)
        _upload(s, recording_csv)
        run = s.rig_view.fit()
        _wait_for_progress(s)
        t0 = time.monotonic()
        s.stop()  # what the server does when the tab closes
        assert not run.thread.is_alive() and time.monotonic() - t0 < JOIN_TIMEOUT
        assert s.rig_view.fit() is None  # a stopped tab starts no fit
    finally:
        server.gui.reset()


def test_a_failed_fit_is_one_line_and_a_bug_is_logged_not_raised(caplog: pytest.LogCaptureFixture) -> None:
    """FitJob's error paths, with an injected engine: the engine's message, or a generic line and the log."""
    from rip_dash.identify import IdentifyError
    from rip_dash.ui.rig.fit_job import INTERNAL_FIT_ERROR, FitJob

    def failing(error: Exception):
        def fit(*args, **kwargs):
            raise error

        return fit

    for error, message in ((IdentifyError("horizon too short"), "horizon too short"),
                           (ZeroDivisionError("a bug"), INTERNAL_FIT_ERROR)):  # fmt: skip
        got: list[str] = []
        job = FitJob(
            on_progress=lambda run, p: None,
            on_done=lambda run, res, got=got: got.append("done"),
            on_error=lambda run, m, got=got: got.append(m),
            fit=failing(error),
        )
        run = job.start(None, ("Jeq",), load_preset("paper"))  # type: ignore[arg-type]
        assert job.wait(run, 10) and got == [message] and not job.running
    assert "identification failed" in caplog.text and "ZeroDivisionError" in caplog.text


class _WatchedLock:
    """A re-entrant lock that tells when a fit's thread starts waiting for it (a panel's ``lock``)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self.fit_waiting = threading.Event()

    def __enter__(self) -> _WatchedLock:
        if threading.current_thread().name == "rip-dash-fit":
            self.fit_waiting.set()
        self._lock.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


def test_the_fit_panel_ignores_a_superseded_run_and_cancel_and_stop_end_its_thread(
    server: viser.ViserServer,
) -> None:
    """FitPanel through its public seams, with an injected engine that runs until released or cancelled.

    The first run's progress report is held at the panel's lock while a second fit starts: it is
    then past FitJob's own cancel check, so only the panel's check of the run in flight can drop it.
    """
    from types import SimpleNamespace

    from rip_dash.identify import FitCancelled, FitProgress
    from rip_dash.ui.results.results_view import SentCache
    from rip_dash.ui.rig.fit_panel import FitPanel

    release = threading.Event()

    def engine(recording, names, base, *, model, progress, cancel):
        if names == ("Jeq",):  # only the first run reports
            progress(FitProgress(3, 9, {"Jeq": 1e-3}, rmse_theta=0.5, rmse_alpha=0.25, elapsed=0.1))
        while not release.is_set():
            if cancel():
                raise FitCancelled
            time.sleep(0.001)
        return SimpleNamespace(iterations=4, message=f"fitted {names[0]}")

    lock, done = _WatchedLock(), []
    panel = FitPanel(
        server.gui,
        SentCache(),
        on_done=lambda run, res: done.append((run, res.message, panel.running)),
        lock=lock,
        fit=engine,
    )
    base = load_preset("paper")
    try:
        panel.ready("Tick the parameters to fit, then Fit.")
        assert panel.running is None and panel.wait(0) and not panel.fit_button.disabled
        # a new fit supersedes the first, whose report is already on its way
        with lock:
            first = panel.start(None, ("Jeq",), base, label="paper")  # type: ignore[arg-type]
            assert lock.fit_waiting.wait(10), "the first fit did not report"
            second = panel.start(None, ("Bp",), base, label="paper")  # type: ignore[arg-type]
        assert first.cancelled.is_set() and panel.job.wait(first, CANCEL_WITHIN)
        assert panel.running is second and panel.last is second and not second.cancelled.is_set()
        assert panel.status.content == "⏳ fitting Bp from paper…" and panel.progress.value == 0.0
        assert panel.fit_button.disabled and not panel.cancel_button.disabled
        # the second ends: its result, told to the owner while it is still the run in flight
        release.set()
        assert panel.wait(10) and panel.running is None
        assert done == [(second, "fitted Bp", second)]
        assert panel.status.content == "✔ fitted in 4 iterations: fitted Bp"
        assert panel.progress.value == 100.0 and not panel.progress.animated
        assert not panel.fit_button.disabled and panel.cancel_button.disabled
        # Cancel ends the thread, and its run tells nothing
        release.clear()
        third = panel.start(None, ("Bp",), base, label="paper")  # type: ignore[arg-type]
        assert panel.progress.animated and panel.cancel()
        assert panel.job.wait(third, CANCEL_WITHIN) and panel.running is None and not panel.cancel()
        assert panel.status.content == "■ the fit was stopped: cancelled" and panel.progress.value == 0.0
        assert not panel.fit_button.disabled and panel.cancel_button.disabled
        # stop (the tab has gone) ends the thread and starts no more
        fourth = panel.start(None, ("Bp",), base, label="paper")  # type: ignore[arg-type]
        panel.stop()
        assert not fourth.thread.is_alive() and panel.running is None
        assert panel.start(None, ("Bp",), base, label="paper") is None  # type: ignore[arg-type]
        assert done == [(second, "fitted Bp", second)]
    finally:
        release.set()
        panel.stop()
        server.gui.reset()


def test_names_from_an_upload_are_shown_safely() -> None:
    from rip_dash.ui.rig import rig_texts as tx

    assert tx.safe_name("a\nb\x00.csv") == "a b .csv" and len(tx.safe_name("x" * 500)) == 81
    assert tx.escape("**bold** [link](x) <b>") == r"\*\*bold\*\* \[link\](x) \<b\>"
    assert tx.rig_name("my rig (1).csv") == "rig-my_rig_1" and tx.rig_name("../../etc/passwd") == "rig-passwd"
    assert tx.rig_name("???.CSV") == "rig-recording" and tx.fit_percent(0) == 0 and tx.fit_percent(100) == 95


# --- the fitted plant: used, exported ------------------------------------------------------


def test_use_these_parameters_redesigns_every_controller_on_the_fitted_plant(
    session: Session, recording_csv: Path
) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    before = rv.current
    _fit(session)
    fitted = rv.result.params
    assert session.results.params != fitted
    assert rv.use()
    assert session.wait_idle(30)
    res = session.results
    assert session.error is None and res.params == fitted
    assert res.designs.spec == default_design(fitted)  # the plant's design defaults, as a preset's
    expected = design_all(fitted)
    for key in ("fsf", "lqr"):
        assert np.array_equal(getattr(res.designs, key).K, getattr(expected, key).K), key
        assert np.array_equal(getattr(res.designs.discrete, key).K, getattr(expected.discrete, key).K), key
    assert np.array_equal(res.designs.A, expected.A) and np.array_equal(res.designs.B, expected.B)
    assert res.designs.swingup == expected.swingup  # the swing-up scaled to the fitted plant
    for a, b in zip(res.designs.pid.G_alpha, expected.pid.G_alpha, strict=True):  # the PID's plant model
        assert np.array_equal(a, b)
    # the Plant folder shows the fitted plant
    values = session.values()
    assert values["Bp"] == fitted.Bp and values["Vmax"] == fitted.Vmax
    assert session.setup.preset == "rig-rec" and session.setup.params == fitted
    assert "(rig-rec)" in session.panel.plant_md.content
    assert f"Jeq = {fitted.Jeq:.3e}" in session.panel.plant_md.content
    assert f"η = {fitted.eta:.4f}" in session.panel.plant_md.content
    # the overlay follows: the current plant is now the fitted one (replayed from estimated states)
    again = compare(fitted, read_recording(recording_csv))
    assert (rv.current.rmse_theta, rv.current.rmse_alpha) == (again.rmse_theta, again.rmse_alpha)
    assert rv.current.rmse_alpha < before.rmse_alpha / 10 and rv.current.rmse_theta < before.rmse_theta / 10


def test_export_rig_is_a_preset_file_that_loads_everywhere(
    session: Session, recording_csv: Path, tmp_path: Path
) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    _fit(session)
    res = rv.result
    text = rv.export()
    assert text is not None and rv.status.content.startswith("✔ downloaded **rig-rec.json**")
    data = json.loads(text)
    assert data["name"] == "rig-rec" and data["model"] == "paper"
    assert data["encoder_counts"] == preset_info(PRESET).encoder_counts
    assert set(data["identified"]) >= {"fitted", "rmse", "ci95"}
    path = tmp_path / "rig-rec.json"
    path.write_text(text)
    assert load_preset(path) == res.params  # rip_dash.plant.params, as --params reads it
    assert load_json(text).params == res.params
    assert cli.main(["design", "--params", str(path)]) == 0
    # the dashboard's own upload (Export tab) loads it: the fitted plant, its design defaults
    session.apply_values({"preset": "paper"})
    assert session.wait_idle(30)
    assert session.actions.load_file("rig-rec.json", text.encode("utf-8"))
    assert session.wait_idle(30)
    assert session.results.params == res.params
    assert np.array_equal(session.results.designs.lqr.K, design_all(res.params).lqr.K)


# --- bad recordings ---------------------------------------------------------------------------


def _csv(rows: int = MIN_ROWS, header: str = "t,theta,alpha,u") -> str:
    return header + "\n" + "".join(f"{k * 1e-3:.6f},0.0,3.14159,0.5\n" for k in range(rows))


BAD = [
    ("missing-column", _csv(header="t,theta,u").encode(), "no column 'alpha'"),
    ("time-not-increasing", _csv().replace("0.001000,", "0.000000,", 1).encode(), "time is not increasing"),
    ("nan", _csv().replace("0.5\n", "nan\n", 1).encode(), "column 'u': 'nan' is not a finite number"),
    ("text", _csv().replace("3.14159", "abc", 1).encode(), "column 'alpha': 'abc' is not a finite number"),
    ("too-few-rows", _csv(rows=MIN_ROWS - 1).encode(), f"a recording needs at least {MIN_ROWS}"),
    ("empty", b"", "the file is empty"),
    ("not-utf8", _csv().encode() + "# Gauß\n".encode("latin-1"), "not a UTF-8 text file"),
    ("too-big", b"t,theta,alpha,u\n" + b"#" * MAX_RECORDING_BYTES, "over the 16 MB limit of a recording"),
]


@pytest.mark.parametrize(("kind", "content", "words"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_recording_is_one_line_and_the_session_keeps_working(
    session: Session, recording_csv: Path, kind: str, content: bytes, words: str
) -> None:
    rv = session.rig_view
    _upload(session, recording_csv)
    shown = rv.current
    assert not rv.load_recording("bad.csv", content)
    message = rv.message.content
    assert message.startswith("✖ could not load **bad.csv**: ") and words in message, message
    assert "\n" not in message and "Traceback" not in message and len(message) < 400
    assert rv.current is shown and rv.recording is not None  # the last good recording stays
    _works(session)
    _upload(session, recording_csv)  # and the tab still loads a good one
    assert rv.message.content == "✔ loaded **rec.csv**"


# --- in a real browser ------------------------------------------------------------------------

_OVERLAY_JS = """() => {
  const plots = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart} of Object.values(plots)) {
    if (chart.root && chart.root.textContent.includes('Pendulum angle α: recording and model'))
      return [chart.data[0].length, chart.data[1].filter(Number.isFinite).length,
              chart.data[2].filter(Number.isFinite).length];
  }
  return null;
}"""


@pytest.mark.browser
def test_a_recording_uploaded_in_the_page_is_overlaid_with_its_rmse(
    browser: Browser, app: DashApp, recording_csv: Path
) -> None:
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    try:
        page.goto(app.url)
        page.wait_for_function(
            "() => window.__viserTestpoints && window.__viserTestpoints.rendererInfo.render.frame > 0",
            timeout=60_000,
        )
        page.get_by_role("tab", name="Rig").click()
        with page.expect_file_chooser() as chooser:
            page.get_by_role("button", name="Upload a recording (CSV)").click()
        chooser.value.set_files(str(recording_csv))
        expect(page.get_by_text("loaded rec.csv")).to_be_visible(timeout=30_000)
        expect(page.get_by_text("RMSE θ =", exact=False)).to_be_visible(timeout=30_000)
        page.wait_for_function(
            f"() => {{ const d = ({_OVERLAY_JS})(); return d && d[2] > 100; }}", timeout=30_000
        )
        n, measured, simulated = page.evaluate(_OVERLAY_JS)
        assert measured == n and simulated == n and 100 < n <= rig_plots.OVERLAY_POINTS
        # the session behind the page: the recording's own numbers, and no uploaded bytes kept
        found = [s for s in list(app.sessions.values()) if s.rig_view.recording is not None]
        assert len(found) == 1
        rv = found[0].rig_view
        assert rv.recording.n == read_recording(recording_csv).n
        for _ in range(100):  # the button is replaced by an empty one soon after the upload
            if rv.upload.value.content == b"":
                break
            page.wait_for_timeout(100)
        assert rv.upload.value.content == b""
        expect(page.get_by_text(f"α = {rv.current.rmse_alpha:.3g} rad", exact=False)).to_be_visible()
    finally:
        page.close()
