"""The dashboard's analysis tabs (Robustness, Region of attraction, Q landscape) on a real server.

Sessions run on a real viser server with the real engine. The views' results are compared
with the engine called directly on the same inputs (:func:`rip_dash.sweeps.roa.region_of_attraction`,
:func:`rip_dash.sweeps.robustness.robustness`, :func:`rip_dash.sweeps.qmap.q_landscape`,
:func:`rip_dash.sweeps.engine.simulate_run`), never with typed-in numbers. Clicks are written into
the click boxes over a real websocket (what the page's click bridge does,
:mod:`rip_dash.ui.analysis.plot_clicks`); the browser test of the bridge itself is in
``tests/test_browser_analysis.py``.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import viser

from benchmarks.bench_load import ViserClient, gui_update
from rip_dash.sweeps.engine import simulate_run
from rip_dash.sweeps.qmap import q_landscape
from rip_dash.sweeps.roa import GridSpec, region_of_attraction
from rip_dash.sweeps.robustness import robustness
from rip_dash.ui import DashApp
from rip_dash.ui.analysis.plot_clicks import ClickTextError, parse_pair, parse_sample
from rip_dash.ui.analysis.qmap_view import WEIGHTS_LABEL
from rip_dash.ui.analysis.roa_view import START_LABEL
from rip_dash.ui.analysis.robustness_view import SAMPLE_LABEL
from rip_dash.ui.analysis.sweep_widgets import SETTLE
from rip_dash.ui.session import Session


def _small_roa(session: Session) -> None:
    session.analyses.roa.alpha.value = "-40:40:9"
    session.analyses.roa.alpha_dot.value = "-400:400:7"


def _run(view: Any, session: Session) -> None:
    view.run()
    assert session.analyses.wait_idle(120)


# --- the same numbers as the engine ------------------------------------------------------


def test_roa_view_maps_equal_the_engine(session: Session) -> None:
    _small_roa(session)
    _run(session.analyses.roa, session)
    res = session.results
    shown = session.analyses.roa.result
    assert shown is not None and len(shown.maps) == 3
    for m in shown.maps:
        want = region_of_attraction(
            res.designs, m.controller, GridSpec(-40, 40, 9), GridSpec(-400, 400, 7), spec=res.sim
        )
        assert np.array_equal(m.success, want.success), m.controller
        assert m.area == want.area
    # the figure sent to the page carries the maps and the scenario's initial state
    fig = session.analyses.roa.plot.figure
    heat = [t for t in fig.data if t.type == "heatmap"]
    assert [np.asarray(h.z).tolist() for h in heat] == [m.success.T.astype(int).tolist() for m in shown.maps]
    marks = [t for t in fig.data if t.name == "initial state"]
    assert tuple(marks[0].x) == (pytest.approx(math.degrees(res.sim.x0[1])),)
    assert fig.layout.meta["rip_dash_click"] == {"label": START_LABEL, "kind": "xy"}
    assert "✔" in session.analyses.roa.panel.message.content


def test_robustness_view_equals_the_engine(session: Session) -> None:
    view = session.analyses.robustness
    view.samples.value = 60
    view.tolerance.value = 30.0
    view.controllers["pid"].value = False
    _run(view, session)
    res = session.results
    want = robustness(res.designs, res.sim, ("fsf", "lqr"), samples=60, tolerance=30.0, seed=0)
    assert json.dumps(view.result.summary, sort_keys=True) == json.dumps(want, sort_keys=True)
    bar = view.plots["success"].figure.data[0]
    assert list(bar.y) == [want["fsf"]["success_rate"], want["lqr"]["success_rate"]]
    assert 0 < want["fsf"]["successes"] < 60  # the FSF fails on some plants 30 % off: a real check


def test_qmap_view_equals_the_engine(session: Session) -> None:
    view = session.analyses.qmap
    view.x.value = "0.1:100:3"
    view.y.value = "0.5:50:3"
    _run(view, session)
    res = session.results
    want = q_landscape(
        res.params, GridSpec(0.1, 100, 3), GridSpec(0.5, 50, 3), design=res.designs.spec, spec=res.sim
    )
    assert np.array_equal(view.result.values, want.values, equal_nan=True)
    assert np.array_equal(np.asarray(view.plot.figure.data[0].z), want.values.T, equal_nan=True)
    assert view.plot.figure.layout.xaxis.type == "log"


# --- cancelling ------------------------------------------------------------------------


def _progress_passes(view: Any, value: float, timeout: float = 60.0) -> bool:
    """Wait until ``view``'s progress bar is past ``value`` [%] (False after ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while view.panel.progress.value <= value and time.monotonic() < deadline:
        time.sleep(0.01)
    return view.panel.progress.value > value


def _start_big_monte_carlo(session: Session) -> None:
    view = session.analyses.robustness
    view.samples.value = 20_000  # 60,000 runs: half a minute, far longer than the test waits
    view.run()
    assert _progress_passes(view, 0.0), "no progress within 60 s"


def test_a_change_of_the_inputs_cancels_the_sweep_in_flight(session: Session) -> None:
    _start_big_monte_carlo(session)
    progress = session.analyses.robustness.panel.progress
    at_change = progress.value  # [%]; one chunk of UI_CHUNK = 128 runs is 0.2 % of 60,000
    session.apply_values({"q22": 2.0})  # cancels the sweep at once (AnalysisViews.inputs_changed)
    assert session.analyses.wait_idle(10)
    # stopped at the next chunk boundary: the progress moved on by the chunk or two in flight at most
    assert progress.value <= at_change + 1.0, (at_change, progress.value)
    assert session.analyses.job.cancelled == 1 and session.analyses.job.completed == 0
    assert session.analyses.robustness.result is None  # nothing stale shown
    assert "cancelled" in session.analyses.robustness.panel.message.content
    assert (
        session.wait_idle(30) and session.results.designs.spec.q[1] == 2.0
    )  # the change itself went through


def test_a_new_run_cancels_the_sweep_in_flight_and_runs(session: Session) -> None:
    _start_big_monte_carlo(session)
    _small_roa(session)
    _run(session.analyses.roa, session)
    assert session.analyses.job.cancelled == 1 and session.analyses.job.completed == 1
    assert session.analyses.robustness.result is None and session.analyses.roa.result is not None


def test_the_recompute_stays_responsive_during_a_sweep(session: Session) -> None:
    """Ordering, not timing: a recompute asked for while a sweep runs publishes its results while
    that sweep is still in flight (neither finished nor cancelled), and the sweep runs on after."""
    _start_big_monte_carlo(session)
    view, job = session.analyses.robustness, session.analyses.job
    cycles, before = session.cycles, session.results
    session.worker.request()  # a recompute of the same inputs: it does not cancel the sweep
    assert session.wait_idle(60)
    at_results = view.panel.progress.value  # where the sweep stood once the results were out
    assert session.cycles == cycles + 1 and session.results is not before  # the new results are out
    assert job.busy and job.completed == 0 and job.cancelled == 0  # ... and the sweep still runs
    assert 0 < at_results < 100
    assert _progress_passes(view, at_results), "the sweep stalled after the recompute"
    assert job.completed == 0 and view.result is None  # 60,000 runs: still far from done
    job.cancel()
    assert session.analyses.wait_idle(10)


def test_stop_ends_the_sweep_thread(server: viser.ViserServer) -> None:
    s = Session(server.gui, server.scene)
    try:
        assert s.wait_idle(30)
        assert not s.analyses.job.alive  # no thread before the first Run
        _start_big_monte_carlo(s)
        assert s.analyses.job.alive
        s.stop()
        assert not s.analyses.job.alive
        assert s.analyses.robustness.result is None
    finally:
        s.stop()
        server.gui.reset()


def test_bad_grid_text_gives_a_message(session: Session) -> None:
    session.analyses.roa.alpha.value = "40:-40:21"
    _run(session.analyses.roa, session)
    msg = session.analyses.roa.panel.message.content
    assert msg.startswith("✖") and "α0 grid" in msg and "LO < HI" in msg
    session.analyses.qmap.x.value = "0:100:5"  # a log grid from 0
    _run(session.analyses.qmap, session)
    assert "x grid" in session.analyses.qmap.panel.message.content
    assert "LO > 0" in session.analyses.qmap.panel.message.content


# --- clicks: the click boxes written over the websocket ----------------------------------


@dataclass
class _Client(ViserClient):
    """A headless tab that also counts the kinds of message it receives."""

    kinds: dict[str, int] = field(default_factory=dict)

    def _handle(self, m: dict[str, Any], server_ts: float, now: float) -> None:
        kind = str(m.get("type"))
        self.kinds[kind] = self.kinds.get(kind, 0) + 1
        super()._handle(m, server_ts, now)


def _go(coro: Any) -> None:
    asyncio.run(asyncio.wait_for(coro, 180))


async def _tab(app: DashApp) -> tuple[_Client, Session]:
    before = set(app.sessions)
    c = await _Client(app.url).connect()
    assert await c.ready(60)
    new = [s for k, s in list(app.sessions.items()) if k not in before]
    assert len(new) == 1
    assert new[0].wait_idle(30)
    return c, new[0]


async def _until(pred: Any, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return bool(pred())


def test_no_plotly_before_a_run_then_a_click_on_a_cell_runs_that_start(app: DashApp) -> None:
    async def go() -> None:
        c, s = await _tab(app)
        await asyncio.sleep(0.5)
        assert (
            "GuiPlotlyMessage" not in c.kinds and "RunJavascriptMessage" not in c.kinds
        )  # nothing plotly yet
        _small_roa(s)
        s.analyses.roa.run()
        assert await _until(lambda: s.analyses.roa.result is not None, 120)
        assert await _until(lambda: c.kinds.get("GuiPlotlyMessage", 0) >= 1)
        assert c.kinds.get("RunJavascriptMessage", 0) == 1  # plotly.min.js, once
        m = s.analyses.roa.result.maps[1]
        a, ad = float(m.alpha_deg[2]), float(m.alpha_dot_deg[5])  # a cell's centre, as plotly reports it
        await c.send(gui_update(await c.uuid(START_LABEL), value=f"{a!r}, {ad!r}"))
        assert await _until(lambda: s.results.sim.x0 == (0.0, math.radians(a), 0.0, math.radians(ad)))
        assert s.values()["alpha0"] == a and s.values()["alphadot0"] == math.radians(ad)
        # the marker follows the new initial state
        assert await _until(
            lambda: next(t for t in s.analyses.roa.plot.figure.data if t.name == "initial state").x == (a,)
        )
        # the box takes its normal form after the pause
        assert await _until(lambda: s.analyses.roa.start.handle.value == f"{a:g}°, {ad:g}°/s", SETTLE + 10)
        await c.close()

    _go(go())


def test_a_click_on_a_q_cell_sets_the_weights(app: DashApp) -> None:
    async def go() -> None:
        c, s = await _tab(app)
        s.analyses.qmap.x.value = "0.1:100:3"
        s.analyses.qmap.y.value = "0.1:10:3"
        s.analyses.qmap.run()
        assert await _until(lambda: s.analyses.qmap.result is not None, 120)
        x, y = float(s.analyses.qmap.result.x[2]), float(s.analyses.qmap.result.y[1])
        await c.send(gui_update(await c.uuid(WEIGHTS_LABEL), value=f"{x!r}, {y!r}"))
        assert await _until(lambda: s.results.designs.spec.q[:2] == (x, y))
        assert s.values()["q11"] == x and s.values()["q22"] == y
        assert s.panel.inputs["q11"].value == "100"  # the weight's own box shows it
        await c.close()

    _go(go())


def test_a_click_on_a_sample_plays_that_run(app: DashApp) -> None:
    async def go() -> None:
        c, s = await _tab(app)
        view = s.analyses.robustness
        view.samples.value = 40
        view.tolerance.value = 40.0
        view.run()
        assert await _until(lambda: view.result is not None, 120) and s.analyses.wait_idle(30)
        failed = np.flatnonzero(~view.result.outcomes.success[0::3])  # the FSF's failures
        assert failed.size, "40 % off the model, some FSF samples fail"
        sample = int(failed[0])
        await c.send(gui_update(await c.uuid(SAMPLE_LABEL), value=f"fsf #{sample}"))
        want = simulate_run(view.result.mc.run(3 * sample))
        assert await _until(lambda: s.player.run is not None and np.array_equal(s.player.run.x, want.x))
        assert s.playback.animate.value == "FSF"
        # the message is written after the run reaches the player: wait for it too
        assert await _until(lambda: f"FSF sample #{sample} (not caught)" in view.panel.message.content)
        drawn = view.result.mc.run(3 * sample).params  # the rig is drawn to the sample's lengths
        assert (s.rig.r, s.rig.L) == (drawn.r, drawn.L) != (s.plant.r, s.plant.L)
        assert s.player.run_plant == drawn
        s.apply_values({"q22": 2.0})  # the next change shows the session's plant again
        assert await _until(lambda: s.player.run_plant == s.plant and s.player.run is not None)
        assert (s.rig.r, s.rig.L) == (s.plant.r, s.plant.L)
        await c.close()

    _go(go())


@pytest.mark.parametrize(
    ("label", "text", "message"),
    [
        (START_LABEL, "ten, -100", "is not a number"),
        (START_LABEL, "10", "expected two numbers"),
        (START_LABEL, "500, 0", "within ±180°"),
        (WEIGHTS_LABEL, "-1, 2", "must be > 0"),
        (SAMPLE_LABEL, "lqr #3", "run the Monte Carlo first"),
        (START_LABEL, "1, " + "z" * 1_000_000, "is not a number"),  # a megabyte: cut, not echoed
    ],
)
def test_bad_text_in_a_click_box_gives_a_message_in_the_page(
    app: DashApp, label: str, text: str, message: str
):
    async def go() -> None:
        c, s = await _tab(app)
        x0 = s.results.sim.x0
        await c.send(gui_update(await c.uuid(label), value=text))
        assert await _until(
            lambda: any(message in t and t.startswith("✖") for t in c.markdown.values()), SETTLE + 10
        ), list(c.markdown.values())[-5:]
        assert s.results.sim.x0 == x0 and s.error is None  # nothing changed, no crash
        assert all(len(t) < 500 for t in c.markdown.values() if t.startswith("✖"))
        await c.close()

    _go(go())


@pytest.mark.parametrize(
    ("label", "value", "message"),
    [
        ("samples", 0, "samples must be a whole number >= 1"),
        ("samples", 10**9, "at most 20,000 samples"),
        ("tolerance [%]", -5.0, "tolerance must be a percentage"),
        ("tolerance [%]", float("inf"), "tolerance must be a percentage"),
        ("seed", 2**40, "seed must be below 2**32"),
        ("seed", -1, "seed must be a whole number >= 0"),
    ],
)
def test_bad_monte_carlo_inputs_from_the_page_give_a_message(
    app: DashApp, label: str, value: float, message: str
) -> None:
    async def go() -> None:
        c, s = await _tab(app)
        view = s.analyses.robustness
        handle = {"samples": view.samples, "tolerance [%]": view.tolerance, "seed": view.seed}[label]
        await c.send(gui_update(await c.uuid(label), value=value))
        assert await _until(lambda: handle.value == value, 10)
        s.analyses.robustness.run()
        assert s.analyses.wait_idle(30)
        text = s.analyses.robustness.panel.message.content
        assert text.startswith("✖") and message in text, text
        assert s.analyses.robustness.result is None
        await c.close()

    _go(go())


def test_sweeps_too_large_from_the_page_give_a_message_and_keep_the_state(app: DashApp) -> None:
    async def go() -> None:
        c, s = await _tab(app)
        roa, qmap, job = s.analyses.roa, s.analyses.qmap, s.analyses.job
        _small_roa(s)
        roa.run()
        assert await _until(lambda: roa.result is not None, 120) and s.analyses.wait_idle(30)
        shown, figure, done = roa.result, roa.plot.figure, job.completed
        await c.send(gui_update(await c.uuid("α0 grid [°]"), value="-40:40:100000"))
        assert await _until(lambda: roa.alpha.value == "-40:40:100000", 10)
        roa.run()
        assert await _until(lambda: any("at most 101 points" in t for t in c.markdown.values()), 10)
        assert not job.busy and job.completed == done  # nothing was started
        assert roa.result is shown and roa.plot.figure == figure  # the maps shown stay
        assert roa.alpha.value == "-40:40:100000"  # and what was typed
        # a refused Run does not cancel the sweep in flight (of another tab)
        _small_roa(s)
        cancelled = job.cancelled
        roa.run()
        await c.send(gui_update(await c.uuid("x grid"), value="0.1:100:100000"))
        assert await _until(lambda: qmap.x.value == "0.1:100:100000", 10)
        qmap.run()
        assert (
            qmap.panel.message.content.startswith("✖") and "at most 25 points" in qmap.panel.message.content
        )
        assert s.analyses.wait_idle(120) and job.cancelled == cancelled and job.completed == done + 1
        assert roa.result is not shown and qmap.result is None
        # the runs' estimate: the whole dashboard sweep is held to its limit of work
        view = s.analyses.robustness
        await c.send(gui_update(await c.uuid("samples"), value=20_000))
        assert await _until(lambda: view.samples.value == 20_000, 10)
        with pytest.MonkeyPatch.context() as mp:  # a machine 100 times slower than this one
            mp.setattr("rip_dash.sweeps.limits.RUN_SECONDS", 0.042)
            view.run()
        text = view.panel.message.content
        assert text.startswith("✖") and "60,000 runs ≈ " in text and "of work in the dashboard" in text, text
        assert not job.busy and view.result is None
        await c.close()

    _go(go())


def test_parsers() -> None:
    assert parse_pair("10°, -100°/s", "start", (("°",), ("°/s",))) == (10.0, -100.0)
    assert parse_pair("q11 = 6, q22=1", "w") == (6.0, 1.0)
    assert parse_sample("FSF #12", ("fsf", "lqr"), 20) == ("fsf", 12)
    for bad in ("fsf #20", "pid #1", "fsf", "#3"):
        with pytest.raises(ClickTextError):
            parse_sample(bad, ("fsf", "lqr"), 20)
    for bad in ("nan, 1", "1, inf", "1, 2, 3"):
        with pytest.raises(ClickTextError):
            parse_pair(bad, "w")
