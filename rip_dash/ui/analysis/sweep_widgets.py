"""The parts every analysis view shares: its link to the session, its Run/progress/message
widgets, and its click box (:mod:`rip_dash.ui.analysis.plot_clicks`).

Threads: the Run button and the click box run on viser's callback threads and do only
light work (read widgets, submit a task, one simulation to play); the sweep, the engine's
reduction and the figures run on the session's :class:`~rip_dash.ui.analysis.sweep_job.SweepJob`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimResult, SimSpec
from rip_dash.sweeps.engine import Progress
from rip_dash.ui.analysis.sweep_job import SweepTask
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.playback.player import Player
from rip_dash.ui.results.state import Results

__all__ = ["SETTLE", "ClickBox", "SessionLink", "SweepPanel", "sweep_spec"]

log = logging.getLogger("rip_dash.ui")

SETTLE = 1.0  # a click box's text is normalised, or its problem shown, after this pause in typing [s]
WAIT_RESULTS = 10.0  # a sweep waits at most this long [s] for the recompute in progress


@dataclass(frozen=True)
class SessionLink:
    """What an analysis view uses of its session.

    Parameters
    ----------
    results : callable
        The latest good results, or None.
    wait_idle : callable
        ``wait_idle(timeout) -> bool``: wait for the recompute in progress.
    apply_values : callable
        Set inputs (displayed units) and recompute, as a reset does.
    player : Player
        The rig's playback.
    flush : callable
        Send buffered messages now.
    """

    results: Callable[[], Results | None]
    wait_idle: Callable[[float], bool]
    apply_values: Callable[[dict[str, Any]], None]
    player: Player
    flush: Callable[[], None] = lambda: None

    def current(self) -> Results:
        """The results of the inputs on screen (after the recompute in progress); for the job thread."""
        self.wait_idle(WAIT_RESULTS)
        res = self.results()
        if res is None:
            raise RipDashError("no results yet: fix the inputs first")
        return res

    def play(self, controller: str, run: SimResult, plant: PlantParams | None = None) -> None:
        """Play ``run`` on the rig from its start (until the next change replaces it).

        ``plant``: the plant of the run when it is not the session's (a Monte Carlo sample):
        the rig is drawn to its lengths meanwhile.
        """
        p = self.player
        p.follow({controller: run}, plant)  # before ``animate``: its callback takes the run from here
        p.controls.animate.value = CONTROLLERS[controller]
        p.seek(0.0, play=True)


def sweep_spec(results: Results) -> SimSpec:
    """The scenario a sweep runs: the dashboard's, without the tap (a tap belongs to one run)."""
    return results.sim.replace(impulse_time=None, impulse=0.0)


class SweepPanel:
    """An analysis view's Run button, progress bar and message line (build inside its tab)."""

    def __init__(self, gui: viser.GuiApi, label: str, on_run: Callable[[], None], flush: Callable[[], None]):
        self.button = gui.add_button(label)
        self.button.on_click(lambda _: on_run())
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.message = gui.add_markdown("")
        self._flush = flush

    def say(self, text: str) -> None:
        self.message.content = text
        self._flush()

    def error(self, text: str) -> None:
        self.say(f"✖ {' '.join(str(text).split())[:300]}")

    def started(self, runs: int) -> None:
        self.progress.value = 0.0
        self.progress.visible = True
        self.say(f"running {runs:,} runs…")

    def advance(self, p: Progress) -> None:
        self.progress.value = round(100.0 * p.fraction, 1)
        self.message.content = f"running: {p.done:,} of {p.total:,} runs"
        self._flush()

    def task(
        self,
        build: Callable[[], Any],
        finish: Callable[[Any, Any], Any],
        on_start: Callable[[Any], None],
        on_done: Callable[[Any], None],
    ) -> SweepTask:
        """A sweep whose progress, cancellation and errors this panel shows."""
        return SweepTask(
            build=build,
            finish=finish,
            on_start=on_start,
            on_progress=self.advance,
            on_done=on_done,
            on_cancel=self.cancelled,
            on_error=self.error,
        )

    def cancelled(self) -> None:
        self.progress.visible = False
        self.say("cancelled (the inputs changed, or a new run started): press the button to run again")


class ClickBox:
    """A text box written by clicks on a figure (:mod:`rip_dash.ui.analysis.plot_clicks`) or typed in.

    Parameters
    ----------
    gui : viser.GuiApi
    label : str
        The box's label: also the name a figure's click meta gives it (unique in the page).
    hint : str
    act : callable
        ``act(text) -> str``: parse the text and act on it; returns the box's normal form.
        Raises a :class:`~rip_dash.errors.RipDashError` for text it does not take.
    say : callable
        Where a problem's one line goes (an empty string clears it).

    Good text acts at once and is rewritten to its normal form after :data:`SETTLE`
    seconds without change (never under the user's fingers); text it does not take (or
    not yet: the user typing) is reported after the same pause, if still unchanged.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        label: str,
        hint: str,
        act: Callable[[str], str],
        say: Callable[[str], None],
    ) -> None:
        self.label = label
        self.handle = gui.add_text(label, "", hint=hint)
        self._act, self._say = act, say
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()
        self.handle.on_update(self._on_update)

    def _later(self, fn: Callable[[], None]) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(SETTLE, fn)
            self._timer.daemon = True
            self._timer.start()

    def _on_update(self, event: Any) -> None:
        if event.client is None:  # our own writes
            return
        self.submit(str(self.handle.value))

    def submit(self, text: str) -> None:
        """Act on ``text`` as if it had been typed (what a click does)."""
        try:
            normal = self._act(text)
        except RipDashError as exc:
            message = f"✖ {self.label}: {' '.join(str(exc).split())[:300]}"

            def report() -> None:
                if str(self.handle.value) == text:
                    self._say(message)

            self._later(report)
            return
        except Exception:  # never an exception into viser
            log.exception("click box %s failed", self.label)
            self._say(f"✖ {self.label}: internal error (see the server log)")
            return

        def normalise() -> None:
            if str(self.handle.value) == text and text != normal:
                self.handle.value = normal  # its callback sees no client: ignored

        self._later(normalise)

    def show(self, text: str) -> None:
        """Write ``text`` into the box from Python (no action)."""
        self.handle.value = text

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
