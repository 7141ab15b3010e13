"""One dashboard session: the composition of its parts.

A :class:`Session` is built on a GUI and a scene API: a browser tab's own
``client.gui`` / ``client.scene`` (each tab is independent), or the server's
``server.gui`` / ``server.scene`` when every tab follows one shared session.

Parts (each one job, each with its own tests)
---------------------------------------------
* :class:`~rip_dash.ui.panel.panel.ControlPanel`: the input widgets and their values;
* :class:`~rip_dash.ui.web.worker.Worker`: the latest-wins recompute thread;
* :class:`~rip_dash.ui.results.history.RunHistory`: good, shown and previous runs;
* :class:`~rip_dash.ui.results.results_view.ResultsView`: status, gains, plots, analysis;
* :class:`~rip_dash.ui.playback.player.Player`: the rig's playback (state machine in
  :mod:`rip_dash.ui.playback.playback`) on its own thread;
* :class:`~rip_dash.ui.panel.actions.Actions`: preset, scenario, tap, reset and the
  playback buttons, dispatched by id (:mod:`rip_dash.ui.panel.dispatch`), and its
  :class:`~rip_dash.ui.panel.files.Files`: downloads, the HTML report, uploads (the
  Export tab, :class:`~rip_dash.ui.panel.files.ExportPanel`);
* :class:`~rip_dash.ui.rig.rig_view.RigView`: the Rig tab (a recording against the model,
  its fit on a thread of its own, the fitted plant used or exported);
* :class:`~rip_dash.ui.analysis.analysis_views.AnalysisViews`: the Robustness, Region of
  attraction and Q landscape tabs, their sweeps on one cancellable thread.

Threads: viser runs widget callbacks on its thread pool; they only record what
changed and ask the worker for a recompute, or feed an event to the player.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import viser

from rip_dash.errors import RipDashError
from rip_dash.params import PlantParams, load_preset
from rip_dash.ui.analysis.analysis_views import AnalysisViews
from rip_dash.ui.analysis.sweep_widgets import SessionLink
from rip_dash.ui.panel.actions import Actions, Setup
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.panel.dispatch import ActionId
from rip_dash.ui.panel.files import ExportPanel
from rip_dash.ui.panel.panel import ControlPanel
from rip_dash.ui.panel.values import default_values, specs_from_values
from rip_dash.ui.playback.player import PlaybackPanel, Player
from rip_dash.ui.playback.scene import Rig
from rip_dash.ui.results import state
from rip_dash.ui.results.history import RunHistory
from rip_dash.ui.results.results_view import ResultsView
from rip_dash.ui.results.state import Results
from rip_dash.ui.rig.rig_view import RigView
from rip_dash.ui.web.layout import tab_icon
from rip_dash.ui.web.worker import Worker

__all__ = ["POSE_QUIET", "Session"]

POSE_QUIET = 0.07
"""Results wait until no scene message was sent for this long [s]. The browser applies messages
in its render loop while scene updates are queued and at once otherwise: letting the last
scene message drain first gets the gains and plots on screen sooner."""

_TITLE = "### Rotary inverted pendulum\nTune FSF, LQR and PID live; every change re-simulates."


class Session:
    """Widgets, scene, worker and playback of one dashboard session.

    Parameters
    ----------
    gui : viser.GuiApi
        ``client.gui`` for a private session, ``server.gui`` for a shared one.
    scene : viser.SceneApi
        The matching scene API.
    preset : str
        Initial plant preset.
    flush : callable
        Sends buffered messages now (``client.flush`` or ``server.flush``).
    atomic : callable
        Context manager grouping messages (``client.atomic`` or ``server.atomic``).
    compute : callable, optional
        ``compute(params, design, sim, tap=...) -> Results``: the engine;
        :func:`rip_dash.ui.results.state.compute` when None (tests may inject another).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        *,
        preset: str = "paper",
        flush: Callable[[], None] = lambda: None,
        atomic: Callable[[], AbstractContextManager[Any]] = nullcontext,
        compute: Callable[..., Results] | None = None,
    ) -> None:
        self.gui, self.scene = gui, scene
        self._flush = flush
        self._compute = compute if compute is not None else state.compute  # looked up now: patchable
        self.setup = Setup(preset, load_preset(preset))
        self.results: Results | None = None  #: the latest good results
        self.error: str | None = None  #: the message shown for bad input, if any
        self.history = RunHistory()
        self._details_shown: Results | None = None  # the results the detail views show
        defaults = default_values(self.setup.params)
        duration = float(defaults["duration"])

        gui.main_panel.dock_left()
        gui.main_panel.set_width(390)
        gui.add_markdown(_TITLE)
        status = gui.add_markdown("computing…")
        with gui.add_folder("Playback"):
            self.playback = PlaybackPanel(gui, duration, self.dispatch)
        self.tabs = gui.add_tab_group()  #: the left panel's tabs (Design ... Export)
        self.panel = ControlPanel(
            gui,
            self.tabs,
            defaults,
            preset=preset,
            params=self.setup.params,
            on_change=self._on_change,
            on_reset=lambda: self.dispatch(ActionId.RESET),
        )
        with self.tabs.add_tab("Export", tab_icon(viser.Icon.DOWNLOAD)):
            self.export = ExportPanel(gui, self.dispatch)
        self.view = ResultsView(gui, status, duration)
        with self.view.add_tab("Rig", viser.Icon.WAVE_SINE):  # a recording of the rig and its fit
            self.rig_view = RigView(
                gui,
                self.view.cache,
                plant=lambda: (self.plant, self.values()["model"]),
                rig=lambda: (self.setup.preset, self.setup.counts),
                use=lambda label, params: self.actions.use_plant(label, params, self.setup.counts),
                flush=flush,
            )
        self.view.add_view("Rig", self.rig_view)
        self.rig = Rig(scene, self.setup.params.r, self.setup.params.L)

        self.worker = Worker(self._cycle, on_error=lambda _: self._show_error(_INTERNAL))
        self.player = Player(
            self.rig,
            self.playback,
            idle=lambda: self.worker.idle,
            last_change=lambda: self.worker.last_request,
            plant=lambda: self.plant,
            atomic=atomic,
            flush=flush,
        )
        link = SessionLink(lambda: self.results, self.wait_idle, self.apply_values, self.player, flush)
        self.analyses = AnalysisViews(gui, self.view, link)  #: Robustness, ROA, Q landscape tabs
        self.actions = Actions(
            self.setup,
            self.panel,
            self.player,
            self.rig,
            self.export,
            request=self.request,
            wait_idle=self.wait_idle,
            results=lambda: self.results,
            show_error=self._show_error,
            report_sweeps=self.analyses.report_sizes,  # the report's sweeps are the tabs' own
            flush=flush,
        )
        self.request()

    # ------------------------------------------------------------------ public seams
    @property
    def plant(self) -> PlantParams:
        """The plant of the shown results (the rig's r and L), or the preset's before any."""
        return self.results.params if self.results is not None else self.setup.params

    def values(self) -> dict[str, Any]:
        """The current inputs (displayed units)."""
        return self.panel.values()

    def apply_values(self, values: dict[str, Any]) -> None:
        """Set inputs from Python (as a reset or a loaded file does), then recompute."""
        self.panel.apply(values)
        self.request()

    def dispatch(self, action: str, event: Any = None) -> bool:
        """Run an action by its id (:class:`~rip_dash.ui.panel.dispatch.ActionId`)."""
        return self.actions.dispatch(action, event)

    def request(self) -> None:
        """Ask for a recompute with the latest values (coalesced); a sweep in flight is cancelled."""
        self.worker.request()
        self.analyses.inputs_changed()

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until no recompute is pending or running (for tests and export)."""
        return self.worker.wait_idle(timeout)

    @property
    def cycles(self) -> int:
        """Completed recomputes."""
        return self.worker.cycles

    def stop(self) -> None:
        """End the worker, playback, fit and sweep threads; nothing more is sent."""
        self.analyses.stop()
        self.view.close()
        self.rig_view.stop()
        self.export.close()
        self.panel.close()
        self.worker.stop()
        self.player.stop()

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self.worker.stopped

    # ------------------------------------------------------------------ wiring
    def _on_change(self, name: str, by_user: bool) -> None:
        if name == "scenario" and by_user:
            self.dispatch(ActionId.SCENARIO)
        elif name == "preset":
            self.dispatch(ActionId.PRESET)
        else:
            self.request()

    def _show_error(self, message: str) -> None:
        self.error = message
        self.view.show_error(message)
        self._flush()
        self._show_details()  # a burst that ends in an error still leaves the details current

    def _show_details(self) -> None:
        """Bring the detail views (Table 1, poles & analysis) up to the latest good results.

        Skipped while a newer change waits: during a drag only the urgent views (status,
        gains, responses) follow each change, and the details follow the last one. That
        halves the messages a change sends and the page's work to apply them (the typing
        stalls of benchmarks/bench_latency.py were the page's main thread being busy).
        """
        results = self.results
        if results is None or results is self._details_shown or self.worker.pending:
            return
        self.view.show_details(results)
        self._details_shown = results
        self._flush()

    def _cycle(self) -> None:
        problem = self.panel.problem()
        if problem is not None:  # text in a weight box that is not a value
            self._show_error(problem)
            return
        values = self.panel.values()
        setup = self.setup
        try:
            params, design, sim = specs_from_values(values, setup.params)
            results = self._compute(params, design, sim, tap=setup.tap)
        except RipDashError as exc:
            self._show_error(str(exc))
            return
        self.error = None
        wait = POSE_QUIET - (time.perf_counter() - self.player.last_scene_message)
        if wait > 0:
            time.sleep(wait)
        self._publish(results, values, setup.tap)

    def _publish(self, results: Results, values: dict[str, Any], tap: tuple[float, float] | None) -> None:
        kept = self.history.record(results.runs, time.monotonic())
        self.results = results
        notes = [f"Showing the last good run for {', '.join(CONTROLLERS[k] for k in kept)}."] if kept else []
        if tap is not None:
            notes.append(f"tap of {tap[1]:g} rad/s at t = {tap[0]:.2f} s")
        visible = {k: r for k, r in self.history.shown.items() if values.get(f"show_{k}", True)}
        previous = {k: r for k, r in self.history.previous.items() if values.get(f"show_{k}", True)}
        self.view.show_main(results, visible, previous, "  \n".join(notes))
        self.player.set_max_time(float(results.sim.duration))
        self._flush()
        self.player.follow(self.history.shown)  # scene messages follow the results, never precede them
        self._show_details()  # slower, less urgent views after the flush, once the changes pause


_INTERNAL = "internal error while recomputing (see the server log)"
