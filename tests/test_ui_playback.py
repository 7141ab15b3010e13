"""The rig's playback state machine (rip_dash.ui.playback.playback), driven by a fake clock.

:func:`step` is pure, so every transition is checked with plain numbers: no
threads, no viser, no sleeping. Times are seconds on the fake clock.
"""

from __future__ import annotations

import dataclasses

import pytest

from rip_dash.ui.playback import playback as pb
from rip_dash.ui.playback.playback import (
    END_MARGIN,
    HIDE_STILL_AFTER,
    HOLD_LIMIT,
    LEAD,
    LOOP_HOLD,
    QUIET,
    REPLAY_AFTER,
    SCRUB_PERIOD,
    ClipSetting,
    HideStill,
    Mode,
    MoveTimeSlider,
    NewRun,
    Playback,
    PoseStill,
    Seek,
    SendClip,
    ShowPlaying,
    StopClip,
    Tick,
    Toggle,
    step,
)

END = 2.0  # the fake run's last sample [s]
LONG_AGO = -100.0  # a last change far in the past: the user stopped changing things


def idle(last_change: float = LONG_AGO, loop: bool = False, speed: float = 1.0) -> Tick:
    return Tick(idle=True, last_change=last_change, loop=loop, speed=speed)


def playing_at(now: float = 0.0, speed: float = 1.0) -> Playback:
    """A clip of run 1 (END s long) sent at ``now``."""
    state, _ = step(Playback(), NewRun(1, END), now)
    state, actions = step(state, idle(speed=speed), now)
    assert state.mode is Mode.PLAYING and actions[0] == SendClip(0.0, speed)
    return state


def kinds(actions: list) -> list[type]:
    return [type(a) for a in actions]


def test_nothing_happens_before_the_first_run() -> None:
    state, actions = step(Playback(), idle(), 5.0)
    assert state == Playback() and actions == []


def test_first_run_starts_a_clip_at_once_when_idle() -> None:
    state, actions = step(Playback(), NewRun(1, END), 0.0)
    assert state.mode is Mode.CUED and state.still_stale and actions == []
    busy, actions = step(state, Tick(idle=False, last_change=0.0), 0.05)
    assert busy == state and actions == []  # a recompute is pending: wait
    state, actions = step(state, Tick(idle=True, last_change=0.0), 0.1)  # no QUIET needed for a cue
    assert actions == [SendClip(0.0, 1.0), MoveTimeSlider(0.0)]
    assert state.mode is Mode.PLAYING and state.clip is not None
    assert state.clip.started == 0.1 and state.clip_run == 1
    assert state.clip.duration == pytest.approx(END)
    assert not state.still_dirty and not state.still_stale  # SendClip poses the still rig


def test_cue_beyond_the_end_starts_from_zero() -> None:
    state, _ = step(Playback(), NewRun(1, END), 0.0)
    state, _ = step(state, Seek(5.0, play=True), 0.0)
    state, actions = step(state, idle(), 0.0)
    assert actions[0] == SendClip(0.0, 1.0)
    state, _ = step(dataclasses.replace(state, clip=None, mode=Mode.CUED, t=1.2), idle(), 1.0)
    assert state.clip is not None and state.clip.t0 == 1.2


def test_clip_time_follows_lead_and_speed() -> None:
    state = playing_at(0.0, speed=0.5)
    clip = state.clip
    assert clip.time(LEAD) == 0.0 and clip.time(LEAD + 1.0) == pytest.approx(0.5)
    assert clip.duration == pytest.approx(END / 0.5)
    assert clip.time(100.0) == pytest.approx(END)  # rests on its last pose


def test_still_rig_hides_once_after_the_clip_has_loaded() -> None:
    state = playing_at(0.0)
    state, actions = step(state, idle(), HIDE_STILL_AFTER - 0.01)
    assert HideStill() not in actions
    state, actions = step(state, idle(), HIDE_STILL_AFTER)
    assert HideStill() in actions and state.clip.still_hidden
    state, actions = step(state, idle(), HIDE_STILL_AFTER + 0.05)
    assert HideStill() not in actions


def test_time_slider_follows_the_clip_once_per_scrub_period() -> None:
    state = playing_at(0.0)
    moves: list[tuple[float, float]] = []
    for i in range(1, 61):  # 3 s of 50 ms ticks while changes keep coming (so the clip never ends)
        now = 0.05 * i
        state, actions = step(state, idle(last_change=now), now)
        moves += [(now, a.t) for a in actions if isinstance(a, MoveTimeSlider)]
    times = [now for now, _ in moves]
    assert times == pytest.approx([0.05, 0.05 + SCRUB_PERIOD, 0.05 + 2 * SCRUB_PERIOD])
    assert all(t == round(state.clip.time(now), 2) for now, t in moves)


def test_clip_end_waits_for_end_margin_and_quiet() -> None:
    state = playing_at(0.0)
    stops = state.clip.stops_moving
    assert stops == pytest.approx(LEAD + END)
    calm = idle(last_change=stops - 1.0)  # the last change long enough ago: quiet
    early, actions = step(state, calm, stops + END_MARGIN - 0.01)
    assert early.mode is Mode.PLAYING and not any(isinstance(a, StopClip) for a in actions)
    ended, actions = step(state, calm, stops + END_MARGIN)
    assert StopClip(END) in actions and MoveTimeSlider(END) in actions
    assert ended.mode is Mode.ENDED and ended.clip is None and ended.t == END
    assert ended.replay_at == pytest.approx(stops + END_MARGIN + LOOP_HOLD)
    assert ended.playing  # still "playing": the button offers Pause


def test_clip_rests_on_its_last_pose_while_changes_come() -> None:
    state = playing_at(0.0)
    stops = state.clip.stops_moving
    now = stops + END_MARGIN
    busy = Tick(idle=True, last_change=now - QUIET / 2)  # a change just now: not quiet
    state, actions = step(state, busy, now)
    assert state.mode is Mode.PLAYING and not any(isinstance(a, StopClip) for a in actions)
    state, actions = step(state, Tick(idle=False, last_change=now - 10.0), now + 0.05)  # recomputing
    assert state.mode is Mode.PLAYING


def test_clip_hold_limit_ends_it_even_while_changes_come() -> None:
    state = playing_at(0.0)
    stops = state.clip.stops_moving
    now = stops + HOLD_LIMIT - 0.01
    state, actions = step(state, Tick(idle=False, last_change=now), now)
    assert state.mode is Mode.PLAYING
    now = stops + HOLD_LIMIT
    state, actions = step(state, Tick(idle=False, last_change=now), now)
    assert state.mode is Mode.ENDED and StopClip(END) in actions
    assert HOLD_LIMIT < pb.CLIP_HOLD  # before the GLB itself would loop


def test_pause_puts_the_still_rig_where_the_clip_was_and_play_resumes_there() -> None:
    state = playing_at(0.0)
    now = LEAD + 0.8
    paused, actions = step(state, Toggle(), now)
    assert paused.mode is Mode.PAUSED and paused.clip is None
    assert paused.t == pytest.approx(0.8)
    assert actions == [StopClip(pytest.approx(0.8)), MoveTimeSlider(0.8), ShowPlaying(False)]
    # the still rig is dirty and a tick poses it (the player skips a pose that would not move)
    after, actions = step(paused, idle(), now + 0.05)
    assert actions == [PoseStill(pytest.approx(0.8))]
    _, actions = step(after, idle(), now + 0.1)
    assert actions == []  # paused: nothing more
    cued, actions = step(after, Toggle(), now + 1.0)
    assert cued.mode is Mode.CUED and actions == [ShowPlaying(True)]
    resumed, actions = step(cued, idle(), now + 1.05)
    assert actions[0] == SendClip(pytest.approx(0.8), 1.0) and resumed.clip.t0 == pytest.approx(0.8)


def test_play_after_the_end_starts_over() -> None:
    state = playing_at(0.0)
    ended, _ = step(state, idle(), state.clip.stops_moving + END_MARGIN)
    paused, _ = step(ended, Toggle(), 10.0)
    assert paused.mode is Mode.PAUSED and paused.t == END
    cued, _ = step(paused, Toggle(), 11.0)
    assert cued.mode is Mode.CUED and cued.t == 0.0


def test_scrub_stops_the_clip_and_poses_the_still_rig() -> None:
    state = playing_at(0.0)
    scrubbed, actions = step(state, Seek(1.5, play=False), 0.5)
    assert kinds(actions) == [StopClip, MoveTimeSlider, ShowPlaying]
    assert scrubbed.mode is Mode.PAUSED and scrubbed.t == 1.5
    again, actions = step(scrubbed, Seek(-1.0, play=False), 0.6)  # no clip: nothing to stop
    assert again.t == 0.0 and actions == []
    _, actions = step(again, idle(), 0.65)
    assert actions == [PoseStill(0.0)]


def test_restart_while_playing_stops_then_starts_from_zero() -> None:
    state = playing_at(0.0)
    cued, actions = step(state, Seek(0.0, play=True), 1.0)
    assert kinds(actions) == [StopClip, MoveTimeSlider] and cued.mode is Mode.CUED
    state, actions = step(cued, idle(), 1.05)
    assert actions[0] == SendClip(0.0, 1.0) and state.clip.started == 1.05


def test_newer_run_replays_only_after_the_changes_pause() -> None:
    state = playing_at(0.0)
    ended, _ = step(state, idle(), state.clip.stops_moving + END_MARGIN)
    t_change = 10.0
    state, actions = step(ended, NewRun(2, END), t_change)
    assert actions == [] and state.still_stale
    for now in (t_change + 0.05, t_change + REPLAY_AFTER - 0.01):
        _, actions = step(state, idle(last_change=t_change), now)
        assert actions == []  # neither a clip nor a still pose during the changes
    _, actions = step(state, Tick(idle=False, last_change=t_change), t_change + REPLAY_AFTER + 1)
    assert actions == []  # a recompute is pending
    state, actions = step(state, idle(last_change=t_change), t_change + REPLAY_AFTER)
    assert actions[0] == SendClip(0.0, 1.0) and state.clip_run == 2


def test_a_playing_clip_holds_still_while_changes_come_then_the_newer_run_plays() -> None:
    state = playing_at(0.0)
    state, _ = step(state, NewRun(2, 3.0), 0.5)
    shown = state.clip.time(0.55)
    held, actions = step(state, idle(last_change=0.5), 0.55)  # the first tick: the old clip stops there
    assert actions == [StopClip(shown), MoveTimeSlider(round(shown, 2))]
    assert held.mode is Mode.ENDED and held.clip is None and held.t == shown and held.playing
    for now in (0.6, 0.5 + REPLAY_AFTER - 0.01):  # the changes go on: nothing moves, nothing is sent
        held, actions = step(held, idle(last_change=0.5), now)
        assert actions == []
    state, actions = step(held, idle(last_change=0.5), 0.5 + REPLAY_AFTER)
    assert SendClip(0.0, 1.0) in actions and state.clip.run == 2 and state.clip.end == 3.0


def test_a_clip_of_the_newest_run_plays_on_through_changes() -> None:
    # a change whose results have not come yet (no newer run): the clip shown is still current
    state = playing_at(0.0)
    state, actions = step(state, Tick(idle=False, last_change=0.5), 0.6)
    assert state.mode is Mode.PLAYING and not any(isinstance(a, StopClip) for a in actions)


def test_paused_rig_takes_a_newer_run_as_a_still_pose_when_the_changes_pause() -> None:
    state = playing_at(0.0)
    paused, _ = step(state, Seek(1.0, play=False), 0.5)
    paused, _ = step(paused, idle(), 0.55)  # the scrub's pose
    state, _ = step(paused, NewRun(2, END), 1.0)
    _, actions = step(state, idle(last_change=1.0), 1.0 + REPLAY_AFTER - 0.01)
    assert actions == []
    state, actions = step(state, idle(last_change=1.0), 1.0 + REPLAY_AFTER)
    assert actions == [PoseStill(1.0)] and state.mode is Mode.PAUSED


def test_loop_replays_loop_hold_after_the_end() -> None:
    state = playing_at(0.0)
    t_end = state.clip.stops_moving + END_MARGIN
    ended, _ = step(state, idle(loop=True), t_end)
    _, actions = step(ended, idle(loop=True), t_end + LOOP_HOLD - 0.01)
    assert actions == []
    _, actions = step(ended, idle(loop=False), t_end + 100.0)
    assert actions == []  # without loop: the end pose stays
    _, actions = step(ended, idle(last_change=t_end, loop=True), t_end + LOOP_HOLD)
    assert actions == []  # looping also waits for the changes to pause
    state, actions = step(ended, idle(loop=True), t_end + LOOP_HOLD)
    assert actions[0] == SendClip(0.0, 1.0) and state.mode is Mode.PLAYING


def test_clip_setting_restarts_a_playing_clip_from_where_it_is() -> None:
    state = playing_at(0.0)
    now = LEAD + 1.0
    cued, actions = step(state, ClipSetting(), now)
    assert kinds(actions) == [StopClip, MoveTimeSlider] and cued.mode is Mode.CUED
    assert cued.t == pytest.approx(1.0)
    state, actions = step(cued, idle(speed=2.0), now + 0.05)
    assert actions[0] == SendClip(pytest.approx(1.0), 2.0)
    assert state.clip.duration == pytest.approx((END - 1.0) / 2.0)


def test_clip_setting_when_still_reposes_it() -> None:
    state = playing_at(0.0)
    paused, _ = step(state, Seek(1.0, play=False), 0.5)
    paused, _ = step(paused, idle(), 0.55)
    state, actions = step(paused, ClipSetting(), 0.6)
    assert actions == [] and state.still_dirty
    _, actions = step(state, idle(), 0.65)
    assert actions == [PoseStill(1.0)]


def test_step_is_pure() -> None:
    state = playing_at(0.0)
    before = dataclasses.replace(state)
    a = step(state, Toggle(), 1.0)
    b = step(state, Toggle(), 1.0)
    assert a == b and state == before
    with pytest.raises(TypeError):
        step(state, "tick", 1.0)  # type: ignore[arg-type]
