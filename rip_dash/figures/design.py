"""Plotly figures of one set of designs: responses, closed-loop poles, root locus and Bode plot.

Each builder is a pure function from engine results (:class:`rip_dash.design.Designs`,
:class:`rip_dash.sim.simulate.SimResult`) to a ``plotly.graph_objects.Figure``. The numbers
are those the dashboard's uPlot charts draw (:mod:`rip_dash.figures.data`); only the
drawing differs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from rip_dash.controllers import STATE_FEEDBACK
from rip_dash.design import Designs
from rip_dash.figures.data import (
    COLORS,
    LABELS,
    STORED_STYLES,
    bode_data,
    locus_data,
    s_plane_data,
    signal_of,
)
from rip_dash.sim.simulate import SimResult

__all__ = [
    "MAX_POINTS",
    "bode_figure",
    "comparison_figure",
    "estimate_figure",
    "locus_figure",
    "poles_figure",
    "responses_figure",
]

#: Most points drawn per response trace (a run is decimated by a whole stride to this).
MAX_POINTS = 1500

_TEMPLATE = "plotly_white"
_GREY = "rgba(110,110,110,0.7)"

#: Response rows: signal key -> y-axis title.
_RESPONSE_ROWS: dict[str, str] = {"alpha": "α [°]", "theta": "θ [°]", "V": "V [V]"}


def _finite(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points of one series of an aligned layout (those where it has a value)."""
    keep = np.isfinite(y)
    return x[keep], y[keep]


def _response_layout(fig: go.Figure) -> go.Figure:
    """The axes titles and layout of a three-row response figure (responses, comparison)."""
    for row, title in enumerate(_RESPONSE_ROWS.values(), start=1):
        fig.update_yaxes(title_text=title, row=row, col=1)
    fig.update_xaxes(title_text="t [s]", row=3, col=1)
    fig.update_layout(
        template=_TEMPLATE,
        height=620,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        hovermode="x unified",
        legend={"orientation": "h", "y": 1.04},
    )
    return fig


def responses_figure(runs: Mapping[str, SimResult]) -> go.Figure:
    """alpha, theta [deg] and V [V] against time, one row each, every controller overlaid.

    Parameters
    ----------
    runs : mapping of str to SimResult
        Runs by controller key (``'fsf'``, ``'lqr'``, ``'pid'``), drawn in that order.
    """
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for key, run in runs.items():
        stride = max(1, math.ceil(run.t.size / MAX_POINTS))
        t = run.t[::stride]
        for row, signal in enumerate(_RESPONSE_ROWS, start=1):
            fig.add_trace(
                go.Scatter(
                    x=t,
                    y=signal_of(run, signal)[::stride],
                    mode="lines",
                    name=LABELS.get(key, key),
                    legendgroup=key,
                    showlegend=row == 1,
                    line={"color": COLORS.get(key), "width": 1.8},
                ),
                row=row,
                col=1,
            )
    return _response_layout(fig)


def estimate_figure(runs: Mapping[str, SimResult]) -> go.Figure:
    """The pendulum's rate ``alpha_dot`` [rad/s] against time, true (solid) and as the controller's
    estimator gave it (dashed, the run's ``rate_estimate``), for each state-feedback run.

    Parameters
    ----------
    runs : mapping of str to SimResult
        Runs by controller key; those of :data:`rip_dash.controllers.STATE_FEEDBACK` are drawn.
    """
    fig = go.Figure()
    for key in STATE_FEEDBACK:
        run = runs.get(key)
        if run is None:
            continue
        stride = max(1, math.ceil(run.t.size / MAX_POINTS))
        t = run.t[::stride]
        for signal, dash, what in (("alpha_dot", "solid", "α̇"), ("alpha_dot_hat", "dash", "α̇ estimate")):
            fig.add_trace(
                go.Scatter(
                    x=t,
                    y=signal_of(run, signal)[::stride],
                    mode="lines",
                    name=f"{LABELS.get(key, key)} {what}",
                    line={"color": COLORS.get(key), "width": 1.8 if dash == "solid" else 1.4, "dash": dash},
                )
            )
    fig.update_xaxes(title_text="t [s]")
    fig.update_yaxes(title_text="α̇ [rad/s]")
    fig.update_layout(
        template=_TEMPLATE,
        height=300,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        hovermode="x unified",
        legend={"orientation": "h", "y": 1.1},
    )
    return fig


def comparison_figure(runs: Mapping[str, SimResult]) -> go.Figure:
    """alpha, theta [deg] and V [V] of stored designs' runs (by name), each in its own line style
    (:data:`rip_dash.figures.data.STORED_STYLES`, in order)."""
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for i, (name, run) in enumerate(runs.items()):
        color, dash = STORED_STYLES[i % len(STORED_STYLES)]
        stride = max(1, math.ceil(run.t.size / MAX_POINTS))
        for row, signal in enumerate(_RESPONSE_ROWS, start=1):
            fig.add_trace(
                go.Scatter(
                    x=run.t[::stride],
                    y=signal_of(run, signal)[::stride],
                    mode="lines",
                    name=name,
                    legendgroup=name,
                    showlegend=row == 1,
                    line={"color": color, "width": 1.6, "dash": "px,".join(map(str, dash)) + "px"},
                ),
                row=row,
                col=1,
            )
    return _response_layout(fig)


def poles_figure(designs: Designs) -> go.Figure:
    """The closed-loop poles of the FSF and the LQR in the s-plane, with the jω axis."""
    (x, *poles, axis), (lo, hi) = s_plane_data(designs)
    fig = go.Figure()
    for i, (key, y) in enumerate(zip(STATE_FEEDBACK, poles, strict=True)):
        size = max(11 - 3 * i, 5)  # each smaller than the one before, so coinciding poles all show
        px, py = _finite(x, y)
        fig.add_trace(
            go.Scatter(
                x=px,
                y=py,
                mode="markers",
                name=LABELS[key],
                marker={"color": COLORS[key], "size": size, "symbol": "x"},
                hovertemplate="%{x:.4f} %{y:+.4f}j<extra>" + LABELS[key] + "</extra>",
            )
        )
    ax, ay = _finite(x, axis)
    fig.add_trace(go.Scatter(x=ax, y=ay, mode="lines", name="jω axis", line={"color": _GREY, "width": 1}))
    fig.update_layout(
        template=_TEMPLATE,
        height=420,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        xaxis={"title": "Re s [1/s]"},
        yaxis={"title": "Im s [1/s]", "range": [lo, hi], "scaleanchor": "x"},
    )
    return fig


def locus_figure(designs: Designs) -> go.Figure:
    """The PID inner loop's root locus in z, the unit circle, and the poles at the design gains."""
    x, upper, lower, locus, inner, closed = locus_data(designs)
    pid = designs.pid
    fig = go.Figure()
    cx = np.concatenate([_finite(x, upper)[0], _finite(x, lower)[0][::-1]])
    cy = np.concatenate([_finite(x, upper)[1], _finite(x, lower)[1][::-1]])
    fig.add_trace(go.Scatter(x=cx, y=cy, mode="lines", name="|z| = 1", line={"color": _GREY, "width": 1}))
    series = (
        ("locus (k from 0)", locus, {"color": "rgba(120,120,120,0.45)", "size": 4}),
        (f"inner loop at Ki = {pid.Ki:g}", inner, {"color": COLORS["pid"], "size": 11, "symbol": "x"}),
        ("cascade closed loop", closed, {"color": "#9333ea", "size": 7}),
    )
    for name, y, marker in series:
        px, py = _finite(x, y)
        fig.add_trace(
            go.Scatter(
                x=px,
                y=py,
                mode="markers",
                name=name,
                marker=marker,
                hovertemplate="%{x:.4f} %{y:+.4f}j<extra></extra>",
            )
        )
    fig.update_layout(
        template=_TEMPLATE,
        height=460,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        xaxis={"title": "Re z"},
        yaxis={"title": "Im z", "scaleanchor": "x"},
    )
    return fig


def bode_figure(designs: Designs) -> go.Figure:
    """Magnitude [dB] and phase [deg] of the PID outer loop, with its gain and phase margins."""
    (w, mag, gm_marker, zero_db), (_, phase, pm_marker, ref_phase) = bode_data(designs)
    pid = designs.pid
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.06)
    purple = {"color": "#9333ea", "width": 1.8}
    fig.add_trace(go.Scatter(x=w, y=mag, mode="lines", name="|L|", line=purple), row=1, col=1)
    fig.add_trace(go.Scatter(x=w, y=phase, mode="lines", name="∠L", line=purple), row=2, col=1)
    for row, y, name in ((1, zero_db, "0 dB"), (2, ref_phase, "−180°")):
        ref = {"color": _GREY, "width": 1, "dash": "dash"}
        fig.add_trace(go.Scatter(x=w, y=y, mode="lines", name=name, line=ref), row=row, col=1)
    gm = f"GM = {pid.gain_margin_db:.2f} dB" if math.isfinite(pid.gain_margin_db) else "no GM"
    pm = f"PM = {pid.phase_margin_deg:.2f}°" if math.isfinite(pid.phase_margin_deg) else "no PM"
    for row, y, name in ((1, gm_marker, f"phase crossover ({gm})"), (2, pm_marker, f"gain crossover ({pm})")):
        px, py = _finite(w, y)
        marker = {"color": "#ea580c", "size": 10}
        fig.add_trace(go.Scatter(x=px, y=py, mode="markers", name=name, marker=marker), row=row, col=1)
    fig.update_xaxes(type="log")
    fig.update_xaxes(title_text="ω [rad/s]", row=2, col=1)
    fig.update_yaxes(title_text="|L| [dB]", row=1, col=1)
    fig.update_yaxes(title_text="∠L [°]", row=2, col=1)
    fig.update_layout(
        template=_TEMPLATE,
        height=520,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        title={"text": f"outer loop: {gm}, {pm}", "font": {"size": 13}},
    )
    return fig
