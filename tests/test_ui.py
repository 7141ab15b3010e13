"""Wiring of the dashboard against a real viser server (no browser).

The app runs in-process on a free port. Sessions are driven through their
public seams (``apply_values``, ``dispatch``, ``player.seek``, the actions)
and, for the per-tab tests, through real websocket clients speaking viser's
protocol: a ``GuiUpdateMessage`` sent over the socket is exactly what a
browser sends when a slider moves or a box is typed into. A client finds a
widget's uuid the way a browser does, in the messages that create it (viser
has no public id on a handle).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser
import websockets

from benchmarks.bench_load import CAMERA, decode_frame, encode, gui_update
from rip_dash.export import load_json
from rip_dash.ui import DashApp
from rip_dash.ui.panel import controls as ct
from rip_dash.ui.panel import values as cv
from rip_dash.ui.panel.actions import ActionId
from rip_dash.ui.panel.panel import NORMALISE_AFTER
from rip_dash.ui.panel.weight_box import WeightBox
from rip_dash.ui.playback.playback import REPLAY_AFTER, Mode
from rip_dash.ui.playback.scene import JOINT_OFFSET, tip_positions
from rip_dash.ui.results import state as st
from rip_dash.ui.results import texts as tx
from rip_dash.ui.results.history import GESTURE_GAP
from rip_dash.ui.results.plots import locus_data, nice_range, s_plane_data, time_grid, time_series_data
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
    from rip_dash.plant.params import PlantParams
    from rip_dash.sim.simulate import SimSpec

    params, design, sim = cv.specs_from_values(cv.default_values(), PlantParams())
    assert design == DesignSpec()
    assert sim == SimSpec(estimator="true")  # the Estimator folder names the paper's: the same run
    assert params == PlantParams()


def test_values_round_trip_through_specs() -> None:
    from rip_dash.plant.params import PlantParams

    values = cv.default_values()
    values.update(q22=12.5, Ki=95.0, alpha0=180.0, scenario="swingup", duration=8.0, Vmax=7.5, model="full")
    params, design, sim = cv.specs_from_values(values, PlantParams())
    assert design.q[1] == 12.5 and design.pid_inner[0] == 95.0
    assert sim.swingup and sim.model == "full" and math.isclose(sim.x0[1], math.pi)
    assert params.Vmax == 7.5
    back = cv.values_from_specs(params, design, sim)
    for key in ("q22", "Ki", "alpha0", "duration", "Vmax"):
        assert math.isclose(back[key], values[key]), key
    assert back["scenario"] == "swingup" and back["model"] == "full"


def test_bad_values_raise_value_error_with_the_engines_message() -> None:
    from rip_dash.plant.params import PlantParams

    values = cv.default_values()
    values["R"] = 0.0
    with pytest.raises(ValueError, match="R must be > 0"):
        cv.specs_from_values(values, PlantParams())
    values = cv.default_values()
    values.update(catch_enter_deg=30.0, catch_exit_deg=10.0)
    with pytest.raises(ValueError, match="catch angles"):
        cv.specs_from_values(values, PlantParams())


def test_gains_markdown_shows_the_papers_gains_to_4_decimals(designs) -> None:
    text = tx.gains_markdown(designs)
    for k in designs.fsf.K:
        assert f"{k:.4f}" in text
    for k in designs.lqr.K:
        assert f"{k:.4f}" in text
    assert "-2.4495" in text and "C1(z) = 80.0000" in text


def test_poles_and_table_markdown(designs) -> None:
    from rip_dash.design import DesignSpec
    from rip_dash.plant.params import PlantParams
    from rip_dash.sim.simulate import SimSpec

    text = tx.poles_markdown(designs)
    assert "FSF (s)" in text and "PID (z)" in text and "-0.0000" not in text
    res = st.compute(PlantParams(), DesignSpec(), SimSpec())
    table = tx.table_markdown(res.tables)
    assert "FSF (paper)" in table and "0.16" in table and "**LQR** (sim)" in table


def test_format_complex() -> None:
    assert tx.format_complex(-1.23456 + 2.5j) == "-1.2346 ± 2.5000j"
    assert tx.format_complex(-0.00001) == "0.0000"


def test_plot_helpers_keep_shapes_and_ranges(designs) -> None:
    from rip_dash.sim.simulate import SimSpec, simulate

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


def test_run_signals_equal_the_plain_series_and_reuse_unchanged_runs(designs) -> None:
    from rip_dash.sim.simulate import SimSpec, simulate
    from rip_dash.ui.results.plots import RunSignals

    fsf = simulate(designs, SimSpec(duration=2.0, controller="fsf"))
    lqr = simulate(designs, SimSpec(duration=2.0))
    lqr_new = simulate(designs, SimSpec(duration=2.0, x0=(0.0, math.radians(7.0), 0.0, 0.0)))
    signals = RunSignals()
    t = signals.grid(2.0)
    assert signals.grid(2.0) is t and np.array_equal(t, time_grid(2.0))
    for key in ("alpha", "theta", "V"):
        data, y_range = signals.series(t, {"fsf": fsf, "lqr": lqr}, {"lqr": lqr}, key)
        plain = time_series_data(t, {"fsf": fsf, "lqr": lqr}, {"lqr": lqr}, key)
        assert len(data) == len(plain) == 7
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(data, plain, strict=True))
        assert y_range == nice_range(plain[1:])  # from the kept extremes, the same rounding
    before, _ = signals.series(t, {"fsf": fsf, "lqr": lqr}, {"lqr": lqr}, "alpha")
    after, _ = signals.series(t, {"fsf": fsf, "lqr": lqr_new}, {"lqr": lqr}, "alpha")
    assert after[1] is before[1] and after[5] is before[2]  # FSF unchanged; the old LQR now previous
    assert after[2] is not before[2] and not np.array_equal(after[2], before[2])
    assert not after[2].flags.writeable  # shared across calls: read-only
    with pytest.raises(ValueError, match="grid"):
        signals.series(time_grid(2.0), {"lqr": lqr}, {}, "alpha")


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
    s.dispatch(ActionId.CLEAR_TAP)
    s.apply_values(cv.default_values(s.setup.params))
    assert s.wait_idle(10)
    yield s
    s.dispatch(ActionId.CLEAR_TAP)
    s.playback.loop.value = False
    s.apply_values({"preset": "paper"})
    s.apply_values(cv.default_values(s.setup.params))
    s.wait_idle(10)


def _change(session: Session, name: str, value: Any) -> None:
    session.apply_values({name: value})
    assert session.wait_idle(10)


def _lqr_plot(session: Session, series: int) -> np.ndarray:
    return np.array(session.view.responses.plots["alpha"].data[series])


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


def test_every_action_has_a_handler(session: Session) -> None:
    assert all(action in session.actions.table for action in ActionId)


def test_default_results_and_gains_text(session: Session) -> None:
    res = session.results
    assert res is not None and session.error is None
    assert np.allclose(res.designs.lqr.K, [-2.4495, 27.5834, -2.5505, 3.9198], atol=1e-3)
    gains = session.view.responses.gains_md.content
    assert "-8.9151" in gains and "-2.4495" in gains
    assert set(res.runs) == {"fsf", "lqr", "pid"}
    assert "balanced" in session.view.status_md.content


def test_changing_q22_changes_lqr_gains_and_plots_but_not_fsf(session: Session) -> None:
    before_md = session.view.responses.gains_md.content
    before_plot = _lqr_plot(session, 2)
    before_lqr = session.results.designs.lqr.K.copy()
    before_fsf = session.results.designs.fsf.K.copy()
    _change(session, "q22", 50.0)
    after = session.results.designs
    assert not np.allclose(before_lqr, after.lqr.K)
    assert np.array_equal(after.fsf.K, before_fsf)  # a Q weight does not touch the pole-placement design
    gains = session.view.responses.gains_md.content
    assert gains != before_md and f"{after.lqr.K[1]:.4f}" in gains
    assert not np.allclose(before_plot, _lqr_plot(session, 2), equal_nan=True)


def test_apply_writes_a_weights_text_and_its_log_slider(session: Session) -> None:
    _change(session, "q22", 0.002)
    assert session.panel.inputs["q22"].value == "0.002"
    slider = session.panel.log_sliders["q22"]  # log10(0.002) = -2.699: at the step's decimals (0.05)
    assert slider.value == -2.70 and slider.precision == 2  # the exact value is the text box's
    _change(session, "q44", 0.0)  # 0 is allowed for q: the slider's far left
    assert session.panel.inputs["q44"].value == "0"
    assert session.panel.log_sliders["q44"].value == ct.CONTROL_BY_NAME["q44"].lo
    assert session.results.designs.spec.q[3] == 0.0
    _change(session, "R", 1e-5)
    assert session.panel.inputs["R"].value == "1e-5" and session.results.designs.spec.R == 1e-5


def test_previous_trace_is_the_setting_before_the_last_change(session: Session) -> None:
    first = session.results.runs["lqr"]
    time.sleep(GESTURE_GAP + 0.1)  # the rule is about time: let a new gesture begin
    _change(session, "q22", 30.0)
    assert session.history.previous["lqr"] is first
    prev = _lqr_plot(session, 5)  # LQR (previous)
    t = _lqr_plot(session, 0)
    assert np.allclose(prev, np.interp(t, first.t, np.degrees(first.x[:, 1])))


def test_bad_value_shows_message_and_keeps_last_good_results(session: Session) -> None:
    good = session.results
    good_md = session.view.responses.gains_md.content
    _change(session, "R", -1.0)
    assert session.error is not None and "R must be > 0" in session.error
    status = session.view.status_md.content
    assert "R must be > 0" in status and "last good" in status
    assert session.results is good and session.view.responses.gains_md.content == good_md
    _change(session, "R", 2.0)
    assert session.error is None and session.results is not good


def test_not_balanced_is_reported(session: Session) -> None:
    _change(session, "alpha0", 40.0)  # released outside the catch window: nobody balances
    assert not session.results.runs["fsf"].balanced
    assert "⚠ FSF: not balanced" in session.view.status_md.content


def test_a_diverged_run_keeps_the_last_good_run_on_screen() -> None:
    """The engine is injected: from the second cycle on, its FSF run diverges."""
    calls = {"n": 0}

    def diverging(params, design, sim, tap=None):
        res = st.compute(params, design, sim, tap=tap)
        calls["n"] += 1
        if calls["n"] == 1:
            return res
        fsf = res.runs["fsf"]
        bad = dataclasses.replace(fsf, status="diverged", t=fsf.t[:100], x=fsf.x[:100], mode=fsf.mode[:100])
        return dataclasses.replace(res, runs={**res.runs, "fsf": bad})

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server.gui, server.scene, compute=diverging)
    try:
        assert session.wait_idle(20)
        good = session.results.runs["fsf"]
        session.apply_values({"q22": 2.0})
        assert session.wait_idle(10) and calls["n"] >= 2
        assert session.results.runs["fsf"].status == "diverged"
        assert session.history.shown["fsf"] is good
        status = session.view.status_md.content
        assert "FSF: the simulation diverged" in status and "last good run for FSF" in status
        fsf_plot = _lqr_plot(session, 1)  # the FSF series shows the good run, over the whole time
        assert np.isfinite(fsf_plot).all()
    finally:
        session.stop()
        server.stop()


def test_detail_views_follow_the_last_change_of_a_burst() -> None:
    """During a burst only the urgent views follow each change; the details follow the last one."""

    def slow(params, design, sim, tap=None):
        time.sleep(0.03)  # a loaded server: changes arrive faster than results
        return st.compute(params, design, sim, tap=tap)

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server.gui, server.scene, compute=slow)
    detail_calls = []
    show_details = session.view.show_details
    session.view.show_details = lambda results: (detail_calls.append(results), show_details(results))[1]
    try:
        assert session.wait_idle(20)
        start_cycles, start_details = session.cycles, len(detail_calls)
        for i in range(40):
            session.apply_values({"q22": 2.0 + i})
            time.sleep(0.005)
        assert session.wait_idle(20)
        cycles = session.cycles - start_cycles
        details = len(detail_calls) - start_details
        assert cycles >= 3, "the burst should take several cycles"
        assert details < cycles, f"{details} detail updates for {cycles} results"
        # the details show the final results: the LQR poles of q22 = 41, as a fresh design gives
        assert detail_calls[-1] is session.results and session.results.designs.spec.q[1] == 41.0
        assert (
            tx.poles_markdown(session.results.designs)
            == session.view.views["Poles & analysis"].poles_md.content
        )
    finally:
        session.stop()
        server.stop()


def test_stop_ends_the_sessions_threads() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    before = threading.active_count()
    session = Session(server.gui, server.scene)
    try:
        assert session.wait_idle(20)
        assert session.worker.alive and session.player.alive
    finally:
        session.stop()
        server.stop()
    assert session.stopped and not session.worker.alive and not session.player.alive
    assert eventually(lambda: threading.active_count() <= before)


def test_worker_coalesces_bursts_latest_wins(session: Session) -> None:
    start = session.cycles
    for i in range(200):
        session.apply_values({"q22": 1.0 + i})
    assert session.wait_idle(10)
    assert session.cycles - start < 50  # far fewer cycles than changes
    assert session.results.designs.spec.q[1] == 200.0


def test_swingup_scenario_catches_and_balances(session: Session) -> None:
    session.apply_values({"scenario": "swingup", "alpha0": 180.0, "duration": 10.0})
    assert session.wait_idle(10)
    res = session.results
    assert res.sim.swingup and math.isclose(res.sim.x0[1], math.pi)
    assert res.runs["lqr"].catch_times and res.runs["lqr"].balanced
    assert {1, 2} <= set(np.unique(res.runs["lqr"].mode))  # swing-up, then balance


def test_tap_adds_an_impulse_and_replays(session: Session) -> None:
    player = session.player
    player.seek(2.0, play=False)
    clips = player.clips
    start = time.monotonic()
    assert session.dispatch(ActionId.TAP)
    assert session.wait_idle(10)
    sim = session.results.sim
    assert sim.impulse_time == pytest.approx(2.0) and sim.impulse == 3.0
    # a clip of the new run starts 0.3 s before the tap, and has played on for at most
    # the wall time since (at speed 1), however loaded the machine is
    assert eventually(lambda: player.clips > clips and player.run is session.history.shown["lqr"])
    clip = player.state.clip
    assert clip is not None and clip.t0 == pytest.approx(1.7)
    elapsed = time.monotonic() - start
    speed = float(session.playback.speed.value)
    assert 1.7 - 1e-9 <= player.playback_time <= 1.7 + speed * elapsed + 1e-6
    assert "tap of 3 rad/s at t = 2.00 s" in session.view.status_md.content
    session.dispatch(ActionId.CLEAR_TAP)
    assert session.wait_idle(10)
    assert session.results.sim.impulse == 0.0 and "tap" not in session.view.status_md.content


def test_export_text_loads_back_into_the_dashboard(session: Session) -> None:
    _change(session, "q22", 7.0)
    _change(session, "Ki", 90.0)
    res = session.results
    text = session.actions.download("json")  # no client: the text, and a message in the page
    assert text is not None and "downloaded **rip_gains.json**" in session.export.message.content
    _change(session, "q22", 1.0)
    assert session.results.designs.spec.q[1] == 1.0
    assert session.actions.load_file("saved.json", text.encode("utf-8"))
    assert session.wait_idle(10)
    assert session.results.designs.spec.q[1] == 7.0
    assert session.results.designs.spec.pid_inner[0] == 90.0
    assert np.allclose(session.results.designs.lqr.K, res.designs.lqr.K)
    assert session.panel.inputs["q22"].value == "7"
    assert "loaded **saved.json**" in session.export.message.content
    assert load_json(text).design.q[1] == 7.0


def test_a_loaded_plant_is_named_in_the_preset_dropdown(session: Session) -> None:
    from rip_dash.ui.panel.actions import MAX_PLANT_LABEL

    params = dataclasses.asdict(dataclasses.replace(session.setup.params, Beq=0.006))
    name = "my\n rig  " + "x" * 80  # a file's own name for its plant: any string
    assert session.actions.load_file("rig.json", json.dumps({"name": name, "params": params}).encode())
    assert session.wait_idle(10) and session.results.params.Beq == 0.006
    shown = session.panel.preset.value
    assert shown.startswith("my rig xxx") and len(shown) == MAX_PLANT_LABEL and shown.endswith("…")
    assert shown in session.panel.preset.options and session.panel.preset_name == shown
    assert f"preset {shown}" in session.export.message.content


@pytest.mark.parametrize(
    ("content", "message"), [(b"{not json", "not valid JSON"), (b"\xff\xfe{}", "not UTF-8 text")]
)
def test_upload_of_a_broken_file_shows_a_message(session: Session, content: bytes, message: str) -> None:
    cycles = session.cycles
    assert not session.actions.load_file("broken.json", content)
    text = session.export.message.content
    assert "could not load **broken.json**" in text and message in text
    assert session.error is None and session.cycles == cycles  # nothing changed


def test_preset_change_redraws_and_redesigns(session: Session) -> None:
    _change(session, "preset", "paper-pid")
    assert session.results.params.r == pytest.approx(0.19994)
    assert session.rig.r == pytest.approx(0.19994)
    assert "(paper-pid)" in session.panel.plant_md.content
    _change(session, "preset", "paper")
    assert session.results.params.r == pytest.approx(0.215)


def test_a_fitted_plant_is_offered_in_the_preset_dropdown_and_comes_back(session: Session) -> None:
    from rip_dash.design import design_all
    from rip_dash.plant.params import PRESETS
    from rip_dash.ui.panel.actions import MAX_OWN_PLANTS

    paper, dropdown = session.setup.params, session.panel.preset
    fitted = dataclasses.replace(paper, Rm=paper.Rm * 1.3, Beq=paper.Beq * 2.0)
    assert session.actions.use_plant("rig-bench", fitted, 4096) and session.wait_idle(10)
    options = tuple(dropdown.options)  # the built-in presets, then the session's own plants
    assert dropdown.value == "rig-bench" and options[: len(PRESETS)] == PRESETS and options[-1] == "rig-bench"
    assert session.panel.preset_name == "rig-bench" and "(rig-bench)" in session.panel.plant_md.content
    assert session.results.params == fitted
    _change(session, "preset", "paper")  # a built-in preset: its plant, the fitted one still offered
    assert session.results.params == paper and "rig-bench" in dropdown.options
    _change(session, "preset", "rig-bench")  # chosen again: the fitted plant, every design on it
    assert session.results.params == fitted and session.setup.counts == 4096
    fresh = design_all(fitted, session.results.designs.spec)
    assert np.array_equal(session.results.designs.lqr.K, fresh.lqr.K)
    for k in range(MAX_OWN_PLANTS):  # the oldest own plant goes first
        session.actions.use_plant(f"rig-{k}", dataclasses.replace(fitted, Beq=fitted.Beq * (k + 2)), 4096)
    assert session.wait_idle(10)
    assert tuple(dropdown.options) == (*PRESETS, *(f"rig-{k}" for k in range(MAX_OWN_PLANTS)))
    assert session.error is None


def _pendulum_quaternion(alpha: float) -> list[float]:
    return [math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0]


def test_playback_is_one_clip_and_the_still_rig_returns(session: Session) -> None:
    player, rig = session.player, session.rig
    start = time.monotonic()
    player.seek(0.0, play=True)
    assert eventually(lambda: player.state.clip is not None and player.playback_time > 0.2)
    speed = float(session.playback.speed.value)
    assert player.playback_time < 0.2 + (time.monotonic() - start) * speed + 0.1
    assert rig.player is not None  # the browser plays the clip by itself
    assert eventually(lambda: not rig.arm.visible)  # the still rig hides once it has loaded
    assert eventually(lambda: session.playback.time_slider.value > 0.1)  # it follows (SCRUB_PERIOD)
    # Pause puts the still rig back where the clip was
    assert session.dispatch(ActionId.PAUSE)
    assert player.state.mode is Mode.PAUSED
    t, run = player.playback_time, player.run
    k = round(t / run.spec.dt)
    assert player.state.clip is None and rig.player is None and rig.arm.visible
    assert np.allclose(rig.pendulum.wxyz, _pendulum_quaternion(run.x[k, 1]))
    assert session.playback.buttons.options[0] == "Play"
    # scrubbing moves the still rig
    player.seek(0.0, play=False)
    assert eventually(lambda: np.allclose(rig.pendulum.wxyz, _pendulum_quaternion(run.x[0, 1]), atol=2e-3))
    assert session.dispatch(ActionId.PAUSE)  # Play again
    assert session.playback.buttons.options[0] == "Pause"
    assert eventually(lambda: player.state.mode is Mode.PLAYING)


def test_animation_resumes_after_a_bad_value(session: Session) -> None:
    _change(session, "R", -1.0)
    assert session.error is not None
    clips = session.player.clips
    session.dispatch(ActionId.RESTART)
    assert eventually(lambda: session.player.clips > clips and session.player.playback_time > 0.2)
    _change(session, "R", 1.0)


def test_finished_run_replays_after_a_change_and_loop_repeats(session: Session) -> None:
    player = session.player
    end = float(player.run.t[-1])
    player.seek(end - 0.2, play=True)
    # plays to the end once, then the still rig holds the last pose
    assert eventually(lambda: player.state.mode is Mode.ENDED and player.playback_time == pytest.approx(end))
    clips = player.clips
    _change(session, "q22", 3.0)
    # REPLAY_AFTER after the change, the new run starts over
    # the clip is counted as it is sent and the state that holds it follows: wait for both
    assert eventually(lambda: player.clips > clips and player.state.clip is not None)
    clip = player.state.clip
    assert clip.t0 == 0.0 and player.run is session.history.shown["lqr"]
    session.playback.loop.value = True
    player.seek(end - 0.2, play=True)
    assert eventually(
        lambda: player.state.clip is not None and player.state.clip.t0 == pytest.approx(end - 0.2)
    )
    # LOOP_HOLD at the end, then again from the start
    assert eventually(lambda: player.state.clip is not None and player.state.clip.t0 == 0.0)


def test_replay_waits_for_the_changes_to_pause(session: Session) -> None:
    player = session.player
    end = float(player.run.t[-1])
    player.seek(end - 0.2, play=True)
    assert eventually(lambda: player.state.mode is Mode.ENDED)
    clips = player.clips
    last = time.perf_counter()
    for i in range(8):  # a burst: a change every 0.2 s (< REPLAY_AFTER)
        session.apply_values({"q22": 1.0 + 0.5 * (i + 1)})
        last = time.perf_counter()
        deadline = last + 0.2
        while time.perf_counter() < deadline:  # no scene update while the changes come
            assert player.clips == clips
            time.sleep(0.01)
    last_change = session.worker.last_request  # the clock the player reads (perf_counter)
    assert last_change <= last
    # the clip is counted as it is sent, and the state that holds it is committed just after
    # (Player.handle): wait for both, or the old state may be read in between
    assert eventually(lambda: player.clips > clips and player.state.clip is not None)
    # the new run replays once the changes have paused for REPLAY_AFTER
    clip = player.state.clip
    assert clip.started - last_change >= REPLAY_AFTER
    assert player.run is session.history.shown["lqr"] and clip.t0 == 0.0


def test_still_rig_is_resent_only_when_it_moves(session: Session) -> None:
    player = session.player
    end = float(player.run.t[-1])
    player.seek(end, play=False)
    assert eventually(lambda: not player.state.still_dirty)
    poses = player.still_poses
    _change(session, "q22", 1.2)  # the run's end pose (balanced) moves by far less than a pixel
    assert eventually(lambda: not player.state.still_stale, timeout=10.0)
    assert player.still_poses == poses  # nothing was sent
    player.seek(0.5, play=False)  # scrubbing moves it at once
    assert eventually(lambda: player.still_poses > poses)
    k = round(0.5 / player.run.spec.dt)
    assert np.allclose(session.rig.pendulum.wxyz, _pendulum_quaternion(player.run.x[k, 1]))


def test_player_flushes_only_when_it_has_sent_something(server: viser.ViserServer, designs) -> None:
    """A flush wakes the server's event loop: idle ticks of 30 tabs at 20 Hz must not flush."""
    from rip_dash.sim.simulate import SimSpec, simulate
    from rip_dash.ui.playback.player import PlaybackPanel, Player
    from rip_dash.ui.playback.scene import Rig

    flushes, ticks, ticked = [], [0], threading.Event()

    def idle() -> bool:  # the player asks once a tick
        ticks[0] += 1
        if ticks[0] >= 10:
            ticked.set()
        return True

    panel = PlaybackPanel(server.gui, 3.0, lambda *_: None)
    player = Player(
        Rig(server.scene, 0.2, 0.3), panel, idle=idle, last_change=lambda: -1e9,
        plant=lambda: designs.params, flush=lambda: flushes.append(ticks[0]),
    )  # fmt: skip
    try:
        assert ticked.wait(10)  # ten ticks before any run: nothing to show, nothing flushed
        assert flushes == []
        player.follow({"lqr": simulate(designs, SimSpec(duration=3.0))})
        assert eventually(lambda: player.clips == 1)  # the first run plays at once
        assert eventually(lambda: len(flushes) >= 1)
    finally:
        player.stop()
        server.gui.reset()


# --- real websocket clients ------------------------------------------------------------------


class _Client:
    """A minimal viser protocol client on its own event-loop thread.

    It decodes what the server sends with the protocol helpers of
    ``benchmarks/bench_load.py`` (one implementation of viser's wire format) to learn
    each widget's uuid from its label and the latest value of each widget; its calls are
    synchronous, for tests that drive a session step by step.
    """

    def __init__(self, url: str) -> None:
        self.url = url.replace("http", "ws")
        self.loop = asyncio.new_event_loop()
        self.ws: Any = None
        self.uuids: dict[str, str] = {}  # label -> uuid of the first widget with that label
        self.values: dict[str, Any] = {}  # uuid -> latest value sent
        self._lock = threading.Lock()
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
        await self.ws.send(encode(CAMERA))

    async def _drain(self) -> None:
        try:
            async for raw in self.ws:
                if isinstance(raw, bytes):
                    self._read(raw)
        except websockets.ConnectionClosed:
            pass

    def _read(self, raw: bytes) -> None:
        messages, _, _ = decode_frame(raw)
        with self._lock:
            for m in messages:
                uuid = m.get("uuid")
                if m["type"] == "GuiUpdateMessage" and "value" in m.get("updates", {}):
                    self.values[uuid] = m["updates"]["value"]
                elif m["type"].startswith("Gui") and uuid and (m.get("props") or {}).get("label"):
                    self.uuids.setdefault(m["props"]["label"], uuid)
                    if "value" in m:
                        self.values[uuid] = m["value"]

    def uuid(self, label: str) -> str:
        assert eventually(lambda: label in self.uuids), f"no widget labelled {label!r}"
        return self.uuids[label]

    def value(self, label: str) -> Any:
        with self._lock:
            return self.values.get(self.uuid(label))

    def send(self, label: str, value: Any) -> None:
        """What a browser sends when the widget labelled ``label`` changes (or is clicked)."""
        self._run(self.ws.send(gui_update(self.uuid(label), value=value)))

    def close(self) -> None:
        self._run(self.ws.close())
        self.loop.call_soon_threadsafe(self.loop.stop)


def _wait_for(pred, timeout: float = 10.0) -> None:
    assert eventually(pred, timeout), "condition not reached"


@pytest.fixture()
def tab(shared_app: DashApp, session: Session) -> Iterator[_Client]:
    """A websocket client of the shared session (its changes are a user's)."""
    client = _Client(shared_app.url)
    client.uuid("q22 (α)")
    yield client
    client.close()


def test_typed_scientific_notation_is_understood(tab: _Client, session: Session) -> None:
    k_before = session.results.designs.lqr.K.copy()
    tab.send("q22 (α)", "1e-3")
    _wait_for(lambda: session.results.designs.spec.q[1] == 0.001)
    assert not np.allclose(session.results.designs.lqr.K, k_before)
    assert session.panel.log_sliders["q22"].value == pytest.approx(-3.0)
    assert session.panel.values()["q22"] == 0.001
    # once the typing pauses, the box shows what was understood, in canonical form
    _wait_for(lambda: tab.value("q22 (α)") == "0.001", timeout=NORMALISE_AFTER + 10)
    tab.send("q22 (α)", "2.5E1")
    _wait_for(lambda: session.results.designs.spec.q[1] == 25.0)
    _wait_for(lambda: tab.value("q22 (α)") == "25", timeout=NORMALISE_AFTER + 10)


def test_bad_text_shows_a_message_and_keeps_the_last_good_value(tab: _Client, session: Session) -> None:
    tab.send("q22 (α)", "4")
    _wait_for(lambda: session.results.designs.spec.q[1] == 4.0)
    good = session.results
    tab.send("q22 (α)", "abc")
    _wait_for(lambda: session.error is not None)
    assert "q22: 'abc' is not a number" in session.view.status_md.content
    assert "last good" in session.view.status_md.content
    assert session.panel.values()["q22"] == 4.0 and session.results is good
    assert session.panel.inputs["q22"].value == "abc"  # the text stays, to be mended
    tab.send("R (input) [1/V²]", "0")
    tab.send("q22 (α)", "5")  # q22 mended, but R = 0 is not allowed
    _wait_for(lambda: session.error is not None and "R must be > 0" in session.error)
    tab.send("R (input) [1/V²]", "1")
    _wait_for(lambda: session.error is None and session.results.designs.spec.q[1] == 5.0)


def test_half_typed_text_is_left_alone(tab: _Client, session: Session) -> None:
    tab.send("q22 (α)", "0.")  # on its way to 0.005; already a value (0), and used as one
    # the value is taken, then the recompute asked for: wait for its results, not for idle
    _wait_for(lambda: session.panel.values()["q22"] == 0.0 and session.results.designs.spec.q[1] == 0.0)
    # waiting out the rewrite delay (plus slack) is the point: "0." must not become "0"
    time.sleep(NORMALISE_AFTER + 0.5)
    assert session.panel.inputs["q22"].value == "0."
    tab.send("q22 (α)", "0.005")
    _wait_for(lambda: session.results.designs.spec.q[1] == 0.005)


def test_half_typed_bad_text_is_reported_only_when_the_typing_stops(tab: _Client, session: Session) -> None:
    sent = time.monotonic()
    tab.send("q22 (α)", "1e")  # on its way to 1e-2
    _wait_for(lambda: session.panel.inputs["q22"].value == "1e")
    _wait_for(lambda: session.error is not None, timeout=NORMALISE_AFTER + 10)
    assert time.monotonic() - sent >= NORMALISE_AFTER  # not while a keystroke may follow
    assert "q22: '1e' is not a number" in session.view.status_md.content
    assert session.panel.values()["q22"] == 1.0  # the last good value
    tab.send("q22 (α)", "1e-2")
    _wait_for(lambda: session.error is None and session.results.designs.spec.q[1] == 0.01)
    _wait_for(lambda: tab.value("q22 (α)") == "0.01", timeout=NORMALISE_AFTER + 10)


def test_log_slider_drives_its_text_box(tab: _Client, session: Session) -> None:
    tab.send("   log₁₀ q22", 2.0)
    _wait_for(lambda: session.results.designs.spec.q[1] == 100.0)
    assert session.panel.inputs["q22"].value == "100"
    _wait_for(lambda: tab.value("q22 (α)") == "100")


def test_the_oldest_weight_problem_is_the_one_reported(tab: _Client, session: Session) -> None:
    tab.send("R (input) [1/V²]", "abc")  # R sits below q22 in the page, but goes bad first
    _wait_for(lambda: session.panel.problem() is not None)
    tab.send("q22 (α)", "xyz")
    _wait_for(lambda: session.panel.inputs["q22"].value == "xyz" and session.wait_idle(10))
    assert session.panel.problem() == "R: 'abc' is not a number (e.g. 0.001 or 1e-3)"
    tab.send("R (input) [1/V²]", "1")  # mended: now q22's is the one
    _wait_for(lambda: session.panel.problem() == "q22: 'xyz' is not a number (e.g. 0.001 or 1e-3)")
    tab.send("q22 (α)", "1")
    _wait_for(lambda: session.panel.problem() is None and session.error is None)


def test_weight_box_on_its_own(server: viser.ViserServer) -> None:
    """A WeightBox on a bare server, driven by a websocket client: its value, problem and callbacks."""
    changes: list[bool] = []
    rejected: list[str] = []
    box = WeightBox(
        server.gui, ct.CONTROL_BY_NAME["q22"], 4.0, on_change=changes.append, on_reject=rejected.append
    )
    client = _Client(f"http://127.0.0.1:{server.get_port()}")
    try:
        assert (box.text.value, box.slider.value) == ("4", round(math.log10(4.0), 2))  # step 0.05
        assert box.slider.precision == 2  # not log10(4)'s 0.60206: the box beside it would cut it off
        client.send("q22 (α)", "1E-2")
        _wait_for(lambda: box.value == 0.01)
        assert box.slider.value == pytest.approx(-2.0) and box.problem is None
        _wait_for(lambda: client.value("q22 (α)") == "0.01", timeout=NORMALISE_AFTER + 10)
        assert changes == [True]
        client.send("q22 (α)", "-1")  # settled bad text: a problem at once, the value stays
        _wait_for(lambda: len(changes) == 2)  # called once the problem is set
        assert box.problem == "q22 must be >= 0, got -1" and box.value == 0.01 and changes == [True, True]
        client.send("q22 (α)", "1e")  # half-typed: the old problem goes at once, a new one only later
        _wait_for(lambda: len(changes) == 3)  # the problem went: that is a change
        assert box.problem is None and box.value == 0.01 and box.text.value == "1e"
        _wait_for(lambda: len(changes) == 4, timeout=NORMALISE_AFTER + 10)  # the typing stopped there
        assert box.problem == "q22: '1e' is not a number (e.g. 0.001 or 1e-3)"
        client.send("   log₁₀ q22", 1e308)  # no browser sends this: put back, said in one line
        _wait_for(lambda: bool(rejected))
        assert rejected == ["q22 (α): slider position 1e+308 is not a finite number in [-3, 3]; kept 0.01"]
        assert box.slider.value == pytest.approx(-2.0) and box.value == 0.01
        box.set(0.0)  # from Python: no callback, the problem is gone, 0 sits at the far left
        assert (box.text.value, box.slider.value, box.problem) == ("0", -3.0, None)
        box.set_range(-1.0, 1.0)  # ... wherever that now is
        assert (box.slider.min, box.slider.max, box.slider.value) == (-1.0, 1.0, -1.0)
        box.set(0.001)
        box.set_range(-1.0, 1.0, 0.1)  # a range that misses the value's position is widened to cover it
        assert (box.slider.min, box.slider.max, box.slider.value, box.slider.step) == (-3.0, 1.0, -3.0, 0.1)
        assert box.text.value == "0.001" and changes == [True] * 4  # no callback for Python's changes
        box.disabled = True
        assert box.disabled and box.slider.disabled
        box.disabled = False
        box.close()  # the tab has gone: accepted text is used but no longer rewritten
        client.send("q22 (α)", "2e-1")
        _wait_for(lambda: box.value == 0.2)
        time.sleep(NORMALISE_AFTER + 0.5)  # waiting out the rewrite delay (plus slack) is the point
        assert box.text.value == "2e-1"
    finally:
        client.close()
        box.close()
        server.gui.reset()


def test_pause_button_dispatches_by_id_whatever_it_reads(tab: _Client, session: Session) -> None:
    player = session.player
    player.seek(0.0, play=True)
    tab.send("playback", "Pause")
    _wait_for(lambda: player.state.mode is Mode.PAUSED)
    assert session.playback.buttons.options[0] == "Play"
    tab.send("playback", "Play")  # the same button, relabelled
    _wait_for(lambda: player.state.mode in (Mode.CUED, Mode.PLAYING))
    assert session.playback.buttons.options[0] == "Pause"
    tab.send("playback", "no such button")  # ignored, the server keeps serving
    tab.send("playback", "Restart")
    _wait_for(lambda: player.state.clip is not None and player.state.clip.t0 == 0.0)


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
        a.send("q22 (α)", "40")
        _wait_for(lambda: sa.results is not None and sa.results.designs.spec.q[1] == 40.0)
        sb.wait_idle(10)
        assert np.allclose(sb.results.designs.lqr.K, k_b)  # the other tab is untouched
        assert sb.values()["q22"] == 1.0 and b.value("q22 (α)") == "1"
        a.close()
        _wait_for(lambda: len(app.sessions) == 1)
        assert sa.stopped
        b.close()
    finally:
        app.stop()


def test_shared_mode_every_tab_follows_one_session(shared_app: DashApp, session: Session) -> None:
    a, b = _Client(shared_app.url), _Client(shared_app.url)
    try:
        assert not shared_app.sessions  # no per-tab sessions
        a.send("q22 (α)", "25")
        _wait_for(lambda: session.results.designs.spec.q[1] == 25.0)
        _wait_for(lambda: b.value("q22 (α)") == "25")  # the other tab shows the change
    finally:
        a.close()
        b.close()


def test_bad_value_over_the_socket_keeps_the_server_serving() -> None:
    app = DashApp(port=0).start()
    try:
        a = _Client(app.url)
        _wait_for(lambda: len(app.sessions) == 1)
        s = next(iter(app.sessions.values()))
        s.wait_idle(10)
        a.send("catch: enter |α| < [°]", 29.0)
        a.send("catch: exit |α| > [°]", 10.0)
        _wait_for(lambda: s.error is not None and "catch angles" in s.error)
        a.send("catch: exit |α| > [°]", 40.0)
        _wait_for(lambda: s.error is None)
        b = _Client(app.url)  # still accepting new tabs
        _wait_for(lambda: len(app.sessions) == 2)
        a.close()
        b.close()
    finally:
        app.stop()


def test_set_range_changes_a_slider_but_always_covers_its_value(session: Session) -> None:
    slider = session.panel.inputs["Ki"]
    lo, hi = slider.min, slider.max
    try:
        session.panel.set_range("Ki", 100.0, 200.0)  # the value (80) lies below: the range widens
        assert (slider.min, slider.max) == (80.0, 200.0)
        session.panel.set_range("q22", -1.0, 1.0)  # a weight: its log10 slider
        assert (session.panel.log_sliders["q22"].min, session.panel.log_sliders["q22"].max) == (-1.0, 1.0)
        with pytest.raises(KeyError):
            session.panel.set_range("no such control", 0.0, 1.0)
    finally:
        session.panel.set_range("Ki", lo, hi)
        session.panel.set_range("q22", -3.0, 3.0)


def test_pid_figures_follow_the_pid_and_only_the_pid(session: Session) -> None:
    """The locus, Bode and margins are redrawn when the PID changes, and left as sent when only
    the LQR does (the design cache hands back the same PID object for the same inputs)."""
    from rip_dash.ui.results.plots import bode_data

    view = session.view.views["Poles & analysis"]
    _change(session, "q22", 7.0)
    assert session.wait_idle(10) and session.results.designs.spec.q[1] == 7.0
    bode = view.bode_mag.data
    _change(session, "q22", 9.0)  # LQR only
    assert view.bode_mag.data is bode
    _change(session, "zc", 0.9)  # the outer-loop zero: a new Bode plot
    d = session.results.designs
    assert d.pid.zc == 0.9
    assert eventually(lambda: view.bode_mag.data is not bode)
    expected = bode_data(d)[0]
    shown = view.bode_mag.data
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(shown, expected, strict=True))
