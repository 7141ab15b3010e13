"""Plotly figures of the sweeps: regions of attraction, Monte Carlo robustness, Q landscapes.

Pure functions from the engine's results (:mod:`rip_dash.sweeps.roa`, :mod:`rip_dash.sweeps.robustness`,
:mod:`rip_dash.sweeps.qmap`) to ``plotly.graph_objects.Figure`` s, shared by the dashboard's
analysis views and the HTML report. No viser here, and no sweep: a builder only lays out
numbers it is given.

Data layout (what the tests check, and what a click on a figure gives back)
--------------------------------------------------------------------------
* :func:`roa_figure`: heat map ``k`` (one per map, in the order given) has
  ``x = alpha_deg`` [deg], ``y = alpha_dot_deg`` [deg/s] and ``z = success.T`` as 0/1
  (plotly's ``z[row][col]`` is at ``y[row]``, ``x[col]``), so a clicked cell's ``x, y``
  is the initial state it stands for. Its subplot title carries
  :attr:`rip_dash.sweeps.roa.RegionMap.area`.
* :func:`robustness_figures`: every sample's marker in the scatter has
  ``customdata = [sample]``, and its trace ``meta = controller``.
* :func:`qmap_figure`: ``x, y`` are the two weights' grids, ``z = values.T``.

Colours: a controller's traces (its success bar, its histograms, the caught starts of its
region map) are drawn in its colour of :data:`rip_dash.controllers.COLOURS`, as in the
dashboard and the report; the robustness scatter's markers stand for success and failure and
are drawn in :data:`OK_COLOUR` and :data:`FAIL_COLOUR`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from rip_dash.controllers import COLOURS, LABELS
from rip_dash.sweeps.engine import Outcomes
from rip_dash.sweeps.qmap import QMap
from rip_dash.sweeps.roa import RegionMap
from rip_dash.sweeps.robustness import MonteCarlo

__all__ = [
    "METRIC_LABELS",
    "influential_parameters",
    "qmap_figure",
    "roa_figure",
    "robustness_figures",
]

OK_COLOUR = "#2ca02c"
FAIL_COLOUR = "#d62728"
NO_COLOUR = "#e8e8e8"  # a start not caught, in a region-of-attraction map
METRIC_LABELS = {
    "settling_time": "alpha settling time [s]",
    "peak_voltage": "peak |V| [V]",
    "roa_area": "ROA area [deg·deg/s]",
    "success_rate": "robust success rate",
}
_MARGIN = {"l": 55, "r": 15, "t": 70, "b": 45}
_FONT = {"size": 11}


def _colour(name: str) -> str:
    """The controller's colour in every figure (:data:`rip_dash.controllers.COLOURS`)."""
    return COLOURS.get(name, "#7f7f7f")


def _label(name: str) -> str:
    """The controller's name in legends and titles (:data:`rip_dash.controllers.LABELS`)."""
    return LABELS.get(name, name.upper())


def roa_title(m: RegionMap) -> str:
    """``'LQR: 85 %<br>54,400 °²/s'``: the fraction of the grid and the basin area [deg·deg/s].

    Two short lines: three maps side by side in a 300 px panel leave each title about 80 px.
    """
    return f"{_label(m.controller)}: {100 * m.fraction:.0f} %<br>{m.area:,.0f} °²/s"


def roa_figure(maps: Sequence[RegionMap], x0: tuple[float, float] | None = None) -> go.Figure:
    """Heat maps of regions of attraction, one per stabiliser, side by side.

    Parameters
    ----------
    maps : sequence of RegionMap
        One map per stabiliser (at least one), drawn left to right.
    x0 : (float, float), optional
        The current initial state ``(alpha0 [deg], alpha_dot0 [deg/s])``, marked with a
        cross on every map.

    Returns
    -------
    plotly.graph_objects.Figure
        Traces: the heat maps in the order of ``maps``, then (with ``x0``) one marker per
        map, named ``'initial state'``.
    """
    maps = list(maps)
    if not maps:
        raise ValueError("roa_figure needs at least one RegionMap")
    fig = make_subplots(
        rows=1,
        cols=len(maps),
        subplot_titles=[roa_title(m) for m in maps],
        shared_yaxes=True,
        horizontal_spacing=0.04,
    )
    for k, m in enumerate(maps, start=1):
        ok = m.success.T
        caught = _colour(m.controller)  # the caught starts, in the controller's colour
        settle = m.settling_time.T
        text = np.where(
            ok, np.char.add("caught, settles in ", np.char.mod("%.2f s", np.nan_to_num(settle))), "not caught"
        )
        fig.add_trace(
            go.Heatmap(
                x=m.alpha_deg,
                y=m.alpha_dot_deg,
                z=ok.astype(int),
                zmin=0,
                zmax=1,
                colorscale=[[0.0, NO_COLOUR], [0.5, NO_COLOUR], [0.5, caught], [1.0, caught]],
                showscale=False,
                text=text,
                name=m.controller,
                hovertemplate="alpha0 %{x:.1f}°<br>alpha_dot0 %{y:.1f}°/s<br>%{text}<extra>"
                + _label(m.controller)
                + "</extra>",
            ),
            row=1,
            col=k,
        )
        fig.update_xaxes(title_text="alpha0 [deg]", row=1, col=k)
    if x0 is not None:
        a, ad = float(x0[0]), float(x0[1])
        for k in range(1, len(maps) + 1):
            fig.add_trace(
                go.Scatter(
                    x=[a],
                    y=[ad],
                    mode="markers",
                    name="initial state",
                    marker={
                        "symbol": "x",
                        "size": 12,
                        "color": "black",
                        "line": {"width": 1, "color": "white"},
                    },
                    hoverinfo="skip",  # a click goes to the cell under the cross
                    showlegend=k == 1,
                ),
                row=1,
                col=k,
            )
    fig.update_yaxes(title_text="alpha_dot0 [deg/s]", row=1, col=1)
    fig.update_layout(
        title={
            "text": f"Region of attraction (θ0 = 0, θ̇0 = {maps[0].theta_dot_deg:g}°/s)",
            "font": {"size": 13},
        },
        margin={**_MARGIN, "t": 90},
        font=_FONT,
        showlegend=False,
    )
    fig.update_annotations(font_size=11)
    return fig


def influential_parameters(summary: dict[str, dict[str, Any]], n: int = 2) -> list[str]:
    """The ``n`` varied parameters most correlated with success, over all controllers.

    A parameter's score is the largest ``|correlation|`` of its deviation with success
    among the controllers of ``summary`` (:func:`rip_dash.sweeps.robustness.summarise`'s
    ``influence``; None counts as 0); ties keep the order of ``varied``.
    """
    scores: dict[str, float] = {}
    for entry in summary.values():
        for name in entry.get("varied", []):
            scores.setdefault(name, 0.0)
        for inf in entry.get("influence", []):
            r = inf["correlation"]
            scores[inf["parameter"]] = max(
                scores.get(inf["parameter"], 0.0), abs(r) if r is not None else 0.0
            )
    order = sorted(scores, key=lambda p: -scores[p])  # sorted is stable: ties stay in 'varied' order
    return order[:n]


def robustness_figures(
    mc: MonteCarlo, outcomes: Outcomes, summary: dict[str, dict[str, Any]]
) -> dict[str, go.Figure]:
    """The figures of a Monte Carlo robustness sweep.

    Parameters
    ----------
    mc : MonteCarlo
        The recipe (its samples' deviations are redrawn from it).
    outcomes : Outcomes
        The sweep's outcomes, in run order (run ``i`` is sample ``i // len(mc.controllers)``).
    summary : dict
        :func:`rip_dash.sweeps.robustness.summarise` of the two.

    Returns
    -------
    dict of str to Figure
        ``'success'``: a bar per controller, ``y = success_rate`` (a fraction);
        ``'histograms'``: alpha's settling time [s] over the successful samples (left) and
        the peak ``|V|`` [V] over all samples (right), one histogram per controller, in
        the order of ``mc.controllers``;
        ``'scatter'``: one subplot per controller, the deviations [%] of the two most
        influential parameters (:func:`influential_parameters`; with one varied
        parameter, ``y`` is the sample number), a trace of successes then one of
        failures, each marker's ``customdata = [sample]`` and each trace's ``meta`` its
        controller's name.
    """
    if len(outcomes) != len(mc):
        raise ValueError(f"outcomes hold {len(outcomes)} runs, the recipe {len(mc)}")
    return {
        "success": _success_figure(mc, summary),
        "histograms": _histograms_figure(mc, outcomes),
        "scatter": _scatter_figure(mc, outcomes, summary),
    }


def _success_figure(mc: MonteCarlo, summary: dict[str, dict[str, Any]]) -> go.Figure:
    """A bar per controller, its success rate."""
    names = list(mc.controllers)
    rates = [summary[c]["success_rate"] for c in names]
    fig = go.Figure(
        go.Bar(
            x=[_label(c) for c in names],
            y=rates,
            marker_color=[_colour(c) for c in names],
            text=[f"{summary[c]['successes']} / {summary[c]['n']}" for c in names],
            textposition="auto",
            hovertemplate="%{x}: %{y:.1%} caught<extra></extra>",
        )
    )
    fig.update_layout(
        title=f"Success rate, {mc.samples} plants within ±{mc.tolerance:g} %",
        yaxis={"range": [0, 1], "tickformat": ".0%", "title": "success rate"},
        margin=_MARGIN,
        font=_FONT,
    )
    return fig


def _histograms_figure(mc: MonteCarlo, outcomes: Outcomes) -> go.Figure:
    """Alpha's settling time over the successes and the peak ``|V|`` over all, per controller."""
    names = list(mc.controllers)
    nc = len(names)
    hist = make_subplots(rows=1, cols=2, subplot_titles=["alpha settling time [s]", "peak |V| [V]"])
    for c, name in enumerate(names):
        idx = np.arange(c, len(outcomes), nc)
        ok = outcomes.success[idx]
        settle = outcomes.settling_time[idx][ok]
        settle = settle[np.isfinite(settle)]
        for col, x in ((1, settle), (2, outcomes.peak_voltage[idx])):
            hist.add_trace(
                go.Histogram(
                    x=x,
                    name=_label(name),
                    legendgroup=name,
                    showlegend=col == 1,
                    marker_color=_colour(name),
                    opacity=0.6,
                ),
                row=1,
                col=col,
            )
    hist.update_layout(barmode="overlay", title="Metrics over the samples", margin=_MARGIN, font=_FONT)
    hist.update_yaxes(title_text="samples", row=1, col=1)
    return hist


def _scatter_figure(mc: MonteCarlo, outcomes: Outcomes, summary: dict[str, dict[str, Any]]) -> go.Figure:
    """Success and failure against the two most influential parameters, a subplot per controller."""
    names = list(mc.controllers)
    nc = len(names)
    params = influential_parameters(summary, 2)
    vary = list(mc.vary or ())
    dev = mc.deviations()
    samples = np.arange(mc.samples)
    xs = dev[:, vary.index(params[0])] if params else samples.astype(float)
    ys = dev[:, vary.index(params[1])] if len(params) > 1 else samples.astype(float)
    xlabel = f"{params[0]} deviation [%]" if params else "sample"
    ylabel = f"{params[1]} deviation [%]" if len(params) > 1 else "sample"
    scatter = make_subplots(
        rows=1,
        cols=nc,
        subplot_titles=[f"{_label(c)}: {100 * summary[c]['success_rate']:.0f} %" for c in names],
        shared_yaxes=True,
        horizontal_spacing=0.04,
    )
    for c, name in enumerate(names, start=1):
        ok = outcomes.success[np.arange(c - 1, len(outcomes), nc)]
        for label, mask, colour, symbol in (
            ("success", ok, OK_COLOUR, "circle"),
            ("failure", ~ok, FAIL_COLOUR, "x"),
        ):
            scatter.add_trace(
                go.Scatter(
                    x=xs[mask],
                    y=ys[mask],
                    customdata=samples[mask][:, None],
                    meta=name,
                    mode="markers",
                    name=label,
                    legendgroup=label,
                    showlegend=c == 1,
                    marker={"color": colour, "symbol": symbol, "size": 6},
                    hovertemplate=f"{_label(name)} sample #%{{customdata[0]}}: {label}<br>"
                    f"{xlabel} %{{x:+.1f}}<br>{ylabel} %{{y:+.1f}}<extra></extra>",
                ),
                row=1,
                col=c,
            )
        scatter.update_xaxes(title_text=xlabel, row=1, col=c)
    scatter.update_yaxes(title_text=ylabel, row=1, col=1)
    scatter.update_layout(title="Success against the most influential parameters", margin=_MARGIN, font=_FONT)
    return scatter


def qmap_figure(qmap: QMap, current: tuple[float, float] | None = None) -> go.Figure:
    """Heat map of a Q landscape on log axes.

    Parameters
    ----------
    qmap : QMap
    current : (float, float), optional
        The current values of the two weights, marked with a cross.

    Returns
    -------
    plotly.graph_objects.Figure
        The heat map (``x = qmap.x``, ``y = qmap.y``, ``z = qmap.values.T``, NaN where a
        design or run failed), then (with ``current``) the marker.
    """
    wx, wy = qmap.weights
    label = METRIC_LABELS.get(qmap.metric, qmap.metric)
    fig = go.Figure(
        go.Heatmap(
            x=qmap.x,
            y=qmap.y,
            z=qmap.values.T,
            colorscale="Viridis",
            reversescale=qmap.metric in ("settling_time", "peak_voltage"),  # bright is good
            colorbar={"title": {"text": label}},
            name=qmap.metric,
            hovertemplate=f"{wx} %{{x:.3g}}<br>{wy} %{{y:.3g}}<br>{label} %{{z:.3g}}<extra></extra>",
        )
    )
    if current is not None:
        fig.add_trace(
            go.Scatter(
                x=[float(current[0])],
                y=[float(current[1])],
                mode="markers",
                name="current weights",
                marker={"symbol": "x", "size": 12, "color": "red"},
                hoverinfo="skip",  # a click goes to the cell under the cross
            )
        )
    fig.update_xaxes(type="log", title_text=wx)
    fig.update_yaxes(type="log", title_text=wy)
    fig.update_layout(title=f"Q landscape: {label} of the LQR", margin=_MARGIN, font=_FONT, showlegend=False)
    return fig
