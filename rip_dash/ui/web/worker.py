"""A latest-wins recompute worker: one thread, no queue, no viser.

Widget callbacks only call :meth:`Worker.request`; the worker thread runs the
injected ``job`` whenever a request is pending. ``job`` reads the *latest*
inputs itself when it starts, so a burst of requests made while it runs
collapses into one more run (latest wins; nothing is queued, nothing is lost:
the last run always starts after the last request).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

__all__ = ["Worker"]

log = logging.getLogger("rip_dash.ui")

JOIN_TIMEOUT = 5.0  # stop() waits at most this long [s] for a job in progress


class Worker:
    """Runs ``job`` on its own thread after each burst of requests.

    Parameters
    ----------
    job : callable
        ``job()`` does one recompute, reading the latest inputs itself.
    on_error : callable, optional
        ``on_error(exc)`` is called (on the worker thread) when ``job`` raises;
        the worker logs the traceback and carries on.
    name : str
        Name of the thread.
    clock : callable
        Monotonic clock [s] for :attr:`last_request` (``time.perf_counter``).
    """

    def __init__(
        self,
        job: Callable[[], None],
        *,
        on_error: Callable[[BaseException], None] | None = None,
        name: str = "rip-dash-worker",
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self._job = job
        self._on_error = on_error
        self._clock = clock
        self._cond = threading.Condition()
        self._dirty = False
        self._busy = False
        self._stopped = False
        self.cycles = 0  #: completed runs of ``job``
        self.last_request = -float("inf")  #: clock time of the latest request [s]
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def request(self) -> None:
        """Ask for a run with the latest inputs (coalesced with any pending one)."""
        self.last_request = self._clock()
        with self._cond:
            self._dirty = True
            self._cond.notify_all()

    @property
    def pending(self) -> bool:
        """True when a request is waiting for the next run (a newer input than the running one)."""
        with self._cond:
            return self._dirty

    @property
    def idle(self) -> bool:
        """True when no run is pending or in progress."""
        with self._cond:
            return not (self._dirty or self._busy)

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until no run is pending or in progress; False if ``timeout`` [s] passed first."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (self._dirty or self._busy) and not self._stopped:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return not (self._dirty or self._busy)

    def stop(self, timeout: float = JOIN_TIMEOUT) -> None:
        """End the thread: a run in progress finishes, a pending one is dropped."""
        with self._cond:
            self._stopped = True
            self._dirty = False
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self._stopped

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread.is_alive()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._dirty and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                self._dirty = False
                self._busy = True
            try:
                self._job()
            except Exception as exc:  # never let the worker die
                log.exception("recompute failed")
                if self._on_error is not None:
                    try:
                        self._on_error(exc)
                    except Exception:
                        log.exception("error handler failed")
            finally:
                with self._cond:
                    self._busy = False
                    self.cycles += 1
                    self._cond.notify_all()
