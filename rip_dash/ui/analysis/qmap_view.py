"""The Q landscape view: one metric of the LQR over a log grid of two weights; a click sets them.

The landscape is :func:`rip_dash.sweeps.qmap.q_landscape`'s (a :class:`~rip_dash.sweeps.qmap.QMapRecipe`
of the plant, design inputs and scenario on screen, streamed on the session's sweep job,
reduced by :meth:`~rip_dash.sweeps.qmap.QMapRecipe.reduce`); the figure is
:func:`rip_dash.figures.analysis.qmap_figure`, with the current weights marked. A click on
a cell (or typing ``'q11 = 6, q22 = 1'`` or ``'6, 1'`` in the "Q weights" box) sets the two
weights' boxes and sliders to it, and the dashboard re-designs and re-simulates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from rip_dash.design import DesignSpec
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import Outcomes
from rip_dash.sweeps.qmap import METRICS, WEIGHTS, QMap, QMapError, QMapRecipe
from rip_dash.sweeps.roa import GridSpec, RoaError, parse_grid
from rip_dash.ui.analysis.analysis_view import AnalysisView, OnPlots, check_dashboard
from rip_dash.ui.analysis.plot_clicks import click_meta, parse_pair
from rip_dash.ui.analysis.sweep_job import SweepJob
from rip_dash.ui.analysis.sweep_widgets import ClickBox, SessionLink, SweepPanel, sweep_spec
from rip_dash.ui.results.state import Results

__all__ = ["DEFAULT_GRID", "MAX_POINTS", "METRIC_CHOICES", "WEIGHTS_LABEL", "QMapView", "weight_of"]

DEFAULT_GRID = "0.1:100:7"
MAX_POINTS = 25  # per axis
WEIGHTS_LABEL = "Q weights"
#: The metric dropdown: shown label -> rip_dash.sweeps.qmap metric.
METRIC_CHOICES: dict[str, str] = dict(
    zip(("alpha settling time", "peak |V|", "ROA area", "robust success rate"), METRICS, strict=True)
)


def weight_of(design: DesignSpec, name: str) -> float:
    """The value of weight ``name`` (``'q11'`` .. ``'q44'``, ``'R'``) in ``design``."""
    return float(design.R) if name == "R" else float(design.q[int(name[1]) - 1])


class QMapView(AnalysisView[QMapRecipe, tuple[QMap, Any]]):
    """Widgets and behaviour of the Q landscape tab (build inside the tab)."""

    def __init__(
        self, gui: viser.GuiApi, tab: Any, job: SweepJob, link: SessionLink, on_plots: OnPlots
    ) -> None:
        super().__init__(gui, tab, job, link, on_plots)
        gui.add_markdown(
            "The LQR redesigned at every cell of a log grid of two weights (the others as set), "
            "measured by the metric chosen. Empty cells: no design, or the run fails."
        )
        self.wx = gui.add_dropdown("weight x", WEIGHTS, initial_value="q11")
        self.wy = gui.add_dropdown("weight y", WEIGHTS, initial_value="q22")
        self.x = gui.add_text("x grid", DEFAULT_GRID, hint="LO:HI:N, log-spaced, LO > 0")
        self.y = gui.add_text("y grid", DEFAULT_GRID, hint="LO:HI:N, log-spaced, LO > 0")
        labels = tuple(METRIC_CHOICES)
        self.metric = gui.add_dropdown("metric", labels, initial_value=labels[0])
        self.panel = SweepPanel(gui, "Map the landscape", self.run, link.flush)
        self.weights = ClickBox(
            gui,
            WEIGHTS_LABEL,
            "Click a cell, or type 'x, y': the two weights are set to it.",
            self.act,
            self.panel.say,
        )
        self.plot: Any = None
        self.result: QMap | None = None  #: the landscape shown
        self._key: Any = None
        self._figure: Any = None

    # ------------------------------------------------------------------ run
    def inputs(self) -> dict[str, Any]:
        """The widgets' values, as the Run button reads them."""
        return {
            "weights": (str(self.wx.value), str(self.wy.value)),
            "x": str(self.x.value),
            "y": str(self.y.value),
            "metric": METRIC_CHOICES.get(str(self.metric.value), str(self.metric.value)),
        }

    def check(self, inputs: dict[str, Any], spec: SimSpec) -> None:
        """The grids parse (log-spaced), hold :data:`MAX_POINTS` a side, and their runs and
        designs the dashboard's time."""
        gx, gy = self.grids(inputs["x"], inputs["y"])
        cells = float(gx.n) * float(gy.n)
        per_cell = {"roa_area": 121, "success_rate": 100}.get(inputs["metric"], 1)  # QMapRecipe's defaults
        check_dashboard(cells * per_cell, spec, MAX_POINTS**2 * 121)

    def build(self, results: Results, inputs: dict[str, Any]) -> QMapRecipe:
        return self.recipe(results, **inputs)

    @staticmethod
    def grids(x: str, y: str) -> tuple[GridSpec, GridSpec]:
        """The two grids, parsed, log-spaced and held to the dashboard's :data:`MAX_POINTS` a side.

        Raises
        ------
        QMapError
            A grid that does not parse, starts at 0 or below, or has too many points.
        """
        grids: list[GridSpec] = []
        for text, what in ((x, "x"), (y, "y")):
            try:
                g = parse_grid(text)
                g.log()
            except RoaError as exc:
                raise QMapError(f"{what} grid: {exc}") from None
            if g.n > MAX_POINTS:
                raise QMapError(f"{what} grid: at most {MAX_POINTS} points in the dashboard, got {g.n:,}")
            grids.append(g)
        return grids[0], grids[1]

    @staticmethod
    def recipe(results: Results, weights: tuple[str, str], x: str, y: str, metric: str) -> QMapRecipe:
        """The :class:`~rip_dash.sweeps.qmap.QMapRecipe` of the results on screen (designs every cell)."""
        gx, gy = QMapView.grids(x, y)
        recipe = QMapRecipe(
            results.params,
            results.designs.spec,
            sweep_spec(results),
            weights,
            tuple(gx.log().tolist()),
            tuple(gy.log().tolist()),
            metric,
        )
        if len(recipe) == 0:
            raise QMapError("no cell of this grid gives an LQR design: change the grids")
        return recipe

    def make_plots(self) -> None:
        import plotly.graph_objects as go  # only now: a tab that never maps never loads plotly

        self.plot = self.gui.add_plotly(go.Figure(), aspect=0.8, visible=False)

    def finish(self, recipe: QMapRecipe, outcomes: Outcomes) -> tuple[QMap, Any]:
        qmap = QMap(
            recipe.weights, recipe.metric, np.asarray(recipe.x), np.asarray(recipe.y), recipe.reduce(outcomes)
        )
        key = (recipe.params, recipe.design, recipe.spec)
        return qmap, key

    def _figure_of(self, qmap: QMap, design: DesignSpec) -> Any:
        from rip_dash.figures.analysis import qmap_figure

        current = (weight_of(design, qmap.weights[0]), weight_of(design, qmap.weights[1]))
        fig = qmap_figure(qmap, current=current)
        fig.update_layout(meta=click_meta(WEIGHTS_LABEL, "xy"))
        return fig

    def present(self, done: tuple[QMap, Any]) -> None:
        qmap, key = done
        fig = self._figure_of(qmap, key[1])
        self.panel.progress.visible = False
        finite = np.isfinite(qmap.values)
        best = ""
        if finite.any():
            v = np.where(finite, qmap.values, np.nan)
            k = np.nanargmin(v) if qmap.metric in ("settling_time", "peak_voltage") else np.nanargmax(v)
            i, j = np.unravel_index(k, v.shape)
            best = f" Best: {qmap.weights[0]} = {qmap.x[i]:.3g}, {qmap.weights[1]} = {qmap.y[j]:.3g}."
        self.panel.say(
            f"✔ {finite.sum()} of {finite.size} cells measured.{best} Click a cell to set the weights."
        )
        with self._lock:  # last: a click sees the landscape once its message is out
            self.result, self._key, self._figure = qmap, key, fig
            self.plot.figure = fig
            self.plot.visible = True

    # ------------------------------------------------------------------ results and clicks
    def show(self, results: Results) -> None:
        """A new result (the worker's thread): move the marker; say when the landscape is stale."""
        with self._lock:
            qmap, fig = self.result, self._figure
            if qmap is None or fig is None:
                return
            d = results.designs.spec
            at = (weight_of(d, qmap.weights[0]), weight_of(d, qmap.weights[1]))
            marker = next((t for t in fig.data if t.name == "current weights"), None)
            if marker is not None and (tuple(marker.x), tuple(marker.y)) != ((at[0],), (at[1],)):
                marker.x, marker.y = (at[0],), (at[1],)
                self.plot.figure = fig
            key = self._key
        others = (results.params, _without(results.designs.spec, qmap.weights), sweep_spec(results))
        if key is not None and others != (key[0], _without(key[1], qmap.weights), key[2]):
            self.panel.say("The inputs changed since this landscape: press the button to map it again.")

    def act(self, text: str) -> str:
        """Set the two weights of the landscape shown (or of the dropdowns) to ``'x, y'``."""
        names = self.result.weights if self.result is not None else (str(self.wx.value), str(self.wy.value))
        x, y = parse_pair(text, "weights")
        for name, v in zip(names, (x, y), strict=True):
            if not v > 0:
                raise QMapError(f"{name} must be > 0 on the landscape's log axes, got {v:g}")
        self.link.apply_values({names[0]: x, names[1]: y})
        self.panel.say(f"▶ {names[0]} = {x:.6g}, {names[1]} = {y:.6g}: the LQR is redesigned.")
        return f"{names[0]} = {x:.6g}, {names[1]} = {y:.6g}"

    def close(self) -> None:
        self.weights.close()


def _without(design: DesignSpec, names: tuple[str, str]) -> DesignSpec:
    """``design`` with the two weights of a landscape set to 1 (what the landscape does not fix)."""
    q, R = list(design.q), design.R
    for n in names:
        if n == "R":
            R = 1.0
        else:
            q[int(n[1]) - 1] = 1.0
    return design.replace(q=tuple(q), R=R)
