"""An identification experiment on the live rig, recorded straight into the Rig tab.

:class:`ExperimentJob` runs one experiment on a thread of its own: the voltage sequence
(:func:`experiment_volts`: the ``rig record`` command's own, :mod:`rip_dash.link.experiments`)
is played open loop by the device (:meth:`RigLink.play_open_loop
<rip_dash.link.client.RigLink.play_open_loop>`, which arms it and keeps its buffer filled),
every telemetry sample meanwhile is captured (:class:`~rip_dash.ui.live.feed.TelemetryFeed`),
and when the device is back to ``OFF`` (its buffer played out) the capture goes to ``done`` as a
:class:`~rip_dash.recording.Recording`: the Live rig tab hands it to the Rig tab, which fits it.
No viser here.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from rip_dash.errors import RipDashError
from rip_dash.link.experiments import EXPERIMENTS as _EXPERIMENTS
from rip_dash.link.protocol import LinkMode
from rip_dash.recording import Recording
from rip_dash.ui.live.hub import LiveError, SharedRig

__all__ = ["EXPERIMENTS", "ExperimentJob", "experiment_volts"]

log = logging.getLogger("rip_dash.ui")

#: The experiments offered (the ``rig record --experiment`` choices).
EXPERIMENTS: tuple[str, ...] = tuple(_EXPERIMENTS)
#: Longest experiment the tab plays [s].
MAX_DURATION = 120.0
#: How long after the sequence's end the device may take to return to OFF [s].
END_GRACE = 2.0


def experiment_volts(name: str, amplitude: float, duration: float, ts: float, seed: int = 0) -> np.ndarray:
    """The voltage sequence of experiment ``name`` [V], one per sample of period ``ts`` [s].

    :func:`rip_dash.link.experiments.experiment` (the ``rig record`` command's sequences), with the
    tab's own limit on the duration.

    Raises
    ------
    LiveError
        A duration over :data:`MAX_DURATION`.
    ExperimentError
        An unknown experiment, or an amplitude, duration or period that is not a number > 0.
    """
    from rip_dash.link.experiments import experiment

    if isinstance(duration, int | float) and duration > MAX_DURATION:
        raise LiveError(f"the tab plays experiments of at most {MAX_DURATION:g} s, not {duration:g} s")
    return np.asarray(experiment(name, amplitude, duration, ts, seed), dtype=float)


class ExperimentJob:
    """One experiment on its own thread; ``done(recording)`` or ``failed(message)`` at its end.

    Parameters
    ----------
    rig : SharedRig
        The rig (held by the tab that starts this).
    volts : ndarray
        The sequence [V].
    name : str
        The recording's name (a file name: ``live-steps.csv``).
    done : callable
        ``done(recording)``, on the job's thread.
    failed : callable
        ``failed(message)``, one line, on the job's thread.
    """

    def __init__(
        self,
        rig: SharedRig,
        volts: np.ndarray,
        name: str,
        *,
        done: Callable[[Recording], None],
        failed: Callable[[str], None],
    ) -> None:
        self.rig, self.volts, self.name = rig, np.asarray(volts, dtype=float), name
        self._done, self._failed = done, failed
        self._cancel = threading.Event()
        self.thread = threading.Thread(target=self._run, name="rip-dash-live-experiment", daemon=True)

    def start(self) -> ExperimentJob:
        """Start the thread; returns self."""
        self.thread.start()
        return self

    def cancel(self) -> None:
        """Stop the experiment (STOP: 0 V, the buffer cleared); nothing is recorded."""
        self._cancel.set()

    @property
    def running(self) -> bool:
        """True until the job has ended."""
        return self.thread.is_alive()

    def _run(self) -> None:
        feed, link = self.rig.feed, self.rig.link
        ts = int(self.rig.info.ts_us) * 1e-6
        feed.start_capture()
        try:
            link.play_open_loop(self.volts)
            deadline = time.monotonic() + self.volts.size * ts + END_GRACE
            while not self._cancel.is_set():
                latest = feed.latest()
                played = feed.captured() > self.volts.size
                if played and latest is not None and latest.mode != LinkMode.OPEN_LOOP:
                    break
                if time.monotonic() > deadline:
                    raise LiveError("the rig did not finish the experiment in time")
                time.sleep(0.02)
            if self._cancel.is_set():
                link.stop()
                feed.drop_capture()
                self._failed("experiment cancelled: nothing recorded")
                return
            latest = feed.latest()
            rec = feed.end_capture(self.name)
            if latest is not None and latest.faults:
                self._failed(f"the experiment ended on a fault (bits 0x{latest.faults:02x}); not recorded")
                return
            self._done(rec)
        except RipDashError as exc:
            feed.drop_capture()
            self._failed("experiment stopped: nothing recorded" if self._cancel.is_set() else str(exc))
        except Exception:  # a bug: a line in the page, the traceback in the log
            feed.drop_capture()
            log.exception("Live rig experiment failed")
            self._failed("internal error (see the server log)")
