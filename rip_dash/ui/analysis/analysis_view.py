"""What the three analysis views share: the Run button's flow, from the widgets to the figures.

:class:`AnalysisView` holds the flow every view runs, each view supplying only what
differs (its inputs, its limits, its recipe, its plots, its reduction and its figures):

1. :meth:`~AnalysisView.inputs` reads the widgets (viser's callback thread);
2. :meth:`~AnalysisView.check` holds them to the dashboard's limits, with the scenario
   on screen: a refusal is a message in the page, and nothing is submitted, so the sweep
   in flight and the figures shown are kept;
3. on the session's :class:`~rip_dash.ui.analysis.sweep_job.SweepJob` thread,
   :meth:`~AnalysisView.build` makes the recipe of the results on screen (checked again:
   the inputs may have changed meanwhile), the plots are made once
   (:meth:`~AnalysisView.make_plots`, after ``on_plots``: the click bridge), the panel's
   progress follows the chunks, and :meth:`~AnalysisView.finish` reduces the outcomes and
   makes the figures;
4. :meth:`~AnalysisView.present` shows them.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import viser

from rip_dash.errors import RipDashError
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import Outcomes, Recipe
from rip_dash.sweeps.limits import check_sweep
from rip_dash.ui.analysis.sweep_job import SweepJob
from rip_dash.ui.analysis.sweep_widgets import SessionLink, SweepPanel, sweep_spec
from rip_dash.ui.results.state import Results

__all__ = ["DASHBOARD_MAX_SECONDS", "AnalysisView", "OnPlots", "check_dashboard"]

#: Called once, on the job thread, before a view makes its first plot (the click bridge).
OnPlots = Callable[[], None]

#: The most estimated work [s] one Run button starts (rip_dash.sweeps.limits's estimate).
DASHBOARD_MAX_SECONDS = 120.0

R = TypeVar("R", bound=Recipe)  # the view's recipe
D = TypeVar("D")  # what its finish gives its present


def check_dashboard(runs: float, spec: SimSpec, max_runs: float) -> None:
    """Refuse a sweep of ``runs`` runs of ``spec`` beyond the dashboard's limits.

    Raises
    ------
    SweepTooLarge
        More than ``max_runs`` runs, or more than :data:`DASHBOARD_MAX_SECONDS` of
        estimated work (one line with the estimate).
    """
    check_sweep(
        runs,
        spec.duration,
        spec.dt,
        max_runs=max_runs,
        max_seconds=DASHBOARD_MAX_SECONDS,
        where="in the dashboard",
    )


class AnalysisView(ABC, Generic[R, D]):
    """An analysis tab's widgets and its Run flow (module docstring); build inside the tab.

    Parameters
    ----------
    gui : viser.GuiApi
    tab : viser tab handle
        The tab the view's plots go into.
    job : SweepJob
        The session's sweep thread.
    link : SessionLink
        What the view uses of its session.
    on_plots : OnPlots
        Called once before the view's first plot is made.
    """

    panel: SweepPanel

    def __init__(
        self, gui: viser.GuiApi, tab: Any, job: SweepJob, link: SessionLink, on_plots: OnPlots
    ) -> None:
        self.gui, self.tab, self.job, self.link = gui, tab, job, link
        self._on_plots = on_plots
        self._plots_made = False
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ what each view supplies
    @abstractmethod
    def inputs(self) -> dict[str, Any]:
        """The widgets' values, as the Run button reads them."""

    @abstractmethod
    def check(self, inputs: dict[str, Any], spec: SimSpec) -> None:
        """Hold ``inputs`` to the dashboard's limits for the scenario ``spec``; raise a
        :class:`~rip_dash.errors.RipDashError` with the one-line reason."""

    @abstractmethod
    def build(self, results: Results, inputs: dict[str, Any]) -> R:
        """The recipe of ``inputs`` on ``results`` (the job thread)."""

    @abstractmethod
    def make_plots(self) -> None:
        """Make the view's plot handles, hidden (the job thread, inside the tab, once)."""

    @abstractmethod
    def finish(self, recipe: R, outcomes: Outcomes) -> D:
        """The reduction and the figures (the job thread)."""

    @abstractmethod
    def present(self, done: D) -> None:
        """Show what :meth:`finish` made."""

    # ------------------------------------------------------------------ the shared flow
    def run(self) -> None:
        """The Run button: check the inputs, then run their sweep on the job thread."""
        inputs = self.inputs()
        results = self.link.results()
        try:
            self.check(inputs, sweep_spec(results) if results is not None else SimSpec())
        except RipDashError as exc:  # nothing submitted: the sweep in flight and the figures stay
            self.panel.error(str(exc))
            return
        task = self.panel.task(lambda: self._build(inputs), self.finish, self._started, self.present)
        self.job.submit(task)

    def _build(self, inputs: dict[str, Any]) -> R:
        results = self.link.current()
        self.check(inputs, sweep_spec(results))  # the inputs on screen may have changed since the click
        return self.build(results, inputs)

    def _started(self, recipe: R) -> None:
        if not self._plots_made:
            self._on_plots()
            with self.tab:
                self.make_plots()
            self._plots_made = True
        self.panel.started(len(recipe))
