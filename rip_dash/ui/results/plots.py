"""uPlot data and options for the dashboard's charts.

Everything here is display work: resampling runs onto a common time grid and
the uPlot series and axes of each chart. The pole maps, root locus, Bode data and
the signals in display units come from :mod:`rip_dash.figures.data` (imported back
here), which the HTML report draws too. No physics is computed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rip_dash.controllers import STATE_FEEDBACK
from rip_dash.figures.data import COLORS, bode_data, locus_data, s_plane_data, signal_of
from rip_dash.sim.simulate import SimResult
from rip_dash.ui.panel.controls import CONTROLLERS

__all__ = [
    "COLORS",
    "ESTIMATE_TITLE",
    "MAX_POINTS",
    "SIGNALS",
    "RunSignals",
    "bode_data",
    "bode_series",
    "estimate_data",
    "estimate_series",
    "locus_data",
    "locus_series",
    "nice_range",
    "s_plane_data",
    "s_plane_series",
    "signal_of",
    "time_axes",
    "time_grid",
    "time_series",
    "time_series_data",
]


def _faded(hex_color: str, alpha: float = 0.35) -> str:
    """``#rrggbb`` as a translucent CSS ``rgba()`` (the previous setting's traces)."""
    r, g, b = (int(hex_color[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


_FADED: dict[str, str] = {key: _faded(color) for key, color in COLORS.items()}

#: Signals plotted against time: key -> (title, y label).
SIGNALS: dict[str, tuple[str, str]] = {
    "alpha": ("Pendulum angle α [°]", "α [°]"),
    "theta": ("Arm angle θ [°]", "θ [°]"),
    "V": ("Motor voltage V [V]", "V [V]"),
}

#: Most points sent per time series (runs are decimated to this): 400 keep a 10 s run at 26 ms a point,
#: about a point per pixel of the 300-540 px wide plots, and halve what a change sends (124 -> 68 kB; with
#: 60 tabs changing twice a second, the p95 fell from 313 to 233 and 24 ms in back-to-back runs).
MAX_POINTS = 400


def time_grid(duration: float, dt: float = 0.001) -> np.ndarray:
    """The shared, decimated time axis of the response plots [s]."""
    n = round(duration / dt) + 1
    stride = max(1, math.ceil(n / MAX_POINTS))
    return np.arange(0, n, stride) * dt


def _on_grid(t: np.ndarray, run: SimResult | None, key: str) -> np.ndarray:
    if run is None or run.t.size == 0:
        return np.full(t.shape, np.nan)
    y = signal_of(run, key)
    out = np.interp(t, run.t, y)
    out[t > run.t[-1] + 1e-9] = np.nan
    return out


def time_series_data(
    t: np.ndarray,
    runs: Mapping[str, SimResult | None],
    previous: Mapping[str, SimResult | None],
    key: str,
) -> tuple[np.ndarray, ...]:
    """``(t, FSF, LQR, PID, FSF prev, LQR prev, PID prev)`` for one signal.

    Controllers missing from ``runs`` / ``previous`` (hidden) are all ``NaN``.
    """
    now = [_on_grid(t, runs.get(c), key) for c in CONTROLLERS]
    prev = [_on_grid(t, previous.get(c), key) for c in CONTROLLERS]
    return (t, *now, *prev)


class RunSignals:
    """Runs' signals on the plots' time grid, each computed once per run.

    A run is immutable, and a change re-simulates only the controllers it touches (a
    ``q22`` change: the LQR's); the other runs, and all of the previous setting's, are
    the very objects of the last change, so their resampled signals and ranges are kept
    here instead of being interpolated again on every change. Entries for runs absent
    from the latest :meth:`series` call are dropped, so at most the six runs of two
    settings are held. Not thread-safe: one per results view, used by its one worker.
    """

    def __init__(self) -> None:
        self._grid_of: tuple[float, float] | None = None  # (duration, dt) of the grid held
        self._t: np.ndarray | None = None
        self._nan: np.ndarray = np.zeros(0)
        # id(run) -> (run, {signal key: (values on the grid, finite min, finite max)})
        self._runs: dict[int, tuple[SimResult, dict[str, tuple[np.ndarray, float, float]]]] = {}

    def grid(self, duration: float, dt: float = 0.001) -> np.ndarray:
        """:func:`time_grid`, the same array object while ``duration`` and ``dt`` hold."""
        if self._t is None or self._grid_of != (duration, dt):
            self._grid_of, self._t = (duration, dt), time_grid(duration, dt)
            self._nan = np.full(self._t.shape, np.nan)
            self._runs.clear()
        return self._t

    def series(
        self,
        t: np.ndarray,
        runs: Mapping[str, SimResult | None],
        previous: Mapping[str, SimResult | None],
        key: str,
        extra: Sequence[SimResult] = (),
    ) -> tuple[tuple[np.ndarray, ...], tuple[float, float]]:
        """:func:`time_series_data` and its :func:`nice_range` for ``t`` of :meth:`grid`, then one
        column per run of ``extra`` (the stored designs' overlays, :func:`time_series`)."""
        if t is not self._t:
            raise ValueError("series() takes the grid that grid() returned")
        columns: list[np.ndarray] = [t]
        extremes: list[float] = []  # each shown run's finite min and max
        live = {id(r) for r in (*runs.values(), *previous.values(), *extra) if r is not None}
        for run in (*(runs.get(c) for c in CONTROLLERS), *(previous.get(c) for c in CONTROLLERS), *extra):
            if run is None or run.t.size == 0:
                columns.append(self._nan)
                continue
            _, signals = self._runs.setdefault(id(run), (run, {}))
            if key not in signals:
                y = _on_grid(t, run, key)
                y.flags.writeable = False  # shared by every later call while the run is shown
                finite = y[np.isfinite(y)]
                signals[key] = (y, *((float(finite.min()), float(finite.max())) if finite.size else ()))
            y, *limits = signals[key]
            columns.append(y)
            extremes.extend(limits)
        for stale in self._runs.keys() - live:
            del self._runs[stale]
        return tuple(columns), nice_range([np.array(extremes)])


def nice_range(arrays: Sequence[np.ndarray], pad: float = 0.06) -> tuple[float, float]:
    """A padded axis range covering the finite values of ``arrays``, rounded outward.

    Rounding to a coarse grid keeps the range unchanged across small changes,
    so the chart is not rebuilt on every update (a new scale rebuilds it).
    """
    finite = [a[np.isfinite(a)] for a in arrays]
    finite = [a for a in finite if a.size]
    if not finite:
        return -1.0, 1.0
    lo = float(min(np.min(a) for a in finite))
    hi = float(max(np.max(a) for a in finite))
    span = hi - lo
    if span < 1e-9:
        span = max(1.0, abs(hi))
        lo, hi = lo - span / 2, hi + span / 2
    lo, hi = lo - pad * span, hi + pad * span
    step = 10.0 ** math.floor(math.log10(hi - lo)) / 4.0
    return math.floor(lo / step) * step, math.ceil(hi / step) * step


def time_series(
    key: str, stored: Sequence[tuple[str, str, tuple[int, ...]]] = ()
) -> tuple[dict[str, Any], ...]:
    """uPlot series of one response plot: current runs, faded previous ones, then each stored
    design's ``(label, colour, dash pattern)`` (:mod:`rip_dash.ui.compare`)."""
    series: list[dict[str, Any]] = [{"label": "t [s]"}]
    for c, name in CONTROLLERS.items():
        series.append({"label": name, "stroke": COLORS[c], "width": 2, "points": {"show": False}})
    for c, name in CONTROLLERS.items():
        series.append(
            {
                "label": f"{name} (previous)",
                "stroke": _FADED[c],
                "width": 1.5,
                "dash": (6, 4),
                "points": {"show": False},
            }
        )
    for label, color, dash in stored:
        series.append(
            {"label": label, "stroke": color, "width": 1.5, "dash": dash, "points": {"show": False}}
        )
    return tuple(series)


#: The estimate plot: the state-feedback controllers, each as its true and estimated alpha_dot.
ESTIMATE_TITLE = "Pendulum rate α̇: true (solid) and estimated (dashed) [rad/s]"


def estimate_series() -> tuple[dict[str, Any], ...]:
    """uPlot series of the estimate plot: per FSF/LQR run, ``α̇`` solid then its estimate dashed."""
    series: list[dict[str, Any]] = [{"label": "t [s]"}]
    for c in STATE_FEEDBACK:
        name = CONTROLLERS[c]
        series.append({"label": f"{name} α̇", "stroke": COLORS[c], "width": 2, "points": {"show": False}})
        series.append(
            {
                "label": f"{name} α̇ estimate",
                "stroke": COLORS[c],
                "width": 1.5,
                "dash": (5, 3),
                "points": {"show": False},
            }
        )
    return tuple(series)


def estimate_data(
    t: np.ndarray, runs: Mapping[str, SimResult | None]
) -> tuple[tuple[np.ndarray, ...], tuple[float, float]]:
    """``(t, FSF α̇, FSF estimate, LQR α̇, LQR estimate)`` on the grid ``t`` [rad/s] and its
    :func:`nice_range`; a controller absent from ``runs`` (hidden, not simulated) is NaN."""
    columns: list[np.ndarray] = [t]
    for c in STATE_FEEDBACK:
        for key in ("alpha_dot", "alpha_dot_hat"):
            columns.append(_on_grid(t, runs.get(c), key))
    return tuple(columns), nice_range(columns[1:])


def time_axes(key: str) -> tuple[dict[str, Any], ...]:
    """Axes of a response plot: time below, the signal on the left."""
    return ({"label": "t [s]"}, {"label": SIGNALS[key][1], "size": 50})


# --- series of the scatter plots (data in uPlot's aligned layout: rip_dash.figures.data) ---


def _points(label: str, color: str, size: float = 8.0) -> dict[str, Any]:
    return {
        "label": label,
        "auto": False,
        "stroke": "rgba(0,0,0,0)",
        "width": 0.001,
        "points": {"show": True, "size": size, "stroke": color, "fill": color, "width": 1},
    }


def _line(label: str, color: str, dash: tuple[float, ...] | None = None) -> dict[str, Any]:
    s: dict[str, Any] = {
        "label": label,
        "stroke": color,
        "width": 1.5,
        "spanGaps": True,
        "points": {"show": False},
    }
    if dash:
        s["dash"] = dash
    return s


def s_plane_series() -> tuple[dict[str, Any], ...]:
    """Series of the s-plane pole map."""
    return (
        {"label": "Re s"},
        *(_points(CONTROLLERS[k], COLORS[k], max(10 - 2 * i, 4)) for i, k in enumerate(STATE_FEEDBACK)),
        _line("jω axis", "rgba(120,120,120,0.6)"),
    )


def locus_series() -> tuple[dict[str, Any], ...]:
    """Series of the z-plane root-locus plot."""
    return (
        {"label": "Re z"},
        _line("|z| = 1", "rgba(100,100,100,0.8)"),
        {**_line("", "rgba(100,100,100,0.8)"), "label": "|z| = 1 (lower)"},
        _points("locus (k from 0)", "rgba(120,120,120,0.45)", 3),
        _points("inner loop at Ki", COLORS["pid"], 10),
        _points("cascade closed loop", "#9333ea", 6),
    )


def bode_series(which: str) -> tuple[dict[str, Any], ...]:
    """Series of the magnitude (``'mag'``) or phase (``'phase'``) Bode plot."""
    if which == "mag":
        return (
            {"label": "ω [rad/s]"},
            _line("|L| [dB]", "#9333ea"),
            _points("at phase crossover (GM)", "#ea580c", 9),
            _line("0 dB", "rgba(120,120,120,0.6)", (4, 4)),
        )
    return (
        {"label": "ω [rad/s]"},
        _line("∠L [°]", "#9333ea"),
        _points("at gain crossover (PM)", "#ea580c", 9),
        _line("−180°", "rgba(120,120,120,0.6)", (4, 4)),
    )
