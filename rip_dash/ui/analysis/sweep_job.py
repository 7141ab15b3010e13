"""The dashboard's background sweep: one thread per session view, latest wins, cancellable.

No viser here: a :class:`SweepJob` runs :class:`SweepTask` s on its own thread through
the engine (:func:`rip_dash.sweeps.engine.iter_sweep`) and reports through plain callbacks, so
viser's callback threads only submit or cancel (microseconds) and the recompute worker
(:mod:`rip_dash.ui.web.worker`) keeps running: the compiled sweep loop releases the GIL
(``nogil``), and between chunks the job thread yields it like any Python thread.

Cancelling
----------
:meth:`SweepJob.submit` cancels the task in flight (its ``threading.Event`` is set, and
:func:`~rip_dash.sweeps.engine.iter_sweep` stops at the next chunk boundary, about 50 ms of
work); :meth:`SweepJob.cancel` does the same without a new task (a change of the
dashboard's inputs); :meth:`SweepJob.stop` ends the thread (the browser tab closed). A
cancelled task reports ``on_cancel`` and never ``on_done``, so a stale result is never
shown.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.sweeps.engine import Chunk, Outcomes, Progress, Recipe, iter_sweep

__all__ = ["JOIN_TIMEOUT", "UI_CHUNK", "SweepJob", "SweepTask"]

log = logging.getLogger("rip_dash.ui")

UI_CHUNK = 128  # runs per dashboard chunk: ~25 ms of work on 2 cores, so progress and cancel are prompt
JOIN_TIMEOUT = 2.0  # stop() waits at most this long [s] for the chunk in progress


@dataclass(frozen=True)
class SweepTask:
    """What a view asks the job to do.

    Parameters
    ----------
    build : callable
        ``build() -> Recipe``, called on the job's thread (a Q landscape designs every cell
        here). A :class:`~rip_dash.errors.RipDashError` goes to ``on_error``.
    finish : callable
        ``finish(recipe, outcomes) -> Any``, on the job's thread: the engine's reduction
        (a summary, maps) and the figures; its result goes to ``on_done``.
    on_start : callable, optional
        ``on_start(recipe)``, before the first chunk (the view makes its figures' handles).
    on_progress : callable, optional
        ``on_progress(progress)`` after each chunk.
    on_done, on_cancel, on_error : callable, optional
        The end of the task: its result, nothing, or a one-line message.
    """

    build: Callable[[], Recipe]
    finish: Callable[[Recipe, Outcomes], Any]
    on_start: Callable[[Recipe], None] | None = None
    on_progress: Callable[[Progress], None] | None = None
    on_done: Callable[[Any], None] | None = None
    on_cancel: Callable[[], None] | None = None
    on_error: Callable[[str], None] | None = None


class SweepJob:
    """A thread that runs the latest :class:`SweepTask` (module docstring), started by the first.

    Parameters
    ----------
    name : str
        The thread's name.
    sweep_options : dict, optional
        Options of :func:`rip_dash.sweeps.engine.iter_sweep` (``workers``, ``chunk_size``);
        default chunks of :data:`UI_CHUNK` on every core.
    """

    def __init__(self, name: str = "rip-dash-sweep-job", sweep_options: dict[str, Any] | None = None) -> None:
        self.options = {"chunk_size": UI_CHUNK, **(sweep_options or {})}
        self._cond = threading.Condition()
        self._next: SweepTask | None = None
        self._cancel = threading.Event()  # of the task in flight
        self._busy = False
        self._stopped = False
        self.completed = 0  #: tasks that finished (done)
        self.cancelled = 0  #: tasks cancelled in flight
        self._name = name
        self._thread: threading.Thread | None = None  # started by the first submit: an idle tab has none

    # ------------------------------------------------------------------ public
    def submit(self, task: SweepTask) -> None:
        """Run ``task`` next; the task in flight (if any) is cancelled, a waiting one dropped."""
        with self._cond:
            if self._stopped:
                return
            self._cancel.set()
            dropped, self._next = self._next, task
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self._name, daemon=True)
                self._thread.start()
            self._cond.notify_all()
        if dropped is not None and dropped.on_cancel is not None:
            dropped.on_cancel()

    def cancel(self) -> bool:
        """Cancel the task in flight and any waiting one; True if there was one."""
        with self._cond:
            had = self._busy or self._next is not None
            self._cancel.set()
            dropped, self._next = self._next, None
        if dropped is not None and dropped.on_cancel is not None:
            dropped.on_cancel()
        return had

    @property
    def busy(self) -> bool:
        """True while a task runs or waits."""
        with self._cond:
            return self._busy or self._next is not None

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until no task runs or waits; False if ``timeout`` [s] passed first."""
        with self._cond:
            self._cond.wait_for(lambda: not (self._busy or self._next) or self._stopped, timeout)
            return not (self._busy or self._next)

    def stop(self, timeout: float = JOIN_TIMEOUT) -> None:
        """Cancel everything and end the thread."""
        with self._cond:
            self._stopped = True
            self._next = None
            self._cancel.set()
            self._cond.notify_all()
        thread = self._thread
        if thread is not None and threading.current_thread() is not thread:
            thread.join(timeout)

    @property
    def alive(self) -> bool:
        """True while the thread runs (it starts with the first task)."""
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ thread
    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._next is not None or self._stopped)
                if self._stopped:
                    return
                task, self._next = self._next, None
                self._cancel = cancel = threading.Event()
                self._busy = True
            try:
                self._run(task, cancel)
            except Exception:  # never let the thread die
                log.exception("sweep task failed")
                _call(task.on_error, "internal error in the sweep (see the server log)")
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _run(self, task: SweepTask, cancel: threading.Event) -> None:
        try:
            recipe = task.build()
        except RipDashError as exc:
            _call(task.on_error, str(exc))
            return
        if cancel.is_set():
            self._cancelled(task)
            return
        _call(task.on_start, recipe)
        chunks: list[Chunk] = []
        try:
            for p in iter_sweep(recipe, cancel=cancel, **self.options):
                chunks.append(p.chunk)
                _call(task.on_progress, p)
        except RipDashError as exc:
            _call(task.on_error, str(exc))
            return
        if cancel.is_set() or sum(c.stop - c.start for c in chunks) < len(recipe):
            self._cancelled(task)
            return
        chunks.sort(key=lambda c: c.start)
        result = task.finish(recipe, Outcomes.concatenate([c.outcomes for c in chunks]))
        if cancel.is_set():  # cancelled while finishing: do not show a stale result
            self._cancelled(task)
            return
        self.completed += 1
        _call(task.on_done, result)

    def _cancelled(self, task: SweepTask) -> None:
        self.cancelled += 1
        _call(task.on_cancel)


def _call(fn: Callable[..., Any] | None, *args: Any) -> None:
    if fn is not None:
        fn(*args)
