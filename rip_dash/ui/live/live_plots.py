"""uPlot data of the Live rig tab: strip charts of the last seconds, and a gain change's
measurement beside its simulation. Display work only (decimation, degrees, wrapping alpha).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rip_dash.sim.angles import wrap_array
from rip_dash.sim.simulate import SimResult
from rip_dash.ui.live.feed import Window
from rip_dash.ui.results.plots import nice_range

__all__ = [
    "CHANGE_BEFORE",
    "CHANGE_TITLES",
    "STRIPS",
    "STRIP_POINTS",
    "STRIP_SECONDS",
    "change_data",
    "change_series",
    "strip_data",
    "strip_series",
    "y_scales",
]

#: Seconds of telemetry the strip charts show.
STRIP_SECONDS = 10.0
#: Most points sent per strip chart.
STRIP_POINTS = 500
#: Seconds before a gain change that its plot shows.
CHANGE_BEFORE = 0.5
_CHANGE_POINTS = 700

#: The strip charts: key -> (title, y label).
STRIPS: dict[str, tuple[str, str]] = {
    "theta": ("Live arm angle θ", "θ [°]"),
    "alpha": ("Live pendulum angle α (0 upright)", "α [°]"),
    "volts": ("Live voltage V", "V [V]"),
}
#: The titles of a gain change's plots.
CHANGE_TITLES: dict[str, str] = {
    "alpha": "After the change: pendulum angle α",
    "volts": "After the change: voltage V",
}
_MEASURED = "#111827"
_SIMULATED = "#dc2626"


def _signal(key: str, theta: np.ndarray, alpha: np.ndarray, volts: np.ndarray) -> np.ndarray:
    if key == "theta":
        return np.degrees(theta)
    if key == "alpha":
        return np.degrees(wrap_array(alpha))
    return np.asarray(volts, dtype=float)


def strip_series(key: str) -> tuple[dict[str, Any], ...]:
    """One strip chart's series: seconds before now, then the signal."""
    return ({"label": "t − now [s]"}, {"label": STRIPS[key][1], "stroke": _MEASURED, "width": 1.5})


def strip_data(window: Window, key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t - t_last, signal)`` of the window, at most :data:`STRIP_POINTS` points (angles in °)."""
    if window.n == 0:
        return np.zeros(1), np.zeros(1)
    k = max(1, math.ceil(window.n / STRIP_POINTS))
    sl = slice((window.n - 1) % k, None, k)  # the newest sample is always drawn
    t = window.t[sl] - window.t[-1]
    return t, _signal(key, window.theta[sl], window.alpha[sl], window.volts[sl])


def y_scales(data: tuple[np.ndarray, ...], x: tuple[float, float]) -> dict[str, Any]:
    """Fixed ranges: ``x`` [s], and y around the data (uPlot cannot auto-range NaN)."""
    return {
        "x": {"time": False, "auto": False, "range": [float(x[0]), float(x[1])]},
        "y": {"auto": False, "range": nice_range(list(data[1:]))},
    }


def change_series(key: str) -> tuple[dict[str, Any], ...]:
    """A gain change's plot: time since the change, the measurement, the simulation."""
    label = STRIPS[key][1]
    return (
        {"label": "t − change [s]"},
        {"label": f"rig {label}", "stroke": _MEASURED, "width": 1.5},
        {"label": f"simulation {label}", "stroke": _SIMULATED, "width": 1.5, "dash": (6, 4)},
    )


def change_data(window: Window, t_change: float, sim: SimResult | None, key: str) -> tuple[np.ndarray, ...]:
    """``(t - t_change, measured, simulated)`` from :data:`CHANGE_BEFORE` before the change on.

    The measurement is sampled at the telemetry's times; the simulation is drawn on the same times
    (nearest sample of its run; NaN before the change and beyond its end). ``key``: ``'alpha'`` or
    ``'volts'``.
    """
    keep = window.t >= t_change - CHANGE_BEFORE
    t = window.t[keep] - t_change
    if t.size == 0:
        return np.zeros(1), np.full(1, np.nan), np.full(1, np.nan)
    k = max(1, math.ceil(t.size / _CHANGE_POINTS))
    t = t[::k]
    measured = _signal(key, window.theta[keep][::k], window.alpha[keep][::k], window.volts[keep][::k])
    simulated = np.full(t.size, np.nan)
    if sim is not None and sim.t.size:
        inside = (t >= 0) & (t <= sim.t[-1])
        j = np.clip(np.searchsorted(sim.t, t[inside]), 0, sim.t.size - 1)
        x = sim.x[j]
        simulated[inside] = _signal(key, x[:, 0], x[:, 1], sim.u[j])
    return t, measured, simulated
