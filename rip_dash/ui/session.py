"""One dashboard session: the composition of its parts.

A :class:`Session` is built on a GUI and a scene API: a browser tab's own
``client.gui`` / ``client.scene`` (each tab is independent), or the server's
``server.gui`` / ``server.scene`` when every tab follows one shared session.

Parts (each one job, each with its own tests)
---------------------------------------------
* :func:`~rip_dash.ui.page.build_page`: the page's layout (panels, tabs) and the parts
  that live in it, among them
* :class:`~rip_dash.ui.panel.panel.ControlPanel`: the input widgets and their values;
* :class:`~rip_dash.ui.results.pipeline.Pipeline`: the recompute pipeline on its
  latest-wins :class:`~rip_dash.ui.web.worker.Worker` thread, with its
  :class:`~rip_dash.ui.results.history.RunHistory` (good, shown and previous runs);
* :class:`~rip_dash.ui.results.results_view.ResultsView`: status, gains, plots, analysis;
* :class:`~rip_dash.ui.playback.player.Player`: the rig's playback (state machine in
  :mod:`rip_dash.ui.playback.playback`), ticked by the process's one playback clock;
* :class:`~rip_dash.ui.panel.actions.Actions`: preset, scenario, tap, reset and the
  playback buttons, dispatched by id (:mod:`rip_dash.ui.panel.dispatch`), and its
  :class:`~rip_dash.ui.panel.files.Files`: downloads, the HTML report, uploads (the
  Export tab, :class:`~rip_dash.ui.panel.files.ExportPanel`);
* :class:`~rip_dash.ui.rig.rig_view.RigView`: the Rig tab (a recording against the model,
  its fit on a thread of its own, the fitted plant used or exported);
* :class:`~rip_dash.ui.compare.ComparePanel`: stored designs (Store design, the paper's Q1–Q4,
  Recall, Rename, Delete), drawn over the responses and compared in a table;
* :class:`~rip_dash.ui.analysis.analysis_views.AnalysisViews`: the Robustness, Region of
  attraction and Q landscape tabs (under Analysis), their sweeps on one cancellable thread.
* :class:`~rip_dash.ui.lab.lab_panel.LabPanel`: the Lab tab (a guided lab's steps and
  questions; its progress in the class database).
* :class:`~rip_dash.ui.live.live_view.LiveView`: the Live rig tab (a rig over the serial link:
  the 3D rig follows it, send and arm the current design, record into the Rig tab, Stop).

The session itself does no work: it builds the parts, wires them to each other and passes
calls through (its public seams, kept for the app, tests and benchmarks).

Threads: viser runs widget callbacks on its thread pool; they only record what
changed and ask the worker for a recompute, or feed an event to the player.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import viser

from rip_dash.design import DesignSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams, load_preset
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.analysis.analysis_views import AnalysisViews
from rip_dash.ui.analysis.sweep_widgets import SessionLink
from rip_dash.ui.compare import ComparePanel
from rip_dash.ui.lab.lab_panel import LabLink, LabOptions, LabPanel
from rip_dash.ui.live.live_view import LiveLink, LiveView, stop_button
from rip_dash.ui.page import RESULTS_LAYOUT, build_page
from rip_dash.ui.panel.actions import Actions, Setup
from rip_dash.ui.panel.dispatch import ActionId
from rip_dash.ui.panel.values import default_values, specs_from_values
from rip_dash.ui.playback.player import Player
from rip_dash.ui.playback.scene import Rig
from rip_dash.ui.results.history import RunHistory
from rip_dash.ui.results.pipeline import POSE_QUIET, Pipeline
from rip_dash.ui.results.state import Results

__all__ = ["POSE_QUIET", "Session"]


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
    lab : LabOptions, optional
        The Lab tab's lab, store and mode (:mod:`rip_dash.ui.lab.lab_panel`).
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
        lab: LabOptions | None = None,
    ) -> None:
        self.gui, self.scene = gui, scene
        self.setup = Setup(preset, load_preset(preset))
        page = build_page(
            gui,
            defaults=default_values(self.setup.params),
            preset=preset,
            params=self.setup.params,
            dispatch=self.dispatch,
            on_change=self._on_change,
            plant=lambda: (self.plant, self.values()["model"]),
            rig=lambda: (self.setup.preset, self.setup.counts),
            use=lambda label, params: self.actions.use_plant(label, params, self.setup.counts),
            flush=flush,
            lab=lab is not None and lab.start is not None,
        )
        self.playback, self.tabs, self.panel = page.playback, page.tabs, page.panel
        self.export, self.view, self.rig_view = page.export, page.view, page.rig_view
        self.rig = Rig(scene, self.setup.params.r, self.setup.params.L)
        with self.view.add_tab("Responses"):  # stored designs: under the plots they are drawn over
            self.compare = ComparePanel(
                gui,
                self.view.cache,
                current=self._current,
                recall=lambda s: self.actions.load_state(s.preset, s.params, s.design, s.sim),
                request=self.request,
                compute=compute,
                flush=flush,
            )
        #: the recompute pipeline (its worker thread, the run history, the latest results)
        self.pipeline = Pipeline(
            self.panel,
            lambda: (self.setup.params, self.setup.tap),
            self.view,
            lambda: self.player,
            compute=compute,
            flush=flush,
            atomic=atomic,
            comparison=lambda: self.compare,
        )
        self.worker = self.pipeline.worker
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
            show_error=self.pipeline.show_error,
            report_sweeps=self.analyses.report_sizes,  # the report's sweeps are the tabs' own
            flush=flush,
        )
        self.actions.files.stored = self.compare  # the JSON export, the report and a loaded file's list
        lab_link = LabLink(
            self.panel, self.actions.load_state, RESULTS_LAYOUT, flush, lambda: self.setup.params
        )
        self.lab = LabPanel(gui, page.lab_tab, lab_link, lab)  #: the Lab tab
        live_link = LiveLink(
            self._current,
            self.player.hold,
            self.rig.set_pose,
            self.rig_view.load_recording,
            self.rig_view.fit,
            designs_changed=lambda: self.results,
            label=self.rig.set_label,
        )
        stop = stop_button(gui, order=page.status.order + 0.5)  # under the status line: always seen
        live_tab = self.view.add_tab("Live rig")
        with live_tab:
            self.live = LiveView(
                gui, self.view.cache, live_link, stop, atomic=atomic, flush=flush, container=live_tab
            )
        self.request()

    # ------------------------------------------------------------------ public seams
    @property
    def results(self) -> Results | None:
        """The latest good results."""
        return self.pipeline.results

    @property
    def error(self) -> str | None:
        """The message shown for bad input, if any."""
        return self.pipeline.error

    @property
    def history(self) -> RunHistory:
        """Good, shown and previous runs."""
        return self.pipeline.history

    @property
    def plant(self) -> PlantParams:
        """The plant of the shown results (the rig's r and L), or the preset's before any."""
        results = self.results
        return results.params if results is not None else self.setup.params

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
        self.pipeline.request()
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
        self.live.stop()
        self.lab.stop()
        self.analyses.stop()
        self.view.close()
        self.rig_view.stop()
        self.export.close()
        self.panel.close()
        self.pipeline.stop()
        self.player.stop()

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self.worker.stopped

    # ------------------------------------------------------------------ wiring
    def _current(self) -> tuple[str, PlantParams, DesignSpec, SimSpec]:
        """The current inputs to store: (preset, plant, design, scenario); RipDashError if unusable."""
        problem = self.panel.problem()
        if problem is not None:
            raise RipDashError(problem)
        return (self.setup.preset, *specs_from_values(self.values(), self.setup.params))

    def _on_change(self, name: str, by_user: bool) -> None:
        if name == "scenario" and by_user:
            self.dispatch(ActionId.SCENARIO)
        elif name == "preset":
            self.dispatch(ActionId.PRESET)
        else:
            self.request()
