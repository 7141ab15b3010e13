"""rip_dash.ui.playback.clock: one thread ticks every player, and runs only while it has any."""

from __future__ import annotations

import threading
import time

import pytest

from rip_dash.ui.playback.clock import Clock


class Member:
    def __init__(self) -> None:
        self.ticks = 0
        self.threads: set[str] = set()
        self.reached = threading.Event()

    def clock_tick(self) -> None:
        self.ticks += 1
        self.threads.add(threading.current_thread().name)
        if self.ticks >= 3:
            self.reached.set()


def _clock_threads(name: str) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == name]


def test_one_thread_ticks_every_member_and_ends_after_the_last_leaves() -> None:
    clock = Clock(0.01, name="test-clock")
    a, b = Member(), Member()
    clock.join(a)
    clock.join(b)
    assert clock.ticking(a) and clock.ticking(b) and clock.members == 2
    assert a.reached.wait(5) and b.reached.wait(5)
    assert a.threads == b.threads == {"test-clock"} and len(_clock_threads("test-clock")) == 1
    clock.leave(a)
    assert not clock.ticking(a) and clock.ticking(b)
    time.sleep(0.05)  # a round in progress when it left may still tick it once
    left_at = a.ticks
    time.sleep(0.1)
    assert a.ticks == left_at and b.ticks > left_at  # b goes on, a is ticked no more
    clock.leave(b)
    deadline = time.monotonic() + 5
    while _clock_threads("test-clock") and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _clock_threads("test-clock") == []  # no members, no thread
    c = Member()
    clock.join(c)  # a new member starts it again
    assert c.reached.wait(5)
    clock.leave(c)


def test_period_must_be_positive() -> None:
    with pytest.raises(ValueError, match="positive"):
        Clock(0.0)
