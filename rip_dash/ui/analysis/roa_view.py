"""The Region of attraction view: heat maps of FSF, LQR and PID side by side; a click runs that start.

The maps are :func:`rip_dash.sweeps.roa.region_of_attraction`'s (the same recipes and outcomes,
streamed on the session's sweep job), from ``theta0 = 0`` and the scenario's ``theta_dot0``,
with the scenario's duration, model and loop settings and the stabiliser on from ``t = 0``
(the sweeps' success definition, :mod:`rip_dash.sweeps.engine`). The figure is
:func:`rip_dash.figures.analysis.roa_figure`, with the scenario's ``(alpha0, alpha_dot0)``
marked; a click on a cell (or typing ``'alpha0°, alpha_dot0°/s'`` in the "ROA start"
box) sets the scenario's initial state to it and plays the new run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import viser

from rip_dash.controllers import LABELS
from rip_dash.errors import RipDashError
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.concat import Concat
from rip_dash.sweeps.engine import Outcomes
from rip_dash.sweeps.roa import GridSpec, RegionMap, RegionRecipe, RoaError, parse_grid
from rip_dash.sweeps.robustness import STABILISERS
from rip_dash.ui.analysis.analysis_view import AnalysisView, OnPlots, check_dashboard
from rip_dash.ui.analysis.plot_clicks import click_meta, parse_pair
from rip_dash.ui.analysis.sweep_job import SweepJob
from rip_dash.ui.analysis.sweep_widgets import ClickBox, SessionLink, SweepPanel, sweep_spec
from rip_dash.ui.results.state import Results

__all__ = ["DEFAULT_ALPHA", "DEFAULT_ALPHA_DOT", "MAX_POINTS", "START_LABEL", "RoaView"]

DEFAULT_ALPHA = "-40:40:21"  # [deg]
DEFAULT_ALPHA_DOT = "-400:400:21"  # [deg/s]
MAX_POINTS = 101  # per axis: a 101 x 101 map is 30,603 runs, ~15 s
START_LABEL = "ROA start"
ASPECT = 0.85  # plot height / width (three maps in the panel's width)


@dataclass(frozen=True)
class RoaResult:
    """A finished map: the maps (FSF, LQR, PID) and the inputs they were made from."""

    maps: tuple[RegionMap, ...]
    key: Any


def _key(results: Results) -> Any:
    """What the maps depend on: all but the scenario's theta0, alpha0, alpha_dot0 (the grid's) and
    its swing-up (a map is of the stabiliser alone)."""
    spec = sweep_spec(results)
    x0 = spec.x0
    return (results.params, results.designs.spec, spec.replace(swingup=False, x0=(0.0, 0.0, x0[2], 0.0)))


def _marked(results: Results | None) -> tuple[float, float] | None:
    if results is None:
        return None
    return (math.degrees(results.sim.x0[1]), math.degrees(results.sim.x0[3]))


class RoaView(AnalysisView[Concat, RoaResult]):
    """Widgets and behaviour of the Region of attraction tab (build inside the tab)."""

    def __init__(
        self, gui: viser.GuiApi, tab: Any, job: SweepJob, link: SessionLink, on_plots: OnPlots
    ) -> None:
        super().__init__(gui, tab, job, link, on_plots)
        gui.add_markdown(
            "From which starts does each stabiliser catch the pendulum? θ0 = 0, θ̇0 of the scenario, "
            "stabiliser on from t = 0; success: |α| < 1° and |α̇| < 10°/s at the end."
        )
        self.alpha = gui.add_text("α0 grid [°]", DEFAULT_ALPHA, hint="LO:HI:N, N >= 2 points")
        self.alpha_dot = gui.add_text("α̇0 grid [°/s]", DEFAULT_ALPHA_DOT, hint="LO:HI:N, N >= 2 points")
        self.panel = SweepPanel(gui, "Map the regions", self.run, link.flush)
        self.start = ClickBox(
            gui,
            START_LABEL,
            "Click a cell of a map, or type 'α0°, α̇0°/s': the scenario starts there (θ0 = 0).",
            self.act,
            self.panel.say,
        )
        self.plot: Any = None
        self.result: RoaResult | None = None  #: the maps shown
        self._figure: Any = None

    # ------------------------------------------------------------------ run
    def inputs(self) -> dict[str, Any]:
        """The α0 and α̇0 grids as typed."""
        alpha, alpha_dot = self.texts()
        return {"alpha": alpha, "alpha_dot": alpha_dot}

    def texts(self) -> tuple[str, str]:
        """The α0 and α̇0 grids as typed (``'LO:HI:N'``, [deg] and [deg/s])."""
        return str(self.alpha.value), str(self.alpha_dot.value)

    def check(self, inputs: dict[str, Any], spec: SimSpec) -> None:
        """The grids parse, hold :data:`MAX_POINTS` a side, and their runs the dashboard's time."""
        a, b = self.grids(inputs["alpha"], inputs["alpha_dot"])
        maps = len(STABILISERS)
        check_dashboard(float(a.n) * float(b.n) * maps, spec, MAX_POINTS**2 * maps)

    def build(self, results: Results, inputs: dict[str, Any]) -> Concat:
        return self.recipe(results, inputs["alpha"], inputs["alpha_dot"])

    @staticmethod
    def grids(alpha: str, alpha_dot: str) -> tuple[GridSpec, GridSpec]:
        """The two grids, parsed and held to the dashboard's :data:`MAX_POINTS` a side.

        Raises
        ------
        RoaError
            A grid that does not parse, or has too many points; the message names it.
        """
        grids: list[GridSpec] = []
        for text, what in ((alpha, "α0"), (alpha_dot, "α̇0")):
            try:
                g = parse_grid(text)
            except RoaError as exc:
                raise RoaError(f"{what} grid: {exc}") from None
            if g.n > MAX_POINTS:
                raise RoaError(f"{what} grid: at most {MAX_POINTS} points in the dashboard, got {g.n:,}")
            grids.append(g)
        return grids[0], grids[1]

    @staticmethod
    def recipe(results: Results, alpha: str, alpha_dot: str) -> Concat:
        """The three maps' recipes (FSF, LQR, PID) as one sweep."""
        grids = RoaView.grids(alpha, alpha_dot)
        spec = sweep_spec(results).replace(swingup=False)
        theta_dot = math.degrees(spec.x0[2])
        a, b = (tuple(g.linear().tolist()) for g in grids)
        parts = tuple(
            RegionRecipe(results.designs, spec.replace(controller=c), a, b, theta_dot) for c in STABILISERS
        )
        return Concat(parts, tag=_key(results))

    def make_plots(self) -> None:
        import plotly.graph_objects as go  # only now: a tab that never maps never loads plotly

        self.plot = self.gui.add_plotly(go.Figure(), aspect=ASPECT, visible=False)

    def finish(self, recipe: Concat, outcomes: Outcomes) -> RoaResult:
        maps = tuple(
            RegionMap.from_outcomes(part, out)
            for part, out in zip(recipe.parts, recipe.split(outcomes), strict=True)
        )
        return RoaResult(maps, recipe.tag)

    def present(self, result: RoaResult) -> None:
        from rip_dash.figures.analysis import roa_figure

        fig = roa_figure(result.maps, x0=_marked(self.link.results()))
        # the tab's text says what the maps are: their room goes to the maps
        fig.update_layout(meta=click_meta(START_LABEL, "xy"), title=None, margin={"t": 45, "l": 50, "r": 10})
        self.panel.progress.visible = False
        areas = " · ".join(f"{LABELS[m.controller]} {100 * m.fraction:.0f} %" for m in result.maps)
        self.panel.say(f"✔ caught from {areas} of the grid. Click a cell to start the scenario there.")
        with self._lock:  # last: a click sees the maps once their message is out (it writes its own)
            self.result, self._figure = result, fig
            self.plot.figure = fig
            self.plot.visible = True

    # ------------------------------------------------------------------ results and clicks
    def show(self, results: Results) -> None:
        """A new result (the worker's thread): move the marker; say when the maps are stale."""
        with self._lock:
            fig, result = self._figure, self.result
            if fig is None or result is None:
                return
            a, ad = _marked(results) or (0.0, 0.0)
            changed = False
            for trace in fig.data:
                if trace.name == "initial state" and (tuple(trace.x), tuple(trace.y)) != ((a,), (ad,)):
                    trace.x, trace.y = (a,), (ad,)
                    changed = True
            if changed:
                self.plot.figure = fig
        if _key(results) != result.key:
            self.panel.say(
                "The inputs changed since these maps were made: press the button to map them again."
            )

    def act(self, text: str) -> str:
        """Start the scenario at ``'alpha0°, alpha_dot0°/s'`` (θ0 = 0, θ̇0 of the maps)."""
        a, ad = parse_pair(text, "start", (("°", "deg"), ("°/s", "deg/s")))
        results = self.link.results()
        theta_dot = self.result.maps[0].theta_dot_deg if self.result else None
        if theta_dot is None:
            theta_dot = math.degrees(results.sim.x0[2]) if results is not None else 0.0
        if abs(a) > 180.0:
            raise RoaError(f"alpha0 must be within ±180°, got {a:g}")
        x0 = (0.0, math.radians(a), math.radians(theta_dot), math.radians(ad))
        try:
            (results.sim if results is not None else SimSpec()).replace(x0=x0)
        except RipDashError as exc:
            raise RoaError(str(exc)) from None
        values: dict[str, Any] = {"theta0": 0.0, "alpha0": a, "thetadot0": x0[2], "alphadot0": x0[3]}
        if results is not None and results.sim.swingup:
            values["scenario"] = "balance"
        self.link.apply_values(values)
        self.link.player.seek(0.0, play=True)
        self.panel.say(f"▶ the scenario starts at α0 = {a:g}°, α̇0 = {ad:g}°/s (θ0 = 0).")
        return f"{a:g}°, {ad:g}°/s"

    def close(self) -> None:
        self.start.close()
