"""The Rig tab's fit run: its Fit and Cancel buttons, progress bar and status line.

:class:`FitPanel` keeps the book of one fit at a time: it starts the fit on its own thread
(:class:`rip_dash.ui.rig.fit_job.FitJob`), cancels it (Cancel, a new fit, a new recording), stops
it when the tab goes, and turns the fit's reports into the progress bar and the status line.
What the fit is of (the recording, the ticked parameters, the plant) and what its result shows
(the overlay, the table, Use and Export) belong to its owner, :class:`rip_dash.ui.rig.rig_view.RigView`,
which builds the panel where the buttons go, wires their clicks and is told of a result by
``on_done``.

Every report names its :class:`~rip_dash.ui.rig.fit_job.FitRun`; the panel acts on a report only
if its run is still the one in flight, checked under ``lock``, so the reports of a fit since
cancelled or replaced are ignored even if they were already on their way. Pass the owner's
lock, so that the owner's state and the run in flight change together.

The methods the owner calls (:meth:`~FitPanel.start`, :meth:`~FitPanel.cancel`,
:meth:`~FitPanel.ready`, :meth:`~FitPanel.say`) only buffer their messages, for the owner to
flush once it has released its lock; the fit's own reports flush themselves.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from typing import Any

import viser

from rip_dash.identify import FitProgress, Identification, identify
from rip_dash.plant.params import PlantParams
from rip_dash.recording import Recording
from rip_dash.ui.results.results_view import SentCache
from rip_dash.ui.rig import rig_texts as tx
from rip_dash.ui.rig.fit_job import JOIN_TIMEOUT, FitJob, FitRun

__all__ = ["FitPanel"]


class FitPanel:
    """One fit at a time: its buttons, progress bar and status line (build it where they go).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build the Fit and Cancel buttons (both disabled), the progress bar and the
        status line, in that order.
    cache : SentCache
        The page's writer.
    on_done : callable
        ``on_done(run, Identification)``: the run in flight has ended with a result; called on
        the fit's thread under ``lock``, after the panel's own widgets are written and while
        :attr:`running` is still ``run``.
    lock : context manager, optional
        Held while the run in flight changes and while a report is applied (re-entrant if the
        owner calls the panel under it, as :class:`~rip_dash.ui.rig.rig_view.RigView` does); the
        panel's own :func:`threading.RLock` if not given.
    flush : callable
        Send buffered messages now (after each report of the fit).
    fit : callable
        The engine, :func:`rip_dash.identify.identify` (tests may inject another).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        cache: SentCache,
        *,
        on_done: Callable[[FitRun, Identification], None],
        lock: AbstractContextManager[Any] | None = None,
        flush: Callable[[], None] = lambda: None,
        fit: Callable[..., Identification] = identify,
    ) -> None:
        self._cache, self._flush, self._on_result = cache, flush, on_done
        self._lock = lock if lock is not None else threading.RLock()
        self._run: FitRun | None = None  # the fit in flight
        self._last: FitRun | None = None  # the fit started last
        #: the fit's thread, one at a time
        self.job = FitJob(
            on_progress=self._on_progress, on_done=self._on_done, on_error=self._on_error, fit=fit
        )
        self.fit_button = gui.add_button("Fit", disabled=True)  #: the owner wires its click
        self.cancel_button = gui.add_button("Cancel", disabled=True)  #: the owner wires its click
        self.progress = gui.add_progress_bar(0.0)
        self.status = gui.add_markdown("")  #: the fit's status line: iteration, cost, time

    # ------------------------------------------------------------------ public seams
    @property
    def running(self) -> FitRun | None:
        """The fit in flight (started, neither cancelled nor ended with its result shown), or None."""
        return self._run

    @property
    def last(self) -> FitRun | None:
        """The fit started last (perhaps ended or cancelled since), or None."""
        return self._last

    def say(self, message: str) -> None:
        """Write ``message`` (markdown) into the status line."""
        self._cache.put(self.status, "content", message)

    def ready(self, message: str) -> None:
        """Something to fit has arrived: Fit enabled, an empty progress bar, ``message`` as status."""
        with self._lock:
            put = self._cache.put
            put(self.status, "content", message)
            put(self.progress, "value", 0.0)
            put(self.fit_button, "disabled", False)

    def start(
        self,
        recording: Recording,
        names: Sequence[str],
        base: PlantParams,
        *,
        model: str = "paper",
        label: str = "",
    ) -> FitRun | None:
        """Cancel the fit in flight and start fitting ``names`` of ``base`` to ``recording``.

        Parameters
        ----------
        recording : Recording
            What to fit to.
        names : sequence of str
            The parameters to fit (checked by the caller: :func:`rip_dash.identify.check_fit_names`).
        base : PlantParams
            The start point, and the values of the parameters not fitted.
        model : str
            The plant model (:func:`rip_dash.identify.identify`'s ``model``).
        label : str
            What ``base`` is called (a preset name), for the status line.

        Returns
        -------
        FitRun or None
            The new run, or None after :meth:`stop`.
        """
        with self._lock:
            self.cancel(None)
            run = self.job.start(recording, names, base, model=model)
            if run is None:  # stopped
                return None
            self._run = self._last = run
            put = self._cache.put
            put(self.progress, "value", 0.0)
            put(self.progress, "animated", True)
            put(self.status, "content", f"⏳ fitting {', '.join(run.names)} from {tx.escape(label)}…")
            put(self.fit_button, "disabled", True)
            put(self.cancel_button, "disabled", False)
        return run

    def cancel(self, why: str | None = "cancelled") -> bool:
        """Cancel the fit in flight; True if there was one.

        ``why`` goes to the status line as "■ the fit was stopped: why"; None leaves it as it is
        (a new fit is about to write it).
        """
        with self._lock:
            run, self._run = self._run, None
            if run is None:
                return False
            run.cancelled.set()
            self.job.cancel()
            self._ended(0.0, None if why is None else f"■ the fit was stopped: {why}")
        return True

    def wait(self, timeout: float = 60.0) -> bool:
        """Wait up to ``timeout`` [s] for the fit started last to end, its result shown; True if it has."""
        run = self._last
        return run is None or self.job.wait(run, timeout)

    def stop(self, timeout: float = JOIN_TIMEOUT) -> None:
        """The tab has gone: cancel the fit in flight, start no more, and wait up to ``timeout`` [s]
        for its thread to end (call it without holding ``lock``: the thread may be waiting for it)."""
        with self._lock:
            self._run = None
        self.job.stop(timeout)

    # ------------------------------------------------------------------ the fit's reports
    def _on_progress(self, run: FitRun, p: FitProgress) -> None:
        with self._lock:
            if run is not self._run:
                return
            self._cache.put(self.progress, "value", tx.fit_percent(p.iteration))
            self._cache.put(self.status, "content", tx.progress_markdown(run.names, p))
        self._flush()

    def _on_done(self, run: FitRun, res: Identification) -> None:
        with self._lock:
            if run is not self._run:
                return
            self._ended(100.0, f"✔ fitted in {res.iterations} iterations: {tx.escape(res.message)}")
            self._on_result(run, res)
            self._run = None  # last: a fit is running until its result is in place
        self._flush()

    def _on_error(self, run: FitRun, message: str) -> None:
        with self._lock:
            if run is not self._run:
                return
            self._run = None
            self._ended(0.0, f"✖ the fit failed: {tx.escape(message)}")
        self._flush()

    def _ended(self, progress: float, status: str | None) -> None:
        """The widgets once a fit has ended: the bar at ``progress`` [%], Fit offered again."""
        put = self._cache.put
        put(self.progress, "animated", False)
        put(self.progress, "value", progress)
        if status is not None:
            put(self.status, "content", status)
        put(self.fit_button, "disabled", False)
        put(self.cancel_button, "disabled", True)
