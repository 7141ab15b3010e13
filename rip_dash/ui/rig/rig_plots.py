"""uPlot data and options of the Rig tab: a recording overlaid on replays of the model.

Display work only (decimation, degrees, whole turns of alpha); the replays and their RMSE
come from :func:`rip_dash.identify.compare`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rip_dash.recording import Recording
from rip_dash.sim.angles import wrap_array
from rip_dash.ui.results.plots import nice_range

__all__ = ["OVERLAY_POINTS", "OVERLAY_SIGNALS", "overlay_data", "overlay_scales", "overlay_series"]

#: Most points sent per series (a 15 s recording at 1 kHz has 15001 samples).
OVERLAY_POINTS = 2000

#: The overlaid signals: key -> (title, y label).
OVERLAY_SIGNALS: dict[str, tuple[str, str]] = {
    "alpha": ("Pendulum angle α: recording and model", "α [°]"),
    "theta": ("Arm angle θ: recording and model", "θ [°]"),
}

_MEASURED = "#111827"
_CURRENT = "#2563eb"
_FITTED = "#dc2626"


def _stride(n: int) -> int:
    return max(1, math.ceil(n / OVERLAY_POINTS))


def overlay_data(
    recording: Recording, current: np.ndarray | None, fitted: np.ndarray | None, key: str
) -> tuple[np.ndarray, ...]:
    """``(t, measured, current plant, fitted plant)`` of one signal, decimated, in degrees.

    ``current`` and ``fitted`` are replayed states ``(N, 4)`` (None: all NaN). Time starts
    at 0 with the recording. Alpha: the recording is unwrapped (a wrapped recording jumps
    at hanging) and shifted by the whole turns that bring its last sample within
    (-180, 180] degrees; a replay is drawn at its wrapped difference from the recording
    (within half a turn of it), the difference whose RMSE :func:`rip_dash.identify.rmse` takes.
    """
    k = _stride(recording.n)
    t = np.asarray(recording.t[::k] - recording.t[0], dtype=float)
    if key == "theta":
        measured = np.asarray(recording.theta)[::k]
        curves = [None if X is None else np.asarray(X)[::k, 0] for X in (current, fitted)]
    else:
        unwrapped = np.unwrap(np.asarray(recording.alpha))
        measured = unwrapped[::k] - 2.0 * math.pi * round(unwrapped[-1] / (2.0 * math.pi))
        curves = [
            None if X is None else measured + wrap_array(np.asarray(X)[::k, 1] - measured)
            for X in (current, fitted)
        ]
    out = [t, np.degrees(measured)]
    for y in curves:
        out.append(np.full(t.shape, np.nan) if y is None else np.degrees(y))
    return tuple(out)


def overlay_scales(data: tuple[np.ndarray, ...]) -> dict[str, Any]:
    """Fixed axis ranges (uPlot cannot auto-range data holding NaN)."""
    return {"x": {"time": False}, "y": {"auto": False, "range": nice_range(list(data[1:]))}}


def overlay_series() -> tuple[dict[str, Any], ...]:
    """The series of an overlay plot: time, the recording, the current plant, the fitted plant."""
    return (
        {"label": "t [s]"},
        {"label": "recording", "stroke": _MEASURED, "width": 1.5, "points": {"show": False}},
        {
            "label": "current plant",
            "stroke": _CURRENT,
            "width": 1.5,
            "dash": (6, 4),
            "points": {"show": False},
        },
        {"label": "fitted plant", "stroke": _FITTED, "width": 1.5, "points": {"show": False}},
    )
