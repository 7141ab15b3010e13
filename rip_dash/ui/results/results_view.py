"""What the page shows of the results: status, gains, response plots, analysis and Table 1.

Every assignment to a widget property is a message to the browser, so every
write goes through one :class:`SentCache`, which sends a value only when it
differs from the one last sent to that handle. The right-hand panel is a list
of views, each a tab with a ``show(results)`` method: a new view is one more
class, one more entry and one more tab in the layout (see :class:`ResultsView`;
the page's layout, with its tabs grouped, is :data:`rip_dash.ui.page.RESULTS_LAYOUT`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import viser

from rip_dash.design import PIDDesign
from rip_dash.sim.simulate import SimResult
from rip_dash.ui.results import plots
from rip_dash.ui.results.state import Results
from rip_dash.ui.results.texts import gains_markdown, poles_markdown, status_markdown, table_markdown
from rip_dash.ui.web.tabs import NestedTabs, TabSpec

__all__ = ["DEFAULT_LAYOUT", "AnalysisView", "ResponsesView", "ResultsView", "SentCache", "TableView", "View"]

_MISSING = object()

#: The results panel's tabs when the caller gives none: one tab per view of this module.
DEFAULT_LAYOUT: tuple[TabSpec, ...] = (TabSpec("Responses"), TabSpec("Poles & analysis"), TabSpec("Table 1"))


class SentCache:
    """Assigns widget properties, sending only what changed.

    Keyed on the handle object itself (its ``id``, with the handle kept alive
    so that the id cannot be reused), through viser's public attributes only.
    After :meth:`close` (the tab has gone) nothing more is sent.
    """

    def __init__(self) -> None:
        self._sent: dict[int, tuple[Any, dict[str, Any]]] = {}
        self._lock = threading.RLock()  # re-entrant: an assignment may call back into put()
        self._closed = False
        self.sent = 0  #: assignments made
        self.skipped = 0  #: assignments saved because the value was already there

    def put(self, handle: Any, attr: str, value: Any) -> bool:
        """Set ``handle.<attr> = value`` unless that value was the last one sent; True if sent."""
        with self._lock:
            if self._closed:
                return False
            entry = self._sent.setdefault(id(handle), (handle, {}))
            old = entry[1].get(attr, _MISSING)
            if old is not _MISSING and _same(old, value):
                self.skipped += 1
                return False
            entry[1][attr] = value
            self.sent += 1
            # under the lock: two threads writing one handle (the status line is written by the
            # worker and by callbacks) must send in the order they recorded, or the page could
            # keep the older value while the cache holds the newer one and skips it from then on
            setattr(handle, attr, value)
        return True

    def close(self) -> None:
        """Send nothing more and drop every reference to the handles."""
        with self._lock:
            self._closed = True
            self._sent.clear()


class View(Protocol):
    """One tab of the results panel."""

    def show(self, results: Results) -> None:
        """Write ``results`` into the view's widgets (through the shared :class:`SentCache`)."""


class ResponsesView:
    """The gains and the time responses (the "Responses" tab)."""

    def __init__(self, gui: viser.GuiApi, cache: SentCache, duration: float) -> None:
        self._cache = cache
        self._signals = plots.RunSignals()  # the runs' resampled signals, kept while they are shown
        self.gains_md = gui.add_markdown("")
        t = plots.time_grid(duration)
        empty = plots.time_series_data(t, {}, {}, "alpha")
        self.plots: dict[str, Any] = {}
        self._stored: tuple[tuple[str, str, tuple[int, ...]], ...] = ()  # the overlays' series drawn
        for key, (title, _) in plots.SIGNALS.items():
            self.plots[key] = gui.add_uplot(
                empty,
                plots.time_series(key),
                title=title,
                axes=plots.time_axes(key),
                scales={"x": {"time": False}},
                aspect=2.2,
                legend={"live": False},
            )
        gui.add_markdown("Dashed, faded: the setting before your last change.")
        #: the estimator's view: true and estimated alpha_dot of the FSF and LQR runs, shown (and
        #: sent) only when an estimator gives an estimate: with 'true' it is the rate itself, and
        #: the classroom's paper preset would pay its 15 kB on every change for nothing
        self.estimate = gui.add_uplot(
            plots.estimate_data(t, {})[0],
            plots.estimate_series(),
            title=plots.ESTIMATE_TITLE,
            axes=({"label": "t [s]"}, {"label": "α̇ [rad/s]", "size": 50}),
            scales={"x": {"time": False}},
            aspect=2.2,
            legend={"live": False},
            visible=False,
        )

    def show_runs(
        self,
        results: Results,
        shown: Mapping[str, SimResult],
        previous: Mapping[str, SimResult],
        overlays: Sequence[Any] = (),
    ) -> None:
        """Gains text and one plot per signal: ``shown`` runs solid, ``previous`` ones dashed, then
        each overlay (``label``, ``color``, ``dash``, ``run``: a stored design's) in its own style."""
        put = self._cache.put
        put(self.gains_md, "content", gains_markdown(results.designs, results.sim.discrete))
        t = self._signals.grid(results.sim.duration, results.sim.dt)
        stored = tuple((o.label, o.color, tuple(o.dash)) for o in overlays)
        extra = [o.run for o in overlays]
        for key, handle in self.plots.items():
            data, y_range = self._signals.series(t, shown, previous, key, extra)
            if stored != self._stored:  # a design stored, renamed or deleted: new legend entries
                put(handle, "series", plots.time_series(key, stored))
            # uPlot cannot auto-range data holding NaN: the range is sent with the data
            put(handle, "scales", {"x": {"time": False}, "y": {"auto": False, "range": y_range}})
            put(handle, "data", data)
        self._stored = stored
        estimated = results.sim.estimator_name != "true"
        if estimated:
            data, y_range = plots.estimate_data(t, shown)
            put(self.estimate, "scales", {"x": {"time": False}, "y": {"auto": False, "range": y_range}})
            put(self.estimate, "data", data)
        put(self.estimate, "visible", estimated)


class AnalysisView:
    """Closed-loop poles, the PID root locus, Bode plots and margins ("Poles & analysis")."""

    def __init__(self, gui: viser.GuiApi, cache: SentCache) -> None:
        self._cache = cache
        self._pid_shown: PIDDesign | None = None  # the PID whose locus, Bode and margins are on screen
        self.poles_md = gui.add_markdown("")
        self.splane = gui.add_uplot(
            (np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
            plots.s_plane_series(),
            title="FSF & LQR closed-loop poles (s-plane)",
            axes=({"label": "Re s [1/s]"}, {"label": "Im s", "size": 50}),
            scales={
                "x": {"time": False, "auto": False, "range": (-40.0, 5.0)},
                "y": {"auto": False, "range": (-40.0, 40.0)},
            },
            aspect=1.3,
        )
        self.locus = gui.add_uplot(
            tuple(np.zeros(2) for _ in range(6)),
            plots.locus_series(),
            title="PID inner loop: root locus (z-plane)",
            axes=({"label": "Re z"}, {"label": "Im z", "size": 50}),
            scales={
                "x": {"time": False, "auto": False, "range": (-1.3, 1.3)},
                "y": {"auto": False, "range": (-1.3, 1.3)},
            },
            aspect=1.0,
        )
        self.margins_md = gui.add_markdown("")
        log_x = {"x": {"time": False, "distr": 3}}
        self.bode_mag = gui.add_uplot(
            tuple(np.ones(2) for _ in range(4)),
            plots.bode_series("mag"),
            title="PID outer loop: Bode magnitude",
            axes=({"label": "ω [rad/s]"}, {"label": "dB", "size": 50}),
            scales=log_x,
            aspect=2.2,
        )
        self.bode_phase = gui.add_uplot(
            tuple(np.ones(2) for _ in range(4)),
            plots.bode_series("phase"),
            title="PID outer loop: Bode phase",
            axes=({"label": "ω [rad/s]"}, {"label": "deg", "size": 50}),
            scales=log_x,
            aspect=2.2,
        )

    def show(self, results: Results) -> None:
        put = self._cache.put
        d = results.designs
        put(self.poles_md, "content", poles_markdown(d))
        data, (lo, hi) = plots.s_plane_data(d)
        lo, hi = plots.nice_range([np.array([lo, hi])], pad=0.0)
        x = {"time": False, "auto": False, "range": (lo, max(0.15 * hi, 1.0))}
        put(self.splane, "scales", {"x": x, "y": {"auto": False, "range": (lo, hi)}})
        put(self.splane, "data", data)
        pid = d.pid
        if pid is self._pid_shown:  # the design cache hands back the same PID for the same inputs
            return
        put(self.locus, "data", plots.locus_data(d))
        mag, phase = plots.bode_data(d)
        put(self.bode_mag, "data", mag)
        put(self.bode_phase, "data", phase)
        margins = (
            f"**Outer loop margins**: GM = {_num(pid.gain_margin_db, 2)} dB "
            f"at ω = {_num(pid.w_phase_cross, 2)} rad/s, "
            f"PM = {_num(pid.phase_margin_deg, 2)}° at ω = {_num(pid.w_gain_cross, 2)} rad/s"
        )
        put(self.margins_md, "content", margins)
        self._pid_shown = pid


class TableView:
    """The paper's Table 1, simulated beside printed ("Table 1")."""

    def __init__(self, gui: viser.GuiApi, cache: SentCache) -> None:
        self._cache = cache
        self.table_md = gui.add_markdown("")

    def show(self, results: Results) -> None:
        self._cache.put(self.table_md, "content", table_markdown(results.tables))


class ResultsView:
    """The status line (built by the caller where it belongs) and the results panel.

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build the right-hand panel.
    status_md : viser.GuiMarkdownHandle
        The status line.
    duration : float
        Initial simulated time [s].
    cache : SentCache, optional
        Shared with other writers of the same page.
    layout : sequence of TabSpec
        The panel's tabs (:class:`~rip_dash.ui.web.tabs.NestedTabs`); it must hold a tab for
        "Responses", "Poles & analysis", "Table 1" and every view added later.

    Attributes
    ----------
    views : dict
        Tab label -> view, in tab order. A view is built inside its tab and
        shown after the urgent part of every result (status, gains, plots)
        has gone out; add one with :meth:`add_view`.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        status_md: Any,
        duration: float,
        cache: SentCache | None = None,
        layout: Sequence[TabSpec] = DEFAULT_LAYOUT,
    ) -> None:
        self.gui = gui
        self.cache = cache if cache is not None else SentCache()
        self.status_md = status_md
        self.panel = gui.add_panel()
        #: the panel's tabs, laid out from ``layout``: view key -> its tab (``tabs["Rig"]``)
        self.tabs = NestedTabs(gui, self.panel, layout)
        self.views: dict[str, View] = {}
        with self.tabs["Responses"]:
            self.responses = ResponsesView(gui, self.cache, duration)
        with self.tabs["Poles & analysis"]:
            self.add_view("Poles & analysis", AnalysisView(gui, self.cache))
        with self.tabs["Table 1"]:
            self.add_view("Table 1", TableView(gui, self.cache))
        self.panel.dock_right()
        self.panel.set_width(540)

    def add_tab(self, label: str, icon: Any = None) -> Any:
        """The tab of the view ``label`` in the layout (a context manager to build its widgets in).

        ``icon`` is ignored: the layout makes every tab at construction, without icons
        (:data:`rip_dash.ui.web.layout.TAB_ICONS`).

        Raises
        ------
        RipDashError
            If the layout has no tab for ``label``.
        """
        return self.tabs[label]

    def add_view(self, label: str, view: View) -> None:
        """Show ``view`` with every result (build it inside ``add_tab(label)``)."""
        self.views[label] = view

    def show_error(self, message: str) -> None:
        """The status line for bad input (the last good results stay on screen)."""
        self.cache.put(self.status_md, "content", status_markdown(message, None))

    def show_main(
        self,
        results: Results,
        shown: Mapping[str, SimResult],
        previous: Mapping[str, SimResult],
        note: str = "",
        overlays: Sequence[Any] = (),
    ) -> None:
        """The urgent part: status line, gains and response plots (with the stored designs' ``overlays``)."""
        self.cache.put(self.status_md, "content", status_markdown(None, results, note))
        self.responses.show_runs(results, shown, previous, overlays)

    def show_details(self, results: Results) -> None:
        """The rest, after the urgent part was flushed: every view in :attr:`views`."""
        for view in self.views.values():
            view.show(results)

    def close(self) -> None:
        """The tab has gone: send nothing more."""
        self.cache.close()


def _same(a: Any, b: Any) -> bool:
    """Equality of widget values, including tuples and dicts of arrays (NaN equal to NaN)."""
    if a is b:  # an unchanged run's series is the same array as last time (plots.RunSignals)
        return True
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b, equal_nan=True))
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


def _num(x: float, digits: int) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "—"
