"""Playback of the 3D rig as a state machine: a pure transition function, no viser, no clock.

A playing run is one animated GLB clip that the browser plays by itself
(:func:`rip_dash.ui.playback.scene.playback_glb`); between clips a *still* rig is
posed from Python. :func:`step` takes the current :class:`Playback`, one
event and the time ``now`` and returns the next :class:`Playback` with the
actions to carry out (send a clip, stop it, pose the still rig, move the time
slider ...). :class:`rip_dash.ui.playback.player.Player` applies those actions to the
rig on its own thread; the tests drive :func:`step` with a fake clock.

Modes
-----
``CUED``
    Playing was asked for (Play, Restart, a tap, a new scenario, the first
    run): a clip starts from ``t`` at the next tick on which no recompute is
    pending.
``PLAYING``
    A clip plays in the browser.
``ENDED``
    The clip reached the end of its run, or was stopped by changes to the inputs;
    the still rig holds the pose it stopped at.
    The rig replays the run once the user stops changing things and a newer
    run is there, or, with ``loop`` on, :data:`LOOP_HOLD` after the end.
``PAUSED``
    Paused or scrubbed by the user: the still rig shows time ``t``.

Scene messages delay the next results in the browser (viser applies queued
messages only when it renders a frame), so the transitions that follow from
new results wait until the changes pause (:data:`QUIET`, :data:`REPLAY_AFTER`);
a clip that ends during a burst of changes keeps resting on its last pose
meanwhile (at most until :data:`HOLD_LIMIT`). A clip of an older run, though,
stops where it is at the first tick after a newer run arrives while the
changes go on (one scene message per burst): the rig holds still until they
pause and then plays the newer run from its start. A playing clip makes the
page render every frame, which on a machine without a GPU (software WebGL)
takes the page's main thread for hundreds of milliseconds a frame, and the
results of each change wait behind it (``benchmarks/bench_latency.py --type``:
the stalls of up to a second were such frames).
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

__all__ = [
    "CLIP_HOLD",
    "END_MARGIN",
    "HIDE_STILL_AFTER",
    "HOLD_LIMIT",
    "LEAD",
    "LOOP_HOLD",
    "QUIET",
    "REPLAY_AFTER",
    "SCRUB_PERIOD",
    "Action",
    "Clip",
    "ClipSetting",
    "Event",
    "HideStill",
    "Mode",
    "MoveTimeSlider",
    "NewRun",
    "Playback",
    "PoseStill",
    "Seek",
    "SendClip",
    "ShowPlaying",
    "StopClip",
    "Tick",
    "Toggle",
    "step",
]

LEAD = 0.25  # a clip rests this long [s] on its first pose before it moves, while the browser loads it
HIDE_STILL_AFTER = 0.15  # the still rig hides this long [s] after its clip was sent (it has loaded)
END_MARGIN = 0.2  # the still rig returns this long [s] after a clip stops moving
CLIP_HOLD = 30.0  # a clip rests on its last pose this long [s]; after that its GLB would loop
HOLD_LIMIT = CLIP_HOLD - 1.0  # a resting clip is replaced by the still rig by then at the latest [s]
QUIET = 0.3  # a clip's end is shown once the changes have paused this long [s]
REPLAY_AFTER = 1.5  # the rig replays a newer run (or loops) this long [s] after the last change
LOOP_HOLD = 1.0  # with loop on, the still rig rests this long [s] on the end before the next clip
SCRUB_PERIOD = 1.0  # the time slider follows a playing clip this often [s] (costly in the browser)


class Mode(enum.Enum):
    """What the rig does (see the module's docstring)."""

    CUED = "cued"
    PLAYING = "playing"
    ENDED = "ended"
    PAUSED = "paused"


@dataclass(frozen=True, slots=True)
class Clip:
    """A clip sent to the browser at ``started`` [s, the caller's clock]."""

    t0: float  # simulated time the clip starts at [s]
    speed: float  # simulated seconds per second
    started: float  # when it was sent [s]
    duration: float  # wall time it moves, after LEAD [s]
    end: float  # simulated time of its run's last sample [s]
    run: int  # version of the run it plays
    still_hidden: bool = False  # HideStill was sent

    def time(self, now: float) -> float:
        """Simulated time the clip shows at ``now`` [s] (estimated: the browser starts it on load)."""
        moving = min(max(now - self.started - LEAD, 0.0), self.duration)
        return self.t0 + moving * self.speed

    @property
    def stops_moving(self) -> float:
        """When the clip reaches its last pose [s]."""
        return self.started + LEAD + self.duration


@dataclass(frozen=True, slots=True)
class Playback:
    """The rig's playback state. ``clip`` is set exactly in mode ``PLAYING``."""

    mode: Mode = Mode.CUED
    t: float = 0.0  # simulated time the still rig shows [s]
    run: int = 0  # version of the run the rig shows; 0 before the first
    end: float = 0.0  # that run's last sample time [s]
    clip: Clip | None = None
    clip_run: int = 0  # version of the run the last clip played
    replay_at: float | None = None  # with loop on: the next clip may start at this time [s]
    still_dirty: bool = False  # the still rig must move at once (seek, new setting)
    still_stale: bool = False  # it shows an older run: re-pose once the changes pause
    next_scrub: float = 0.0  # when the time slider follows the clip next [s]

    @property
    def playing(self) -> bool:
        """True unless paused by the user (the button then offers Pause)."""
        return self.mode is not Mode.PAUSED

    def time(self, now: float) -> float:
        """Simulated time the rig shows at ``now`` [s]."""
        return self.clip.time(now) if self.clip is not None else self.t


# ---------------------------------------------------------------------- events
@dataclass(frozen=True, slots=True)
class Tick:
    """The clock: ``idle`` when no recompute is pending, ``last_change`` the latest request [s]."""

    idle: bool
    last_change: float
    loop: bool = False
    speed: float = 1.0


@dataclass(frozen=True, slots=True)
class NewRun:
    """The rig shows another run (new results, or another controller chosen)."""

    run: int  # its version, larger than any before
    end: float  # its last sample time [s]


@dataclass(frozen=True, slots=True)
class Seek:
    """Show simulated time ``t`` [s]; ``play`` starts a clip from there (else pause)."""

    t: float
    play: bool


@dataclass(frozen=True, slots=True)
class Toggle:
    """The Pause / Play button."""


@dataclass(frozen=True, slots=True)
class ClipSetting:
    """Speed, trail or animated controller changed: a playing clip restarts from where it is."""


Event = Tick | NewRun | Seek | Toggle | ClipSetting


# ---------------------------------------------------------------------- actions
@dataclass(frozen=True, slots=True)
class SendClip:
    """Replace any clip by a clip of the current run from ``t0``; the still rig stands there
    (shown) until the clip has loaded."""

    t0: float
    speed: float
    lead: float = LEAD
    hold: float = CLIP_HOLD


@dataclass(frozen=True, slots=True)
class StopClip:
    """Remove the clip and show the still rig at ``t``, in one batch."""

    t: float


@dataclass(frozen=True, slots=True)
class HideStill:
    """Hide the still rig (its clip has loaded and plays)."""


@dataclass(frozen=True, slots=True)
class PoseStill:
    """Pose the still rig at ``t`` of the current run."""

    t: float


@dataclass(frozen=True, slots=True)
class MoveTimeSlider:
    """Set the time slider to ``t`` [s]."""

    t: float


@dataclass(frozen=True, slots=True)
class ShowPlaying:
    """The button offers Pause (``playing``) or Play."""

    playing: bool


Action = SendClip | StopClip | HideStill | PoseStill | MoveTimeSlider | ShowPlaying


# ---------------------------------------------------------------------- transitions
def step(state: Playback, event: Event, now: float) -> tuple[Playback, list[Action]]:
    """The next state and the actions to carry out, for ``event`` at time ``now`` [s].

    Pure: the same arguments always give the same result, and ``state`` is not changed.
    """
    if isinstance(event, Tick):
        return _tick(state, event, now)
    if isinstance(event, NewRun):
        return dataclasses.replace(state, run=event.run, end=event.end, still_stale=True), []
    if isinstance(event, Seek):
        return _seek(state, event.t, event.play)
    if isinstance(event, Toggle):
        t = state.time(now)
        at_end = state.run > 0 and t >= state.end
        return _seek(state, 0.0 if at_end and not state.playing else t, not state.playing)
    if isinstance(event, ClipSetting):
        if state.clip is not None:
            return _seek(state, state.clip.time(now), True)
        return dataclasses.replace(state, still_dirty=True), []
    raise TypeError(f"not a playback event: {event!r}")


def _seek(state: Playback, t: float, play: bool) -> tuple[Playback, list[Action]]:
    t = max(0.0, t)
    actions: list[Action] = []
    if state.clip is not None:
        actions += [StopClip(t), MoveTimeSlider(round(t, 2))]
    if play != state.playing:
        actions.append(ShowPlaying(play))
    new = dataclasses.replace(
        state,
        mode=Mode.CUED if play else Mode.PAUSED,
        t=t,
        clip=None,
        replay_at=None,
        still_dirty=True,
    )
    return new, actions


def _start(state: Playback, t0: float, speed: float, now: float) -> tuple[Playback, list[Action]]:
    clip = Clip(t0, speed, now, max(0.0, state.end - t0) / speed, state.end, state.run)
    new = dataclasses.replace(
        state,
        mode=Mode.PLAYING,
        t=t0,
        clip=clip,
        clip_run=state.run,
        replay_at=None,
        still_dirty=False,  # SendClip poses the still rig where the clip starts
        still_stale=False,
    )
    return new, [SendClip(t0, speed), MoveTimeSlider(round(t0, 2))]


def _tick(state: Playback, tick: Tick, now: float) -> tuple[Playback, list[Action]]:
    if state.run == 0:  # nothing to show yet
        return state, []
    since = now - tick.last_change
    quiet = tick.idle and since >= QUIET
    settled = tick.idle and since >= REPLAY_AFTER  # the user stopped changing things
    newer = settled and state.run > state.clip_run
    actions: list[Action] = []
    clip = state.clip
    if clip is not None and state.run > clip.run and not settled:  # changes are coming: hold still
        t = clip.time(now)
        state = dataclasses.replace(
            state, mode=Mode.ENDED, t=t, clip=None, replay_at=None, still_dirty=False, still_stale=False
        )
        actions += [StopClip(t), MoveTimeSlider(round(t, 2))]
    elif clip is not None:
        if not clip.still_hidden and now >= clip.started + HIDE_STILL_AFTER:
            clip = dataclasses.replace(clip, still_hidden=True)
            state = dataclasses.replace(state, clip=clip)
            actions.append(HideStill())
        rested = now - clip.stops_moving
        if newer:  # replay the new run from its start
            state, more = _start(state, 0.0, tick.speed, now)
            actions += more
        elif rested >= END_MARGIN and (quiet or rested >= HOLD_LIMIT):
            state = dataclasses.replace(
                state,
                mode=Mode.ENDED,
                t=clip.end,
                clip=None,
                replay_at=now + LOOP_HOLD,
                still_dirty=False,  # StopClip poses the still rig
                still_stale=False,
            )
            actions += [StopClip(clip.end), MoveTimeSlider(round(clip.end, 2))]
        elif now >= state.next_scrub:
            state = dataclasses.replace(state, next_scrub=now + SCRUB_PERIOD)
            actions.append(MoveTimeSlider(round(clip.time(now), 2)))
    elif state.playing and tick.idle:
        looping = tick.loop and state.replay_at is not None and now >= state.replay_at
        if state.mode is Mode.CUED:
            state, more = _start(state, state.t if state.t < state.end else 0.0, tick.speed, now)
            actions += more
        elif newer or (looping and settled):
            state, more = _start(state, 0.0, tick.speed, now)
            actions += more
    if state.clip is None and (state.still_dirty or (state.still_stale and settled)):
        state = dataclasses.replace(state, still_dirty=False, still_stale=False)
        actions.append(PoseStill(state.t))
    return state, actions
