"""The Playback folder and the player that directs the 3D rig.

:class:`PlaybackPanel` builds the folder's widgets. :class:`Player` owns the
rig's :class:`~rip_dash.ui.playback.playback.Playback` state: every event (a button,
the time slider, a new run, the clock's tick every :data:`TICK`: one
:class:`~rip_dash.ui.playback.clock.Clock` thread ticks every player of the process) goes through
the pure :func:`~rip_dash.ui.playback.playback.step`, and the player carries out the
actions it returns on the :class:`~rip_dash.ui.playback.scene.Rig`. Scene messages are
therefore rare, and the browser never has to render a frame before it can
show new gains and plots.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import numpy as np
import viser

from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimResult
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.playback import playback as pb
from rip_dash.ui.playback.clock import Clock
from rip_dash.ui.playback.scene import MODE_COLORS, TRAIL_POINTS, TRAIL_SPAN, Rig, clip_glb, tip_positions

__all__ = ["PLAYBACK_BUTTONS", "STILL_TOLERANCE", "TICK", "PlaybackPanel", "Player"]

log = logging.getLogger("rip_dash.ui")

TICK = 0.05  # period of the players' clock [s]
STILL_TOLERANCE = 2e-3  # still-rig moves below this [rad] (and trail moves below this x L) are not sent
MAX_TICK_FAILURES = 20  # distinct tick failures logged at WARNING; repeats and any beyond at DEBUG

#: The playback buttons: stable action id -> label. The first one reads "Play" while paused.
PLAYBACK_BUTTONS: dict[str, str] = {
    "pause": "Pause",
    "restart": "Restart",
    "tap": "Tap pendulum",
    "clear_tap": "Clear tap",
}
_PLAY_LABEL = "Play"


#: The controller whose run the rig plays until another is chosen.
ANIMATED = "lqr"

#: The one clock of every player in this process (issue 14: not a thread per tab).
CLOCK = Clock(TICK, name="rip-dash-player")


class PlaybackPanel:
    """The widgets of the Playback folder (build it inside the folder).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build.
    duration : float
        Initial simulated time [s] (the time slider's range).
    on_button : callable
        ``on_button(action_id, event)`` for a click on a playback button
        (ids of :data:`PLAYBACK_BUTTONS`).
    """

    def __init__(self, gui: viser.GuiApi, duration: float, on_button: Callable[[str, Any], None]) -> None:
        self.buttons = gui.add_button_group("playback", tuple(PLAYBACK_BUTTONS.values()))
        ids = {label: key for key, label in PLAYBACK_BUTTONS.items()} | {_PLAY_LABEL: "pause"}
        self.buttons.on_click(lambda e: on_button(ids.get(self.buttons.value, ""), e))
        self.time_slider = gui.add_slider("t [s]", 0.0, float(duration), 0.01, 0.0)
        self.speed = gui.add_slider("speed ×", 0.1, 2.0, 0.05, 1.0, hint="Playback speed (1 = real time).")
        self.animate = gui.add_dropdown(
            "animate",
            tuple(CONTROLLERS.values()),
            initial_value=CONTROLLERS[ANIMATED],
            hint="Which run the 3D rig plays.",
        )
        self.trail = gui.add_checkbox("tip trail", True)
        self.loop = gui.add_checkbox(
            "loop",
            False,
            hint="Replay the run forever. Off: it plays once, and again after you change something.",
        )
        swatches = " &nbsp; ".join(  # swing-up, balance, off: the rig's own colours
            f'<span style="color:#{bytes(MODE_COLORS[m]).hex()}">■ {Rig.mode_text(m)}</span>'
            for m in (1, 2, 0)
        )
        gui.add_html(f'<div style="font-size:0.8em;padding:0 0.75em 0.5em">Pendulum colour: {swatches}</div>')

    @property
    def animated_key(self) -> str:
        """Key of the controller chosen in ``animate`` (``"lqr"`` ...)."""
        return next((k for k, v in CONTROLLERS.items() if v == self.animate.value), ANIMATED)


class Player:
    """Directs the rig: applies the playback state machine's actions, ticked by :data:`CLOCK`.

    Parameters
    ----------
    rig : Rig
        The 3D rig.
    controls : PlaybackPanel
        The Playback folder (speed, trail, loop, animate, time slider, buttons).
    idle : callable
        True when no recompute is pending or running.
    last_change : callable
        ``time.perf_counter()`` of the latest change the user made [s].
    plant : callable
        The plant of the shown results (the rig's ``r`` and ``L``).
    atomic, flush : callable
        Group scene messages; send buffered messages now.
    """

    def __init__(
        self,
        rig: Rig,
        controls: PlaybackPanel,
        *,
        idle: Callable[[], bool],
        last_change: Callable[[], float],
        plant: Callable[[], PlantParams],
        atomic: Callable[[], AbstractContextManager[Any]] = nullcontext,
        flush: Callable[[], None] = lambda: None,
    ) -> None:
        self.rig = rig
        self.controls = controls
        self._idle, self._last_change, self._plant = idle, last_change, plant
        self._atomic, self._flush = atomic, flush
        self._lock = threading.RLock()
        self._state = pb.Playback()
        self._runs: dict[str, SimResult] = {}
        self._runs_plant: PlantParams | None = None  # the plant of _runs when not the session's
        self.run: SimResult | None = None  #: the run the rig shows
        self.run_plant: PlantParams | None = None  #: the plant of that run (the rig's lengths)
        self._tips = np.zeros((0, 3))
        self._version = 0
        self._still_shown: tuple[float, float, int, str, np.ndarray] | None = None
        self._label = ""
        self._max_time = float(controls.time_slider.max)
        self.clips = 0  #: clips sent
        self.still_poses = 0  #: still-rig poses sent
        self.last_scene_message = 0.0  #: ``time.perf_counter()`` of the latest scene message [s]
        self._stopped = threading.Event()
        self._held = False  # the Live rig tab drives the still rig (hold)
        self._tick_failures: set[str] = set()  # failures already logged at WARNING
        controls.time_slider.on_update(self._on_scrub)
        controls.speed.on_update(lambda _: self.handle(pb.ClipSetting()))
        controls.trail.on_update(lambda _: self.handle(pb.ClipSetting()))
        controls.animate.on_update(lambda _: self._on_animate())
        CLOCK.join(self)

    # ------------------------------------------------------------------ public
    @property
    def state(self) -> pb.Playback:
        """The current playback state."""
        return self._state

    @property
    def playback_time(self) -> float:
        """Simulated time the rig shows now [s]."""
        return self._state.time(time.perf_counter())

    def handle(self, event: pb.Event) -> None:
        """Feed one event to the state machine and carry out its actions now."""
        with self._lock:
            if self._stopped.is_set() or self._held:
                return
            state, actions = pb.step(self._state, event, time.perf_counter())
            self._apply(actions)
            self._state = state  # once carried out (a failed action is retried at the next tick)
        if actions:  # a flush wakes the server's event loop: 30 idle tabs x 20 ticks/s added up
            self._flush()

    def seek(self, t: float, play: bool) -> None:
        """Show simulated time ``t`` [s]; ``play`` plays from there, else pauses."""
        self.handle(pb.Seek(t, play))

    def follow(self, runs: dict[str, SimResult], plant: PlantParams | None = None) -> None:
        """The runs on screen: the rig shows the one chosen in ``animate``.

        ``plant``: the plant the runs are of, when it is not the session's (a Monte Carlo
        sample's): the rig is drawn to its lengths while they are shown.
        """
        with self._lock:
            self._runs, self._runs_plant = dict(runs), plant
            self._take_run()

    def set_max_time(self, duration: float) -> None:
        """The time slider's range [s] (sent only when it changes)."""
        if duration != self._max_time:
            self._max_time = duration
            self.controls.time_slider.max = duration

    def tick(self) -> None:
        """One tick of the clock (:data:`CLOCK` calls this every :data:`TICK`, by :meth:`clock_tick`)."""
        c = self.controls
        event = pb.Tick(self._idle(), self._last_change(), bool(c.loop.value), float(c.speed.value))
        self.handle(event)

    def hold(self, held: bool) -> None:
        """Hand the still rig to another driver (True: the Live rig tab poses it) or take it back.

        Held, no clip plays, the still rig shows and nothing here moves it; released, the rig
        shows the current run paused where it was.
        """
        with self._lock:
            if held == self._held or self._stopped.is_set():
                return
            self._held = held
            if held:
                with self._atomic():
                    self.rig.stop()
                    self.rig.show_still(True)
                    self.rig.set_trail(np.zeros((0, 3)))
                    self._set_label("live rig")
                self._still_shown = None
            self._label = ""  # the other driver may label the rig: the next pose labels it again
        if not held:
            self.seek(self.playback_time, play=False)
        self._flush()

    @property
    def held(self) -> bool:
        """True while another driver holds the rig (:meth:`hold`)."""
        return self._held

    def stop(self) -> None:
        """Leave the clock (a tick in progress finishes first: it holds the player's lock)."""
        with self._lock:
            self._stopped.set()
        CLOCK.leave(self)

    @property
    def alive(self) -> bool:
        """True while the clock ticks this player."""
        return CLOCK.ticking(self)

    # ------------------------------------------------------------------ callbacks
    def _on_scrub(self, event: Any) -> None:
        if event.client is not None:  # the user moved it (the player's own moves have no client)
            self.seek(float(self.controls.time_slider.value), play=False)

    def _on_animate(self) -> None:
        with self._lock:
            self._take_run()
        self.handle(pb.ClipSetting())  # the new controller's run, from where the old one was, at once

    def _take_run(self) -> None:
        run = self._runs.get(self.controls.animated_key)
        if run is None or run is self.run:
            return
        p = self._runs_plant if self._runs_plant is not None else self._plant()
        if (self.rig.r, self.rig.L) != (p.r, p.L):  # a sample's plant, or back from one
            self.rig.set_lengths(p.r, p.L)
        self.run_plant, self.run = p, run  # the plant first: a reader that sees the run sees its plant
        self._tips = tip_positions(run.x[:, 0], run.x[:, 1], p.r, p.L)
        self._version += 1
        end = float(run.t[-1]) if run.t.size else 0.0
        self._state, _ = pb.step(
            self._state, pb.NewRun(self._version, end), time.perf_counter()
        )  # no actions

    def clock_tick(self) -> None:
        """:meth:`tick`, for the clock: a failure is logged here, never raised into the clock."""
        if self._stopped.is_set():
            return
        try:
            self.tick()
        except Exception as exc:  # a closed connection must not stop the clock noisily
            if not self._stopped.is_set():
                self._log_tick_failure(exc)

    def _log_tick_failure(self, exc: Exception) -> None:
        """WARNING with the traceback the first time a failure is seen, DEBUG when it repeats
        (a persistent failure fails every tick, 20 times a second)."""
        key = f"{type(exc).__qualname__}: {exc}"
        if key in self._tick_failures or len(self._tick_failures) >= MAX_TICK_FAILURES:
            log.debug("playback tick failed again (%s)", key, exc_info=True)
            return
        self._tick_failures.add(key)
        log.warning("playback tick failed (%s); repeats are logged at DEBUG", key, exc_info=True)

    # ------------------------------------------------------------------ actions
    def _apply(self, actions: list[pb.Action]) -> None:
        for action in actions:
            if isinstance(action, pb.SendClip):
                self._send_clip(action)
            elif isinstance(action, pb.StopClip):
                with self._atomic():
                    self._pose_still(action.t)
                    self.rig.show_still(True)
                    self.rig.stop()
                self.last_scene_message = time.perf_counter()
            elif isinstance(action, pb.HideStill):
                with self._atomic():
                    self.rig.show_still(False)
                self.last_scene_message = time.perf_counter()
            elif isinstance(action, pb.PoseStill):
                self._pose_still(action.t)
            elif isinstance(action, pb.MoveTimeSlider):
                self.controls.time_slider.value = action.t
            elif isinstance(action, pb.ShowPlaying):
                options = self.controls.buttons.options
                first = PLAYBACK_BUTTONS["pause"] if action.playing else _PLAY_LABEL
                self.controls.buttons.options = (first, *options[1:])

    def _send_clip(self, action: pb.SendClip) -> None:
        run, p = self.run, self.run_plant
        assert run is not None and p is not None
        trail = bool(self.controls.trail.value)
        glb = clip_glb(  # built once for every tab that plays this run with these options
            run, p.r, p.L, t0=action.t0, speed=action.speed, trail=trail, lead=action.lead, hold=action.hold
        )
        with self._atomic():
            self.rig.stop()
            self._pose_still(action.t0)  # the still rig stands where the clip starts until it has loaded
            self.rig.show_still(True)
            self._set_label(CONTROLLERS.get(run.spec.controller, run.spec.controller))
            self.rig.play(glb)
        self.clips += 1
        self.last_scene_message = time.perf_counter()

    def _pose_still(self, t: float) -> None:
        """Pose the still rig at ``t`` of the current run.

        Sends nothing when the rig would not visibly move (within
        :data:`STILL_TOLERANCE`): a run's end pose hardly changes from one
        setting to the next, and every scene message costs the browser a frame.
        """
        run, tips = self.run, self._tips
        if run is None or not run.t.size:
            return
        k = min(max(round(t / run.spec.dt), 0), run.t.size - 1)
        mode = int(run.mode[k])
        theta, alpha = float(run.x[k, 0]), float(run.x[k, 1])
        trail = np.zeros((0, 3))
        if self.controls.trail.value:
            lo = max(0, k - int(TRAIL_SPAN / run.spec.dt))
            trail = tips[np.unique(np.linspace(lo, k, TRAIL_POINTS).astype(int))]
        name = CONTROLLERS.get(run.spec.controller, run.spec.controller)
        label = f"{name} · {Rig.mode_text(mode)}"
        shown = self._still_shown
        if (
            shown is not None
            and shown[2] == mode
            and shown[3] == label
            and abs(shown[0] - theta) < STILL_TOLERANCE
            and abs(shown[1] - alpha) < STILL_TOLERANCE
            and shown[4].shape == trail.shape
            and (not trail.size or np.abs(shown[4] - trail).max() < STILL_TOLERANCE * self.rig.L)
        ):
            return
        with self._atomic():
            self.rig.set_pose(theta, alpha, mode)
            self._set_label(label)
            self.rig.set_trail(trail)
        self._still_shown = (theta, alpha, mode, label, trail)
        self.still_poses += 1
        self.last_scene_message = time.perf_counter()

    def _set_label(self, label: str) -> None:
        if label != self._label:  # text layout is costly in the browser: only on change
            self._label = label
            self.rig.set_label(label)
