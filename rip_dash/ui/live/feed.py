"""The Live rig tab's telemetry store: the last seconds of the rig, filled by the link's thread.

:class:`TelemetryFeed` keeps the last :data:`HISTORY` samples of telemetry in preallocated ring
arrays (time on the device's clock [s], theta and alpha [rad], the applied voltage [V], mode and
fault bits), pushed one at a time from :class:`~rip_dash.link.client.RigLink`'s reader thread
(up to 1 kHz: :meth:`TelemetryFeed.push` only copies six numbers under a lock) and read by the
page's refresh thread (:meth:`TelemetryFeed.window`, :meth:`TelemetryFeed.latest`).

A *capture* collects every sample pushed between :meth:`TelemetryFeed.start_capture` and
:meth:`TelemetryFeed.end_capture` as a :class:`~rip_dash.recording.Recording` (an identification
experiment straight into the Rig tab; the state after a gain update for the simulation drawn
beside it). No viser here: the tests drive it with plain numbers.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from rip_dash.recording import Recording

__all__ = ["HISTORY", "MAX_CAPTURE", "Sample", "TelemetryFeed", "Window"]

#: Samples kept for the strip charts (30 s at 1 kHz).
HISTORY = 30_000
#: Most samples one capture holds (10 minutes at 1 kHz); beyond it a capture stops growing.
MAX_CAPTURE = 600_000


@dataclass(frozen=True, slots=True)
class Sample:
    """One telemetry sample as the tab shows it.

    Attributes
    ----------
    t : float
        Device clock [s].
    theta, alpha : float
        Arm and pendulum angles [rad] (alpha = 0 upright).
    volts : float
        Voltage applied from this sample on [V].
    mode, faults : int
        :class:`~rip_dash.link.protocol.LinkMode` and :class:`~rip_dash.link.protocol.Fault` bits.
    """

    t: float
    theta: float
    alpha: float
    volts: float
    mode: int
    faults: int


@dataclass(frozen=True)
class Window:
    """The last samples, oldest first: arrays of equal length (``t`` [s], angles [rad], ``volts`` [V])."""

    t: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    volts: np.ndarray
    mode: np.ndarray

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)


def _sample(telemetry: Any) -> Sample:
    """A :class:`Sample` from a link's telemetry (attributes ``t, theta, alpha, volts, mode, faults``)."""
    return Sample(
        float(telemetry.t),
        float(telemetry.theta),
        float(telemetry.alpha),
        float(telemetry.volts),
        int(telemetry.mode),
        int(telemetry.faults),
    )


class TelemetryFeed:
    """The last :data:`HISTORY` telemetry samples, and at most one capture in progress.

    Parameters
    ----------
    history : int
        Samples kept, >= 2.
    """

    def __init__(self, history: int = HISTORY) -> None:
        if history < 2:
            raise ValueError(f"history must be at least 2 samples, not {history}")
        self._n = int(history)
        self._data = np.zeros((5, self._n))  # t, theta, alpha, volts, mode
        self._count = 0  # samples pushed since the last clear
        self._lock = threading.Lock()
        self._latest: Sample | None = None
        self._capture: list[tuple[float, float, float, float]] | None = None
        self._wrap = 0.0  # the device clock is u32 microseconds: 4295 s, then 0 again
        self._last_raw = -math.inf
        self.pushed = 0  #: samples pushed in all

    # ------------------------------------------------------------------ the link's thread
    def push(self, telemetry: Any) -> None:
        """Append one telemetry sample (the link's subscriber callback; cheap, never raises on data)."""
        s = _sample(telemetry)
        with self._lock:
            if s.t < self._last_raw - 1000.0:  # the u32 µs clock wrapped (a reset restarts the plot)
                self._wrap += 2.0**32 * 1e-6
            self._last_raw = s.t
            t = s.t + self._wrap
            i = self._count % self._n
            self._data[:, i] = (t, s.theta, s.alpha, s.volts, s.mode)
            self._count += 1
            self.pushed += 1
            self._latest = Sample(t, s.theta, s.alpha, s.volts, s.mode, s.faults)
            if self._capture is not None and len(self._capture) < MAX_CAPTURE:
                self._capture.append((t, s.theta, s.alpha, s.volts))

    # ------------------------------------------------------------------ readers
    def latest(self) -> Sample | None:
        """The newest sample (its ``t`` on the unwrapped clock), or None before the first."""
        with self._lock:
            return self._latest

    def window(self, seconds: float) -> Window:
        """The samples of the last ``seconds`` [s] of device time, oldest first."""
        with self._lock:
            m = min(self._count, self._n)
            if m == 0:
                empty = np.zeros(0)
                return Window(empty, empty, empty, empty, empty)
            end = self._count % self._n
            idx = (np.arange(end - m, end)) % self._n
            data = self._data[:, idx]
        t = data[0]
        k = int(np.searchsorted(t, t[-1] - seconds, side="left"))
        return Window(*(np.array(row[k:]) for row in data))

    def clear(self) -> None:
        """Forget every sample (a new connection starts a new plot)."""
        with self._lock:
            self._count = 0
            self._latest = None
            self._wrap, self._last_raw = 0.0, -math.inf

    # ------------------------------------------------------------------ captures
    @property
    def capturing(self) -> bool:
        """True while a capture is collecting."""
        with self._lock:
            return self._capture is not None

    def start_capture(self) -> None:
        """Start collecting every sample pushed from now on (a capture in progress is dropped)."""
        with self._lock:
            self._capture = []

    def captured(self) -> int:
        """Samples in the capture in progress (0 without one)."""
        with self._lock:
            return 0 if self._capture is None else len(self._capture)

    def drop_capture(self) -> None:
        """End the capture in progress, if any, keeping nothing."""
        with self._lock:
            self._capture = None

    def end_capture(self, name: str = "live rig") -> Recording:
        """End the capture: its samples as a :class:`~rip_dash.recording.Recording` named ``name``.

        Time starts at 0 with the capture's first sample; a sample whose time does not increase
        (a repeated frame) is left out.

        Raises
        ------
        RecordingError
            Too few samples (:data:`rip_dash.recording.MIN_ROWS`), or none captured.
        """
        with self._lock:
            rows, self._capture = self._capture or [], None
        data = np.array(rows, dtype=float).reshape(-1, 4)
        if data.shape[0]:
            keep = np.ones(data.shape[0], dtype=bool)
            keep[1:] = data[1:, 0] > np.maximum.accumulate(data[:-1, 0])
            data = data[keep]
            data[:, 0] -= data[0, 0]
        return Recording(data[:, 0], data[:, 1], data[:, 2], data[:, 3], name=name)
