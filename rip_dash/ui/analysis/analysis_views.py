"""The dashboard's analysis tabs: Robustness, Region of attraction and Q landscape.

:class:`AnalysisViews` builds the three tabs of the results panel
(:meth:`~rip_dash.ui.results.results_view.ResultsView.add_tab`), each its own view
(:mod:`rip_dash.ui.analysis.robustness_view`, :mod:`rip_dash.ui.analysis.roa_view`,
:mod:`rip_dash.ui.analysis.qmap_view`), and owns the session's one sweep thread
(:class:`~rip_dash.ui.analysis.sweep_job.SweepJob`): one sweep at a time per session, a new Run
(in any of the three) or a change of the inputs (:meth:`AnalysisViews.inputs_changed`)
cancels the one in flight, and :meth:`AnalysisViews.stop` ends the thread.

Nothing plotly is sent before a view's first Run: the plot handles (and with the first
of them viser's ~4.8 MB ``plotly.min.js``, and the click bridge of
:mod:`rip_dash.ui.analysis.plot_clicks`) are made on the sweep thread when that run starts, so a
tab that never runs an analysis costs a few widgets and no plotly.
"""

from __future__ import annotations

import threading
from typing import Any, TypeVar

import viser

from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.analysis.analysis_view import AnalysisView
from rip_dash.ui.analysis.plot_clicks import bridge_html
from rip_dash.ui.analysis.qmap_view import QMapView
from rip_dash.ui.analysis.roa_view import RoaView
from rip_dash.ui.analysis.robustness_view import RobustnessView
from rip_dash.ui.analysis.sweep_job import SweepJob
from rip_dash.ui.analysis.sweep_widgets import SessionLink, sweep_spec
from rip_dash.ui.results.results_view import ResultsView
from rip_dash.ui.web.layout import tab_icon

__all__ = ["TABS", "AnalysisViews"]

V = TypeVar("V", bound=AnalysisView[Any, Any])

#: Tab labels of the three views, in order.
TABS = ("Robustness", "Region of attraction", "Q landscape")


class AnalysisViews:
    """The three analysis tabs of one session and their sweep thread.

    Parameters
    ----------
    gui : viser.GuiApi
    results_view : ResultsView
        Whose panel gets the tabs; each view's ``show(results)`` follows every result.
    link : SessionLink
        What the views use of the session.
    sweep_options : dict, optional
        Options of :func:`rip_dash.sweeps.engine.iter_sweep` for the job (tests, benchmarks).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        results_view: ResultsView,
        link: SessionLink,
        sweep_options: dict[str, Any] | None = None,
    ) -> None:
        self.gui = gui
        self._link = link
        self.job = SweepJob("rip-dash-analysis", sweep_options)
        self._bridge: Any = None
        self._bridge_lock = threading.Lock()
        args = (results_view, link)
        self.robustness = self._add(*args, TABS[0], viser.Icon.SHIELD_CHECK, RobustnessView)
        self.roa = self._add(*args, TABS[1], viser.Icon.TARGET, RoaView)
        self.qmap = self._add(*args, TABS[2], viser.Icon.GRID_DOTS, QMapView)

    def _add(self, results_view: ResultsView, link: SessionLink, label: str, icon: Any, cls: type[V]) -> V:
        """A tab of the results panel and its view, made inside it."""
        tab = results_view.add_tab(label, tab_icon(icon))
        with tab:
            view = cls(self.gui, tab, self.job, link, self._ensure_bridge)
        results_view.add_view(label, view)
        return view

    def _ensure_bridge(self) -> None:
        """Put the click bridge into the page, once (with the first plot).

        It goes to the left panel's root, which is always mounted (an inactive tab's
        content is not, and its inline handler would not run until the tab is opened).
        """
        with self._bridge_lock:
            if self._bridge is None:
                self._bridge = self.gui.add_html(bridge_html())  # on the job thread: the root container

    def report_sizes(self) -> dict[str, Any]:
        """The sweep sizes the Robustness and Region of attraction tabs hold, for the HTML report.

        Checked as those tabs' Run buttons check them, so the report's sweeps are the ones
        the tabs would run; the keys are :class:`rip_dash.report.build.SweepOptions`'s.

        Raises
        ------
        RobustnessError, RoaError, SweepTooLarge
            A size beyond the dashboard's limits, or a grid that does not parse.
        """
        results = self._link.results()
        spec = sweep_spec(results) if results is not None else SimSpec()
        mc = self.robustness.inputs()
        self.robustness.check(mc, spec)
        grids = self.roa.inputs()
        self.roa.check(grids, spec)
        alpha, alpha_dot = grids["alpha"], grids["alpha_dot"]
        return {
            "samples": mc["samples"],
            "tolerance": mc["tolerance"],
            "seed": mc["seed"],
            "alpha_deg": alpha,
            "alpha_dot_deg": alpha_dot,
        }

    def inputs_changed(self) -> None:
        """A change of the dashboard's inputs: cancel the sweep in flight."""
        self.job.cancel()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until no sweep runs or waits (tests)."""
        return self.job.wait_idle(timeout)

    def stop(self) -> None:
        """End the sweep thread and the click boxes' timers."""
        self.job.stop()
        for view in (self.robustness, self.roa, self.qmap):
            view.close()
