"""Wiring of the dashboard against a real viser server (no browser).

The app runs in-process on a free port. Sessions are driven through their
widget handles (as viser does for programmatic changes) and, for the per-tab
tests, through real websocket clients speaking viser's protocol: a
``GuiUpdateMessage`` sent over the socket is exactly what a browser sends
when a slider moves.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest
import viser
import websockets

from rip_dash.export import load_json
from rip_dash.ui import DashApp
from rip_dash.ui import state as st
from rip_dash.ui.plots import locus_data, nice_range, s_plane_data, time_grid, time_series_data
from rip_dash.ui.scene import JOINT_OFFSET, tip_positions
from rip_dash.ui.session import Session

# --- pure state helpers --------------------------------------------------------------


def eventually(condition, timeout: float = 10.0, period: float = 0.02) -> bool:
    """Poll ``condition()`` until it holds or ``timeout`` [s] passes: timing-robust under load."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(period)
    return bool(condition())


def test_default_values_reproduce_engine_defaults() -> None:
    from rip_dash.design import DesignSpec
    from rip_dash.params import PlantParams
    from rip_dash.simulate import SimSpec

    params, design, sim = st.specs_from_values(st.default_values(), PlantParams())
    assert design == DesignSpec()
    assert sim == SimSpec()
    assert params == PlantParams()


def test_values_round_trip_through_specs() -> None:
    from rip_dash.params import PlantParams

    values = st.default_values()
    values.update(q22=12.5, Ki=95.0, alpha0=180.0, scenario="swingup", duration=8.0, Vmax=7.5, model="full")
    params, design, sim = st.specs_from_values(values, PlantParams())
    assert design.q[1] == 12.5 and design.pid_inner[0] == 95.0
    assert sim.swingup and sim.model == "full" and math.isclose(sim.x0[1], math.pi)
    assert params.Vmax == 7.5
    back = st.values_from_specs(params, design, sim)
    for key in ("q22", "Ki", "alpha0", "duration", "Vmax"):
        assert math.isclose(back[key], values[key]), key
    assert back["scenario"] == "swingup" and back["model"] == "full"


def test_bad_values_raise_value_error_with_the_engines_message() -> None:
    from rip_dash.params import PlantParams

    values = st.default_values()
    values["R"] = 0.0
    with pytest.raises(ValueError, match="R must be > 0"):
        st.specs_from_values(values, PlantParams())
    values = st.default_values()
    values.update(catch_enter_deg=30.0, catch_exit_deg=10.0)
    with pytest.raises(ValueError, match="catch angles"):
        st.specs_from_values(values, PlantParams())


def test_gains_markdown_shows_the_papers_gains_to_4_decimals(designs) -> None:
    text = st.gains_markdown(designs)
    for k in designs.fsf.K:
        assert f"{k:.4f}" in text
    for k in designs.lqr.K:
        assert f"{k:.4f}" in text
    assert "-2.4495" in text and "C1(z) = 80.0000" in text


def test_poles_and_table_markdown(designs) -> None:
    from rip_dash.design import DesignSpec
    from rip_dash.params import PlantParams
    from rip_dash.simulate import SimSpec

    text = st.poles_markdown(designs)
    assert "FSF (s)" in text and "PID (z)" in text and "-0.0000" not in text
    res = st.compute(PlantParams(), DesignSpec(), SimSpec())
    table = st.table_markdown(res.tables)
    assert "FSF (paper)" in table and "0.16" in table and "**LQR** (sim)" in table


def test_format_complex() -> None:
    assert st.format_complex(-1.23456 + 2.5j) == "-1.2346 ± 2.5000j"
    assert st.format_complex(-0.00001) == "0.0000"


def test_plot_helpers_keep_shapes_and_ranges(designs) -> None:
    from rip_dash.simulate import SimSpec, simulate

    run = simulate(designs, SimSpec(duration=3.0))
    t = time_grid(3.0)
    data = time_series_data(t, {"lqr": run}, {}, "alpha")
    assert len(data) == 7 and all(d.shape == t.shape for d in data)
    assert np.all(np.isnan(data[1])) and np.isfinite(data[2]).all()  # FSF hidden, LQR shown
    assert math.isclose(data[2][0], 5.0, abs_tol=1e-9)  # alpha0 = 5 deg
    lo, hi = nice_range(data[1:])
    assert lo < np.nanmin(data[2]) and hi > 5.0
    aligned, _ = s_plane_data(designs)
    assert np.all(np.diff(aligned[0]) >= 0)  # uPlot needs ascending x
    loc = locus_data(designs)
    assert np.all(np.diff(loc[0]) >= 0) and len(loc) == 6


def test_tip_positions_geometry() -> None:
    reach = 0.2 + JOINT_OFFSET  # the pendulum's axis is just beyond the arm's end
    tips = tip_positions(np.array([0.0, math.pi / 2]), np.array([0.0, math.pi]), r=0.2, L=0.3)
    assert np.allclose(tips[0, :2], [reach, 0.0]) and tips[0, 2] > tips[1, 2]  # upright above hanging
    assert np.allclose(tips[1, :2], [0.0, reach], atol=1e-12)  # arm turned by 90 deg


# --- a running server ------------------------------------------------------------


@pytest.fixture(scope="module")
def shared_app() -> Iterator[DashApp]:
    app = DashApp(port=0, shared=True).start()
    session = app.shared_session
    assert session is not None and session.wait_idle(10)
    yield app
    app.stop()


@pytest.fixture()
def session(shared_app: DashApp) -> Iterator[Session]:
    s = shared_app.shared_session
    assert s is not None
    s.apply_values(st.default_values(s.base_params))
    s.wait_idle(10)
    yield s
    s._tap = None
    s.apply_values(st.default_values(s.base_params))
    s.wait_idle(10)


def _change(session: Session, name: str, value: float) -> None:
    session.inputs[name].value = value
    assert session.wait_idle(10)


def test_server_binds_localhost_by_default(shared_app: DashApp) -> None:
    assert shared_app.host == "127.0.0.1"
    assert shared_app.server is not None and shared_app.server.get_host() == "127.0.0.1"
    assert shared_app.url.startswith("http://127.0.0.1:")


def test_other_host_logs_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    app = DashApp(host="0.0.0.0", port=0)
    with caplog.at_level(logging.WARNING, logger="rip_dash.ui"):
        app.start()
    try:
        assert any("reachable from other machines" in r.message for r in caplog.records)
    finally:
        app.stop()


def test_unknown_preset_fails_early() -> None:
    with pytest.raises(ValueError, match="unknown preset"):
        DashApp(preset="nope")


def test_default_results_and_gains_text(session: Session) -> None:
    res = session.results
    assert res is not None and session.error is None
    assert np.allclose(res.designs.lqr.K, [-2.4495, 27.5834, -2.5505, 3.9198], atol=1e-3)
    assert "-8.9151" in session.gains_md.content and "-2.4495" in session.gains_md.content
    assert set(res.runs) == {"fsf", "lqr", "pid"}
    assert "balanced" in session.status_md.content


def test_changing_q22_changes_lqr_gains_and_plots(session: Session) -> None:
    before_md = session.gains_md.content
    before_plot = np.array(session.response_plots["alpha"].data[2])
    before_k = session.results.designs.lqr.K.copy()
    session.inputs["q22"].value = 50.0
    assert session.wait_idle(10)
    after_k = session.results.designs.lqr.K
    assert not np.allclose(before_k, after_k)
    assert np.allclose(session.results.designs.fsf.K, session.results.designs.fsf.K)
    assert session.gains_md.content != before_md and f"{after_k[1]:.4f}" in session.gains_md.content
    after_plot = np.array(session.response_plots["alpha"].data[2])
    assert not np.allclose(before_plot, after_plot, equal_nan=True)


def test_log_slider_drives_its_number_box(session: Session) -> None:
    slider = session.log_sliders["q22"]

    class Event:  # what viser passes for a browser event
        client = object()

    slider.value = 2.0  # programmatic: does not touch the number
    session._on_log_slider(Event(), "q22")
    assert session.inputs["q22"].value == 100.0
    session.wait_idle(10)
    assert session.results.designs.spec.q[1] == 100.0


def test_previous_trace_is_the_setting_before_the_last_change(session: Session) -> None:
    first = session.results.runs["lqr"]
    time.sleep(0.7)  # a new gesture
    _change(session, "q22", 30.0)
    prev = np.array(session.response_plots["alpha"].data[5])  # LQR (previous)
    t = np.array(session.response_plots["alpha"].data[0])
    expected = np.interp(t, first.t, np.degrees(first.x[:, 1]))
    assert np.allclose(prev, expected)


def test_bad_value_shows_message_and_keeps_last_good_results(session: Session) -> None:
    good = session.results
    good_md = session.gains_md.content
    _change(session, "R", -1.0)
    assert session.error is not None and "R must be > 0" in session.error
    assert "R must be > 0" in session.status_md.content and "last good" in session.status_md.content
    assert session.results is good and session.gains_md.content == good_md
    _change(session, "R", 2.0)
    assert session.error is None and session.results is not good


def test_failing_run_is_reported_and_a_diverged_one_keeps_the_last_good_run(session: Session) -> None:
    import dataclasses

    _change(session, "alpha0", 40.0)  # released outside the catch window: nobody balances
    assert not session.results.runs["fsf"].balanced
    assert "⚠ FSF: not balanced" in session.status_md.content
    _change(session, "alpha0", 5.0)
    good_fsf = session.results.runs["fsf"]
    res = session.results
    bad = dataclasses.replace(res.runs["fsf"], status="diverged", t=res.runs["fsf"].t[:100])
    session._publish(dataclasses.replace(res, runs={**res.runs, "fsf": bad}), session.read_values())
    assert session._shown["fsf"] is good_fsf
    assert "diverged" in session.status_md.content and "last good run for FSF" in session.status_md.content


def test_worker_coalesces_bursts_latest_wins(session: Session) -> None:
    start = session.cycles
    for i in range(200):
        session.inputs["q22"].value = 1.0 + i
    assert session.wait_idle(10)
    assert session.cycles - start < 50  # far fewer cycles than changes
    assert session.results.designs.spec.q[1] == 200.0


def test_swingup_scenario_catches_and_balances(session: Session) -> None:
    session.apply_values({"scenario": "swingup", "alpha0": 180.0, "duration": 10.0})
    assert session.wait_idle(10)
    res = session.results
    assert res.sim.swingup and math.isclose(res.sim.x0[1], math.pi)
    assert res.runs["lqr"].catch_times and res.runs["lqr"].balanced
    modes = set(np.unique(res.runs["lqr"].mode))
    assert {1, 2} <= modes  # swing-up, then balance


def test_tap_adds_an_impulse_and_replays(session: Session) -> None:
    session._seek(2.0, play=False)
    clips = session.clips
    start = time.monotonic()
    session.tap()
    assert session.wait_idle(10)
    sim = session.results.sim
    assert sim.impulse_time == pytest.approx(2.0) and sim.impulse == 3.0
    # a clip of the new run starts 0.3 s before the tap, and has played on for at most
    # the wall time since (at speed 1), however loaded the machine is
    assert eventually(lambda: session.clips > clips)
    assert session.clip is not None and session.clip.t0 == pytest.approx(1.7)
    assert session.clip.run is session._shown["lqr"]
    elapsed = time.monotonic() - start
    assert 1.7 - 1e-9 <= session.playback_time <= 1.7 + float(session.speed.value) * elapsed + 1e-6
    assert "tap" in session.status_md.content


def test_export_text_loads_back_into_the_dashboard(session: Session) -> None:
    from rip_dash.export import export_text

    _change(session, "q22", 7.0)
    _change(session, "Ki", 90.0)
    res = session.results
    text = export_text("json", res.designs, sim=res.sim, preset=session.preset)
    session.apply_values(st.default_values(session.base_params))
    session.wait_idle(10)
    assert session.results.designs.spec.q[1] == 1.0
    loaded = load_json(text)
    session.load_state(loaded.preset, loaded.params, loaded.design, loaded.sim)
    assert session.wait_idle(10)
    assert session.results.designs.spec.q[1] == 7.0
    assert session.results.designs.spec.pid_inner[0] == 90.0
    assert np.allclose(session.results.designs.lqr.K, res.designs.lqr.K)


def test_upload_of_a_broken_file_shows_a_message(session: Session) -> None:
    session.upload._impl.value = viser.UploadedFile("broken.json", b"{not json")
    session._on_upload(None)
    assert "could not load" in session.export_md.content
    assert session.error is None


def test_preset_change_redraws_and_redesigns(session: Session) -> None:
    session.preset_choice.value = "paper-pid"
    assert session.wait_idle(10)
    assert session.results.params.r == pytest.approx(0.19994)
    assert session.rig.r == pytest.approx(0.19994)
    session.preset_choice.value = "paper"
    assert session.wait_idle(10)
    assert session.results.params.r == pytest.approx(0.215)


def test_playback_is_one_clip_and_the_still_rig_returns(session: Session) -> None:
    start = time.monotonic()
    session._seek(0.0, play=True)
    assert eventually(lambda: session.clip is not None and session.playback_time > 0.2)
    assert session.playback_time < 0.2 + (time.monotonic() - start) * float(session.speed.value) + 0.1
    assert session.rig.player is not None  # the browser plays the clip by itself
    assert eventually(lambda: not session.rig.arm.visible)  # the still rig hides once it has loaded
    # the time slider follows about once a second (SCRUB_PERIOD)
    assert eventually(lambda: session.time_slider.value > 0.1)
    # pausing puts the still rig back where the clip was
    session._seek(session.playback_time, play=False)
    t = session.playback_time
    run = session._run
    k = round(t / run.spec.dt)
    assert session.clip is None and session.rig.player is None and session.rig.arm.visible
    assert np.allclose(
        session.rig.pendulum.wxyz, [math.cos(run.x[k, 1] / 2), math.sin(run.x[k, 1] / 2), 0, 0]
    )
    assert session.play_buttons.options[0] == "Play"
    # scrubbing moves the still rig
    session.time_slider.value = 0.0
    session._seek(0.0, play=False)
    assert eventually(
        lambda: np.allclose(
            session.rig.pendulum.wxyz, [math.cos(run.x[0, 1] / 2), math.sin(run.x[0, 1] / 2), 0, 0], atol=2e-3
        )
    )
    session._seek(0.0, play=True)


# --- real websocket clients: one session per tab ------------------------------------------


class _Client:
    """A minimal viser protocol client on its own event-loop thread."""

    def __init__(self, url: str) -> None:
        self.url = url.replace("http", "ws")
        self.loop = asyncio.new_event_loop()
        self.ws = None
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self._run(self._connect())

    def _run(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(10)

    async def _connect(self) -> None:
        self.ws = await websockets.connect(
            self.url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None
        )
        self.reader = asyncio.ensure_future(self._drain())
        # viser counts a client as connected at its first camera report, as a browser sends
        camera = {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.5, -0.5, 0.5],
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 600,
            "image_width": 800,
            "look_at": [0.0, 0.0, 0.2],
            "up_direction": [0.0, 0.0, 1.0],
        }
        await self.ws.send(msgspec.msgpack.encode(camera))

    async def _drain(self) -> None:
        try:
            async for _ in self.ws:
                pass
        except websockets.ConnectionClosed:
            pass

    def send_update(self, uuid: str, value: float) -> None:
        message = {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}
        payload = msgspec.msgpack.encode(message)
        self._run(self.ws.send(payload))

    def close(self) -> None:
        self._run(self.ws.close())
        self.loop.call_soon_threadsafe(self.loop.stop)


def _wait_for(pred, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError("condition not reached")


def test_each_tab_gets_its_own_session() -> None:
    app = DashApp(port=0).start()
    try:
        a = _Client(app.url)
        _wait_for(lambda: len(app.sessions) == 1)
        b = _Client(app.url)
        _wait_for(lambda: len(app.sessions) == 2)
        sa, sb = (app.sessions[k] for k in sorted(app.sessions))
        assert sa.wait_idle(10) and sb.wait_idle(10)
        k_b = sb.results.designs.lqr.K.copy()
        a.send_update(sa.inputs["q22"]._impl.uuid, 40.0)
        _wait_for(lambda: sa.results is not None and sa.results.designs.spec.q[1] == 40.0)
        sb.wait_idle(10)
        assert np.allclose(sb.results.designs.lqr.K, k_b)  # the other tab is untouched
        assert sb.inputs["q22"].value == 1.0
        a.close()
        _wait_for(lambda: len(app.sessions) == 1)
        assert sa.stopped
        b.close()
    finally:
        app.stop()


def test_shared_mode_every_tab_follows_one_session(shared_app: DashApp) -> None:
    s = shared_app.shared_session
    a = _Client(shared_app.url)
    try:
        time.sleep(0.3)
        assert not shared_app.sessions  # no per-tab sessions
        a.send_update(s.inputs["q22"]._impl.uuid, 25.0)
        _wait_for(lambda: s.results.designs.spec.q[1] == 25.0)
    finally:
        a.close()
        s.apply_values(st.default_values(s.base_params))
        s.wait_idle(10)


def test_bad_value_over_the_socket_keeps_the_server_serving() -> None:
    app = DashApp(port=0).start()
    try:
        a = _Client(app.url)
        _wait_for(lambda: len(app.sessions) == 1)
        s = next(iter(app.sessions.values()))
        s.wait_idle(10)
        a.send_update(s.inputs["catch_enter_deg"]._impl.uuid, 29.0)
        a.send_update(s.inputs["catch_exit_deg"]._impl.uuid, 10.0)
        _wait_for(lambda: s.error is not None and "catch angles" in s.error)
        a.send_update(s.inputs["catch_exit_deg"]._impl.uuid, 40.0)
        _wait_for(lambda: s.error is None)
        b = _Client(app.url)  # still accepting new tabs
        _wait_for(lambda: len(app.sessions) == 2)
        a.close()
        b.close()
    finally:
        app.stop()


def test_animation_resumes_after_a_bad_value(session: Session) -> None:
    _change(session, "R", -1.0)
    assert session.error is not None
    clips = session.clips
    session._seek(0.0, play=True)
    assert eventually(
        lambda: session.clips > clips and session.playback_time > 0.2
    )  # the last good run plays
    _change(session, "R", 1.0)


def test_finished_run_replays_after_a_change_and_loop_repeats(session: Session) -> None:
    end = float(session._run.t[-1])
    session._seek(end - 0.2, play=True)
    # plays to the end once, then the still rig holds the last pose
    assert eventually(lambda: session.clip is None and session.playback_time == pytest.approx(end))
    time.sleep(0.3)
    assert session.clip is None
    clips = session.clips
    _change(session, "q22", 3.0)
    # REPLAY_AFTER (1 s) after the change, the new run starts over
    assert eventually(lambda: session.clips > clips)
    assert session.clip.t0 == 0.0 and session.clip.run is session._shown["lqr"]
    session.loop.value = True
    session._seek(end - 0.2, play=True)
    assert eventually(lambda: session.clip is not None and session.clip.t0 == pytest.approx(end - 0.2))
    # LOOP_HOLD at the end, then again from the start
    assert eventually(lambda: session.clip is not None and session.clip.t0 == 0.0)
    session.loop.value = False


def test_replay_waits_for_the_changes_to_pause(session: Session) -> None:
    from rip_dash.ui.session import REPLAY_AFTER

    end = float(session._run.t[-1])
    session._seek(end - 0.2, play=True)
    assert eventually(lambda: session.clip is None and session.playback_time == pytest.approx(end))
    clips = session.clips
    for i in range(8):  # a burst: a change every 0.2 s
        session.inputs["q22"].value = 1.0 + 0.5 * (i + 1)
        last = time.perf_counter()
        time.sleep(0.2)
        assert session.clips == clips  # no scene update while the changes come
    assert eventually(lambda: session.clips > clips)
    # the new run replays once the changes have paused for REPLAY_AFTER (one 50 ms tick of slack)
    assert session.clip.started - last >= REPLAY_AFTER - 0.05
    assert session.clip.run is session._shown["lqr"] and session.clip.t0 == 0.0


def test_still_rig_is_resent_only_when_it_moves(session: Session) -> None:
    end = float(session._run.t[-1])
    session._seek(end, play=False)
    assert eventually(lambda: session._still_shown is not None and not session._still_dirty)
    shown = session._still_shown
    _change(session, "q22", 1.2)  # the run's end pose (balanced) moves by far less than a pixel
    assert eventually(lambda: not session._still_stale, timeout=5.0)
    assert session._still_shown is shown  # nothing was sent
    session._seek(0.5, play=False)  # scrubbing moves it at once
    assert eventually(lambda: session._still_shown is not shown)
    k = round(0.5 / session._run.spec.dt)
    assert session._still_shown[1] == pytest.approx(session._run.x[k, 1])
    session._seek(0.0, play=True)
