"""The Rig tab's identification, one at a time on its own thread: no viser here.

:class:`FitJob` runs :func:`rip_dash.identify.identify` on a new thread per fit, never on
viser's callback threads nor on the recompute worker (:mod:`rip_dash.ui.web.worker`): a fit takes
seconds, a recompute must not wait for it. A fit is cancelled by :meth:`FitJob.cancel`, by
starting another, or by :meth:`FitJob.stop` (the tab has gone); the engine polls the
cancel flag before every model run (a few ms), so a cancelled fit ends at once.

Each fit has a :class:`FitRun` token, which :meth:`FitJob.start` returns and the callbacks
receive, so the caller can drop the reports of a fit it has since cancelled or replaced (keep
the run you started, compare under your own lock): the job never holds a lock while it calls
back, so a caller may hold its lock while it calls :meth:`~FitJob.start` or :meth:`~FitJob.cancel`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.identify import FitCancelled, FitProgress, Identification, identify
from rip_dash.plant.params import PlantParams
from rip_dash.recording import Recording

__all__ = ["INTERNAL_FIT_ERROR", "JOIN_TIMEOUT", "FitJob", "FitRun"]

log = logging.getLogger("rip_dash.ui")

JOIN_TIMEOUT = 2.0  # stop() waits at most this long [s] for a cancelled fit to end
INTERNAL_FIT_ERROR = "internal error during the fit (see the server log)"


@dataclass(eq=False)
class FitRun:
    """One fit: what it fits, its cancel flag and its thread."""

    names: tuple[str, ...]
    cancelled: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class FitJob:
    """Runs one identification at a time, each on its own daemon thread.

    Parameters
    ----------
    on_progress : callable
        ``on_progress(run, FitProgress)`` after each iteration (on the fit's thread).
    on_done : callable
        ``on_done(run, Identification)`` when a fit ends (on the fit's thread).
    on_error : callable
        ``on_error(run, message)``: a one-line message for a fit that failed (bad input:
        the engine's message; a bug: :data:`INTERNAL_FIT_ERROR`, traceback in the log).
        A cancelled fit calls nothing.
    fit : callable
        The engine, :func:`rip_dash.identify.identify` (tests may inject another).
    """

    def __init__(
        self,
        *,
        on_progress: Callable[[FitRun, FitProgress], None],
        on_done: Callable[[FitRun, Identification], None],
        on_error: Callable[[FitRun, str], None],
        fit: Callable[..., Identification] = identify,
    ) -> None:
        self._on_progress, self._on_done, self._on_error, self._fit = on_progress, on_done, on_error, fit
        self._lock = threading.Lock()
        self._current: FitRun | None = None
        self._stopped = False

    @property
    def current(self) -> FitRun | None:
        """The fit started last and neither cancelled nor finished, or None."""
        with self._lock:
            return self._current

    @property
    def running(self) -> bool:
        """True while a fit that was not cancelled is running."""
        return self.current is not None

    def start(
        self,
        recording: Recording,
        names: Sequence[str],
        base: PlantParams,
        *,
        model: str = "paper",
        **options: Any,
    ) -> FitRun | None:
        """Cancel any fit in flight and start fitting ``names`` of ``base`` to ``recording``.

        ``options`` go to :func:`rip_dash.identify.identify`. Returns the new run, or None
        after :meth:`stop`.
        """
        run = FitRun(names=tuple(names))
        with self._lock:
            if self._stopped:
                return None
            if self._current is not None:
                self._current.cancelled.set()
            self._current = run
            run.thread = threading.Thread(
                target=self._work,
                args=(run, recording, base, model, options),
                name="rip-dash-fit",
                daemon=True,
            )
            run.thread.start()
        return run

    def cancel(self) -> bool:
        """Cancel the fit in flight; True if there was one."""
        with self._lock:
            run, self._current = self._current, None
        if run is None:
            return False
        run.cancelled.set()
        return True

    def stop(self, timeout: float = JOIN_TIMEOUT) -> None:
        """Cancel the fit in flight, start no more, and wait up to ``timeout`` [s] for it to end."""
        with self._lock:
            self._stopped = True
            run, self._current = self._current, None
        if run is None:
            return
        run.cancelled.set()
        if run.thread is not None and run.thread is not threading.current_thread():
            run.thread.join(timeout)

    def wait(self, run: FitRun, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for ``run``'s thread to end; True if it has."""
        if run.thread is None:
            return True
        run.thread.join(timeout)
        return not run.thread.is_alive()

    # ------------------------------------------------------------------ the thread
    def _finish(self, run: FitRun) -> bool:
        """Forget ``run`` as current; True unless it was cancelled."""
        with self._lock:
            if self._current is run:
                self._current = None
        return not run.cancelled.is_set()

    def _work(
        self, run: FitRun, recording: Recording, base: PlantParams, model: str, options: dict[str, Any]
    ) -> None:
        def progress(p: FitProgress) -> None:
            if not run.cancelled.is_set():
                self._on_progress(run, p)

        try:
            res = self._fit(
                recording,
                run.names,
                base,
                model=model,
                progress=progress,
                cancel=run.cancelled.is_set,
                **options,
            )
        except FitCancelled:
            self._finish(run)
            return
        except RipDashError as exc:
            if self._finish(run):
                _call(self._on_error, run, str(exc))
            return
        except Exception:  # never a dead thread without a word in the page
            log.exception("identification failed")
            if self._finish(run):
                _call(self._on_error, run, INTERNAL_FIT_ERROR)
            return
        if self._finish(run):
            _call(self._on_done, run, res)


def _call(callback: Callable[..., None], *args: Any) -> None:
    """``callback(*args)``; a failure is logged (the fit's thread ends quietly either way)."""
    try:
        callback(*args)
    except Exception:
        log.exception("a fit's callback failed")
