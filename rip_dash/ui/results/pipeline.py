"""The recompute pipeline of one session: inputs to engine to the page, on the worker's thread.

:class:`Pipeline` owns the session's latest-wins :class:`~rip_dash.ui.web.worker.Worker`.
Each of its cycles reads the latest inputs, runs the engine (``compute``) and publishes in
two steps:

1. the urgent views (status line, gains, response plots) follow every cycle, flushed at
   once, then the rig's playback follows the new runs (scene messages follow the results,
   never precede them);
2. the detail views (Poles & analysis, Table 1: :meth:`ResultsView.show_details
   <rip_dash.ui.results.results_view.ResultsView.show_details>`) follow only a cycle with
   no newer request waiting, that is the last change of a burst. That halves what a drag
   sends and the page's work to apply it (the typing stalls of
   ``benchmarks/bench_latency.py`` were the page's main thread being busy).

Before publishing, a cycle lets the scene go quiet for :data:`POSE_QUIET`: the browser
applies messages in its render loop while scene updates are queued and at once otherwise,
so letting the last scene message drain first gets the gains and plots on screen sooner.
That wait is a wait on the pipeline's stop event with a timeout, so :meth:`Pipeline.stop`
ends it at once; nothing sleeps.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import Any, Protocol

from rip_dash.controllers import STATE_FEEDBACK
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimResult, SimSpec
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.panel.values import specs_from_values
from rip_dash.ui.results import state
from rip_dash.ui.results.history import RunHistory
from rip_dash.ui.results.results_view import ResultsView
from rip_dash.ui.results.state import Results
from rip_dash.ui.web.worker import Worker

__all__ = ["INTERNAL_ERROR", "POSE_QUIET", "Comparison", "Inputs", "Pipeline", "RunFollower", "refused_loop"]

POSE_QUIET = 0.07
"""Results wait until no scene message was sent for this long [s] (see the module's docstring)."""

INTERNAL_ERROR = "internal error while recomputing (see the server log)"
"""The status line when a cycle raised something other than bad input."""


def refused_loop(results: Results) -> str | None:
    """Why the engine refused to simulate a state-feedback controller (FSF, LQR), or None.

    The FSF/LQR loop is what the Sampling and Estimator folders set: an estimator the engine
    cannot design (an observer whose poles alias past Nyquist, an unobservable plant) or a
    delay it cannot carry is bad input, shown as one line with the last good results kept, as
    any other bad value. A PID that cannot take the scenario's delay stays a warning beside
    the other runs (:func:`rip_dash.results.evaluation.compute`).
    """
    for key in STATE_FEEDBACK:
        if key not in results.runs and key in results.problems:
            return results.problems[key]
    return None


class Inputs(Protocol):
    """What the pipeline reads of the control panel."""

    def problem(self) -> str | None:
        """Why the inputs cannot be used now (text that is no value), or None."""

    def values(self) -> dict[str, Any]:
        """The current inputs (displayed units)."""


class RunFollower(Protocol):
    """What the pipeline drives of the rig's playback (:class:`~rip_dash.ui.playback.player.Player`)."""

    last_scene_message: float  #: ``time.perf_counter()`` of the latest scene message [s]

    def follow(self, runs: dict[str, SimResult]) -> None:
        """Show the runs on screen."""

    def set_max_time(self, duration: float) -> None:
        """The time slider's range [s]."""


class Comparison(Protocol):
    """What the pipeline drives of the stored designs (:class:`~rip_dash.ui.compare.ComparePanel`)."""

    def refresh(self, params: PlantParams, sim: SimSpec) -> None:
        """Evaluate the stored designs on this plant and scenario if they (or it) changed."""

    def overlays(self) -> Sequence[Any]:
        """The stored designs' runs to draw over the responses."""


class Pipeline:
    """Inputs to results to the page, one latest-wins cycle at a time.

    Parameters
    ----------
    inputs : Inputs
        The control panel.
    setup : callable
        ``setup() -> (params, tap)``: the session's plant (a preset's, fitted or loaded) and
        the pending tap (``(t [s], rate [rad/s])`` or None), read at the start of each cycle.
    view : ResultsView
        Where results go.
    follower : callable
        ``follower() -> RunFollower``: the rig's playback (looked up at each cycle, so the
        player may be built after the pipeline).
    compute : callable, optional
        ``compute(params, design, sim, tap=...) -> Results``: the engine;
        :func:`rip_dash.ui.results.state.compute` when None, looked up now (patchable).
    flush : callable
        Sends buffered messages now.
    atomic : callable
        Context manager grouping messages (``client.atomic``): each publication's messages go
        out together, waking viser's event loop once instead of once a message.
    quiet : float
        :data:`POSE_QUIET` unless given [s].
    comparison : callable, optional
        ``comparison() -> Comparison`` or None: the stored designs, refreshed in each cycle
        (they evaluate only when they or the plant and scenario changed) and drawn over the responses.

    Attributes
    ----------
    results : Results or None
        The latest good results.
    error : str or None
        The message shown for bad input, if any.
    history : RunHistory
        Good, shown and previous runs.
    worker : Worker
        The recompute thread (:meth:`request` asks it for a cycle).
    """

    def __init__(
        self,
        inputs: Inputs,
        setup: Callable[[], tuple[PlantParams, tuple[float, float] | None]],
        view: ResultsView,
        follower: Callable[[], RunFollower],
        *,
        compute: Callable[..., Results] | None = None,
        flush: Callable[[], None] = lambda: None,
        atomic: Callable[[], AbstractContextManager[Any]] = nullcontext,
        quiet: float = POSE_QUIET,
        comparison: Callable[[], Comparison | None] = lambda: None,
    ) -> None:
        self._inputs, self._setup, self._view, self._follower = inputs, setup, view, follower
        self._compute = compute if compute is not None else state.compute  # looked up now: patchable
        self._flush, self._atomic, self._quiet, self._comparison = flush, atomic, quiet, comparison
        self._stopped = threading.Event()
        self.results: Results | None = None
        self.error: str | None = None
        self.history = RunHistory()
        self._details_shown: Results | None = None  # the results the detail views show
        self.worker = Worker(self.cycle, on_error=lambda _: self.show_error(INTERNAL_ERROR))

    # ------------------------------------------------------------------ public
    def request(self) -> None:
        """Ask for a cycle with the latest inputs (coalesced with any pending one)."""
        self.worker.request()

    def show_error(self, message: str) -> None:
        """The status line says ``message``; the last good results stay on screen."""
        self.error = message
        self._view.show_error(message)
        self._flush()
        self._show_details()  # a burst that ends in an error still leaves the details current

    def cycle(self) -> None:
        """One recompute (the worker's job): read the inputs, run the engine, publish."""
        problem = self._inputs.problem()
        if problem is not None:  # text in a weight box that is not a value
            self.show_error(problem)
            return
        values = self._inputs.values()
        params, tap = self._setup()
        try:
            plant, design, sim = specs_from_values(values, params)
            results = self._compute(plant, design, sim, tap=tap)
        except RipDashError as exc:
            self.show_error(str(exc))
            return
        refused = refused_loop(results)
        if refused is not None:  # bad input to the FSF/LQR loop (its estimator): keep the last good
            self.show_error(refused)
            return
        self.error = None
        comparison = self._comparison()
        if comparison is not None:
            comparison.refresh(plant, sim)
        if self._wait_for_quiet_scene():
            self._publish(results, values, tap, [] if comparison is None else comparison.overlays())

    def stop(self) -> None:
        """End the worker (and a cycle's wait for a quiet scene); nothing more is published."""
        self._stopped.set()
        self.worker.stop()

    # ------------------------------------------------------------------ internals
    def _wait_for_quiet_scene(self) -> bool:
        """Wait until no scene message was sent for :attr:`quiet` [s]; False if stopped meanwhile."""
        since = time.perf_counter() - self._follower().last_scene_message
        wait = min(self._quiet - since, self._quiet)  # a clock oddity never waits longer
        if wait > 0:
            return not self._stopped.wait(wait)
        return not self._stopped.is_set()

    def _publish(
        self,
        results: Results,
        values: Mapping[str, Any],
        tap: tuple[float, float] | None,
        overlays: Sequence[Any] = (),
    ) -> None:
        kept = self.history.record(results.runs, time.monotonic())
        self.results = results
        notes = [f"Showing the last good run for {', '.join(CONTROLLERS[k] for k in kept)}."] if kept else []
        if tap is not None:
            notes.append(f"tap of {tap[1]:g} rad/s at t = {tap[0]:.2f} s")
        visible = {k: r for k, r in self.history.shown.items() if values.get(f"show_{k}", True)}
        previous = {k: r for k, r in self.history.previous.items() if values.get(f"show_{k}", True)}
        follower = self._follower()
        with self._atomic():  # one batch: status, gains, plots and the time slider's range
            self._view.show_main(results, visible, previous, "  \n".join(notes), overlays)
            follower.set_max_time(float(results.sim.duration))
        self._flush()
        follower.follow(self.history.shown)  # scene messages follow the results, never precede them
        self._show_details()  # slower, less urgent views after the flush, once the changes pause

    def _show_details(self) -> None:
        """Bring the detail views up to the latest good results, unless a newer change waits."""
        results = self.results
        if results is None or results is self._details_shown or self.worker.pending:
            return
        with self._atomic():
            self._view.show_details(results)
        self._details_shown = results
        self._flush()
