"""The numbers behind the design figures: pole maps, root locus, Bode plot, responses in display units.

Pure numpy, no drawing library: the dashboard's uPlot charts (:mod:`rip_dash.ui.results.plots`) and
the report's plotly figures (:mod:`rip_dash.figures.design`) draw the same arrays. The point
sets come in uPlot's *aligned* layout: one ascending x array shared by every set and one y
array per set, ``NaN`` where that set has no point at this x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rip_dash.controllers import COLOURS, LABELS, REGISTRY, STATE_FEEDBACK
from rip_dash.design import Designs

if TYPE_CHECKING:  # the simulator loads numba: not needed to read a result
    from rip_dash.sim.simulate import SimResult

__all__ = [
    "COLORS",
    "LABELS",
    "STORED_STYLES",
    "bode_data",
    "locus_data",
    "rate_estimate",
    "s_plane_data",
    "signal_of",
]

#: Line and marker colours per controller: the registry's (:data:`rip_dash.controllers.COLOURS`).
COLORS: dict[str, str] = COLOURS

#: Line styles of stored designs (:mod:`rip_dash.results.stored`), one per slot: (colour, dash pattern
#: [px on, px off, ...]); the dashboard's uPlot ``dash`` and the report's plotly ``dash``.
STORED_STYLES: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("#111827", (10, 4)),
    ("#059669", (2, 3)),
    ("#d97706", (10, 3, 2, 3)),
    ("#7c3aed", (6, 6)),
    ("#0891b2", (14, 4, 2, 4, 2, 4)),
    ("#be185d", (3, 6)),
    ("#65a30d", (16, 6)),
    ("#78716c", (8, 3, 8, 8)),
)


def signal_of(run: SimResult, key: str) -> np.ndarray:
    """One signal of a run in display units: ``alpha``, ``theta`` [deg], ``V`` [V], and the
    pendulum's rate ``alpha_dot`` and its estimate ``alpha_dot_hat`` [rad/s].

    ``alpha`` is shifted by a whole number of turns so that it ends within
    (-180, 180] degrees: a swing-up then reads as a continuous curve from
    ±180 to 0 instead of jumping at ±180.
    """
    if key == "V":
        return run.u
    if key == "alpha_dot":
        return run.x[:, 3]
    if key == "alpha_dot_hat":
        return rate_estimate(run)[:, 1]
    if key == "theta":
        return np.degrees(run.x[:, 0])
    alpha = run.x[:, 1]
    turns = np.round(alpha[-1] / (2.0 * math.pi)) if alpha.size else 0.0
    return np.degrees(alpha - 2.0 * math.pi * turns)


def rate_estimate(run: SimResult) -> np.ndarray:
    """The rates the run's controller used, ``[theta_dot_hat, alpha_dot_hat]`` per sample [rad/s].

    The simulation's ``rate_estimate`` (its estimator's output; the exact rates with the
    ``'true'`` estimator), or NaN where a result has none (a run from before the kernel
    recorded it).
    """
    est = getattr(run, "rate_estimate", None)
    if est is None:
        return np.full((run.t.size, 2), np.nan)
    return np.asarray(est, dtype=float)


def _aligned(groups: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """Merge point sets ``(x, y)`` into one ascending x and one y per set (NaN elsewhere)."""
    xs = [np.asarray(x, dtype=float).ravel() for x, _ in groups]
    ys = [np.asarray(y, dtype=float).ravel() for _, y in groups]
    x_all = np.concatenate(xs) if xs else np.zeros(0)
    owner = np.concatenate([np.full(x.size, i) for i, x in enumerate(xs)]) if xs else np.zeros(0, int)
    y_all = np.concatenate(ys) if ys else np.zeros(0)
    order = np.argsort(x_all, kind="stable")
    x_sorted = x_all[order]
    out = [x_sorted]
    for i in range(len(groups)):
        y = np.full(x_sorted.shape, np.nan)
        mine = owner[order] == i
        y[mine] = y_all[order][mine]
        out.append(y)
    return tuple(out)


def _finite_pairs(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = np.asarray(z, dtype=complex).ravel()
    z = z[np.isfinite(z)]
    return z.real, z.imag


def s_plane_data(designs: Designs) -> tuple[tuple[np.ndarray, ...], tuple[float, float]]:
    """Closed-loop poles of the state-feedback stabilisers in the s-plane, and a symmetric axis range.

    One y array per :data:`rip_dash.controllers.STATE_FEEDBACK` controller (FSF, LQR), in
    that order, then the imaginary axis.
    """
    groups = [_finite_pairs(getattr(designs, REGISTRY[k].design).poles) for k in STATE_FEEDBACK]
    extent = max([1.0] + [float(np.max(np.abs(np.concatenate(g)))) for g in groups if g[0].size])
    extent = 1.15 * extent
    # the imaginary axis, drawn as a short vertical line at x = 0
    axis = (np.zeros(2), np.array([-extent, extent]))
    return _aligned([*groups, axis]), (-extent, extent)


def locus_data(designs: Designs) -> tuple[np.ndarray, ...]:
    """PID inner-loop root locus, unit circle, poles at the current gain, all loop poles."""
    pid = designs.pid
    theta = np.linspace(0.0, math.pi, 121)
    upper = (np.cos(theta), np.sin(theta))
    lower = (np.cos(theta), -np.sin(theta))
    return _aligned(
        [
            upper,
            lower,
            _finite_pairs(pid.locus_poles),
            _finite_pairs(pid.inner_poles),
            _finite_pairs(pid.closed_loop_poles),
        ]
    )


def bode_data(designs: Designs) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Magnitude and phase of the PID outer loop, each with a margin marker."""
    pid = designs.pid
    w = pid.bode_omega
    mag = pid.bode_mag_db
    phase = pid.bode_phase_deg
    marker_mag = np.full(w.shape, np.nan)
    marker_phase = np.full(w.shape, np.nan)
    if math.isfinite(pid.w_phase_cross):
        i = int(np.argmin(np.abs(w - pid.w_phase_cross)))
        marker_mag[i] = mag[i]
    if math.isfinite(pid.w_gain_cross):
        i = int(np.argmin(np.abs(w - pid.w_gain_cross)))
        marker_phase[i] = phase[i]
    # reference lines: 0 dB and the -180 deg line nearest to the phase curve
    turns = np.round((np.nanmedian(phase) + 180.0) / 360.0) if phase.size else 0.0
    ref_phase = np.full(w.shape, -180.0 + 360.0 * turns)
    return (w, mag, marker_mag, np.zeros_like(w)), (w, phase, marker_phase, ref_phase)
