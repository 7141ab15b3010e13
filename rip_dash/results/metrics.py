"""Response metrics of the paper's Table 1, for any simulated run.

Definitions (for a signal ``y(t)`` regulated to the reference ``r = 0``)
-----------------------------------------------------------------------
``y_ss``
    Steady-state value: the mean of ``y`` over the last 5 % of the run.
``ss_error``
    Steady-state error ``r - y_ss`` (same unit as ``y``).
``amplitude``
    The size of the transient: for a step-like response (``y`` starts away
    from ``y_ss``, e.g. ``alpha`` released from 5 deg) it is ``y(0) - y_ss``;
    for an excursion that returns (``y`` starts at its final value, e.g.
    ``theta`` while the arm catches the pendulum) it is the peak deviation
    ``y_peak - y_ss``.
``rise_time``
    Time from 10 % to 90 % of the way from ``y(0)`` to ``y_ss`` (step-like),
    or from 10 % to 90 % of the way from ``y_ss`` to the first peak
    (excursion) [s].
``settling_time``
    The last time ``|y - y_ss|`` exceeds 2 % of ``|amplitude|`` [s], measured
    from the start of the response.
``overshoot``
    The largest swing past ``y_ss`` opposite to the initial deviation, as a
    percentage of ``|amplitude|`` (0 when none).

:func:`step_metrics` reproduces the textbook figures of a second-order step
response (``tests/test_metrics.py``). :data:`PAPER_TABLE1` keeps the paper's
printed values so the dashboard can show them side by side; the paper does
not state the initial condition behind them, so they are shown, not matched.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from rip_dash.errors import RipDashError
from rip_dash.sim.angles import wrap_array
from rip_dash.sim.simulate import MODE_BALANCE, SimResult

__all__ = [
    "PAPER_TABLE1",
    "MetricsError",
    "ResponseMetrics",
    "Table1",
    "metric_row",
    "step_metrics",
    "table1",
]


class MetricsError(RipDashError):
    """A signal given to :func:`step_metrics` is malformed."""


#: Kumar & Rao, Table 1 ("comparison of response for pendulum angle"), as printed.
#: Rise and settling times in seconds; overshoot range and steady-state error as
#: printed (units unstated by the paper).
PAPER_TABLE1: dict[str, dict[str, object]] = {
    "fsf": {"rise_time": 0.16, "settling_time": 1.24, "overshoot": "-16.6 to -16.6", "ss_error": -0.004},
    "lqr": {"rise_time": 0.14, "settling_time": 0.39, "overshoot": "2.5 to 0.86", "ss_error": -0.0003},
    "pid": {
        "rise_time": 0.04,
        "settling_time": 0.491,
        "overshoot": "0.00621 to -0.00278",
        "ss_error": -0.0059,
    },
}

SETTLING_BAND = 0.02  # 2 % band
TAIL_FRACTION = 0.05  # the last 5 % of a run define the steady state


@dataclass(frozen=True, slots=True)
class ResponseMetrics:
    """Table-1 metrics of one signal (NaN where undefined)."""

    rise_time: float  # [s]
    settling_time: float  # [s]
    overshoot: float  # [%]
    ss_error: float  # unit of the signal
    peak: float  # largest |y| [unit of the signal]


@dataclass(frozen=True, slots=True)
class Table1:
    """Metrics of one run: alpha and theta (degrees), peak |V| and catch time."""

    alpha: ResponseMetrics
    theta: ResponseMetrics
    peak_voltage: float  # [V]
    catch_time: float  # first sample in balance mode [s] (0 when balanced from the start); NaN if never

    def to_dict(self) -> dict[str, object]:
        return {
            "alpha": asdict(self.alpha),
            "theta": asdict(self.theta),
            "peak_voltage": self.peak_voltage,
            "catch_time": self.catch_time,
        }


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """Time of the first sample where ``y`` reaches ``level`` from below, interpolated."""
    idx = np.nonzero(y >= level)[0]
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    f = (level - y[i - 1]) / (y[i] - y[i - 1])
    return float(t[i - 1] + f * (t[i] - t[i - 1]))


def step_metrics(t: np.ndarray, y: np.ndarray, reference: float = 0.0) -> ResponseMetrics:
    """Rise time, 2 % settling time, overshoot and steady-state error of ``y(t)``.

    See the module docstring for the definitions.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, increasing [s].
    y : array_like, shape (N,)
        The signal.
    reference : float
        The value ``y`` is regulated to.

    Raises
    ------
    MetricsError
        If ``t`` and ``y`` are not numbers of one dimension and the same length.
    """
    try:
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise MetricsError("t and y must be arrays of numbers") from None
    if t.ndim != 1 or t.shape != y.shape:
        raise MetricsError(f"t and y must be 1-D and of one length, got shapes {t.shape} and {y.shape}")
    if t.size < 3:
        nan = math.nan
        return ResponseMetrics(nan, nan, nan, nan, nan)
    n_tail = max(1, int(math.ceil(TAIL_FRACTION * t.size)))
    y_ss = float(np.mean(y[-n_tail:]))
    dev = y - y_ss
    peak_i = int(np.argmax(np.abs(dev)))
    ss_error = float(reference - y_ss)
    peak = float(np.max(np.abs(y)))
    if abs(dev[0]) >= 0.5 * abs(dev[peak_i]):
        # step-like: progress from y(0) (0) to y_ss (1) over the whole run
        amplitude = float(dev[0])
        t_rise, progress = t, (1.0 - dev / amplitude if amplitude != 0 else dev)
    else:
        # excursion: progress from y_ss (0) to the first peak (1)
        amplitude = float(dev[peak_i])
        t_rise, progress = t[: peak_i + 1], dev[: peak_i + 1] / amplitude
    if amplitude == 0:  # a flat signal: nothing rises, nothing to settle
        return ResponseMetrics(math.nan, 0.0, 0.0, ss_error, peak)
    rise = _first_crossing(t_rise, progress, 0.9) - _first_crossing(t_rise, progress, 0.1)
    overshoot = max(0.0, float(np.max(-dev / amplitude))) * 100.0
    outside = np.nonzero(np.abs(dev) > SETTLING_BAND * abs(amplitude))[0]
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] >= t.size - 1:
        settle = math.nan  # never settled within the run
    else:
        settle = float(t[outside[-1] + 1] - t[0])
    return ResponseMetrics(float(rise), settle, overshoot, ss_error, peak)


def table1(result: SimResult) -> Table1:
    """Table-1 metrics of a run, in degrees, over its balance phase.

    For a swing-up run the metrics are taken from the first catch on (the
    balance phase), so they compare the stabilisers, as the paper's table does.
    ``alpha`` is wrapped to (-180, 180] deg (:func:`rip_dash.sim.angles.wrap_array`).
    """
    t = result.t
    bal = np.nonzero(result.mode == MODE_BALANCE)[0]
    catch_time = float(t[bal[0]]) if bal.size else math.nan
    start = 0
    if result.spec.swingup:
        start = int(bal[0]) if bal.size else t.size
    seg = slice(start, None)
    alpha = np.degrees(wrap_array(result.x[seg, 1]))
    theta = np.degrees(result.x[seg, 0])
    ts = t[seg] - (t[start] if start < t.size else 0.0)
    return Table1(
        alpha=step_metrics(ts, alpha),
        theta=step_metrics(ts, theta),
        peak_voltage=float(np.max(np.abs(result.u))) if result.u.size else math.nan,
        catch_time=catch_time,
    )


def metric_row(table: Table1, run: SimResult) -> dict[str, float]:
    """A run's Table 1 as flat names (the lab's ``metrics.<c>``, the stored-design comparison).

    ``alpha_settling`` [s], ``alpha_overshoot`` [%], ...,
    ``theta_settling`` [s], ``peak_V`` [V], ``catch_time`` [s] and ``balanced`` (1 or 0)."""
    row: dict[str, float] = {}
    for signal in ("alpha", "theta"):
        m = getattr(table, signal)
        row[f"{signal}_rise"] = float(m.rise_time)
        row[f"{signal}_settling"] = float(m.settling_time)
        row[f"{signal}_overshoot"] = float(m.overshoot)
        row[f"{signal}_ss_error"] = float(m.ss_error)
        row[f"{signal}_peak"] = float(m.peak)
    row["peak_V"] = float(table.peak_voltage)
    row["catch_time"] = float(table.catch_time)
    row["balanced"] = 1.0 if run.balanced and run.status == "ok" else 0.0
    return row
