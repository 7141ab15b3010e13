"""The player thread's log: a failed playback tick is seen at the default level, once."""

from __future__ import annotations

import logging
import threading

import pytest
import viser

from rip_dash.ui.playback.player import PlaybackPanel, Player
from rip_dash.ui.playback.scene import Rig


class _FailingClock:
    """``idle()`` for a Player that raises on every tick: ``errors[i]`` from tick ``starts[i]`` on.

    ``reached(n)`` is set once tick ``n`` has raised, so a test waits for ticks, not for time.
    """

    def __init__(self, errors: list[Exception], starts: list[int]) -> None:
        self.errors, self.starts, self.ticks = errors, starts, 0
        self._reached: dict[int, threading.Event] = {}
        self._lock = threading.Lock()

    def reached(self, n: int) -> threading.Event:
        with self._lock:
            return self._reached.setdefault(n, threading.Event())

    def __call__(self) -> bool:
        with self._lock:
            self.ticks += 1
            n = self.ticks
            event = self._reached.get(n)
        if event is not None:
            event.set()
        raise next(e for e, s in zip(reversed(self.errors), reversed(self.starts), strict=True) if n >= s)


def test_a_failing_tick_is_a_warning_once_per_distinct_failure(
    server: viser.ViserServer, designs, caplog: pytest.LogCaptureFixture
) -> None:
    """A tick that raises (here the player's own ``idle`` callable, as a closed connection would
    raise in a send) logs one WARNING with its traceback; the same failure on the next ticks
    logs at DEBUG only, and a different failure is a WARNING again. The thread keeps ticking."""
    clock = _FailingClock([RuntimeError("connection lost"), ValueError("bad pose")], [1, 6])
    marks = {n: clock.reached(n) for n in (5, 10, 12)}
    panel = PlaybackPanel(server.gui, 3.0, lambda *_: None)
    with caplog.at_level(logging.DEBUG, logger="rip_dash.ui"):
        player = Player(
            Rig(server.scene, 0.2, 0.3),
            panel,
            idle=clock,
            last_change=lambda: -1e9,
            plant=lambda: designs.params,
        )
        try:
            assert marks[5].wait(10), "the player stopped ticking after a failure"
            assert marks[10].wait(10) and marks[12].wait(10)
        finally:
            player.stop()
            server.gui.reset()
    # each tick logs once its clock call has raised: the first 11 ticks are logged by now
    ours = [r for r in caplog.records if r.name == "rip_dash.ui" and "playback tick failed" in r.getMessage()]
    warnings = [r for r in ours if r.levelno == logging.WARNING]
    assert [r.getMessage() for r in warnings] == [
        "playback tick failed (RuntimeError: connection lost); repeats are logged at DEBUG",
        "playback tick failed (ValueError: bad pose); repeats are logged at DEBUG",
    ]
    assert all(r.exc_info is not None for r in warnings)  # the traceback says where it failed
    repeats = [r for r in ours if r.levelno == logging.DEBUG]
    assert len(repeats) >= 4 + 5  # ticks 2-5 repeat the first failure, 7-11 the second
    assert {r.getMessage() for r in repeats} == {
        "playback tick failed again (RuntimeError: connection lost)",
        "playback tick failed again (ValueError: bad pose)",
    }
    assert all(r.levelno in (logging.DEBUG, logging.WARNING) for r in ours)


@pytest.mark.parametrize("modes", [(2,), (2, 1, 0), (0, 2, 1, 2)])
def test_exactly_one_pendulum_body_is_visible(server: viser.ViserServer, modes: tuple[int, ...]) -> None:
    """The pendulum is drawn in its mode's colour, one body at a time: a new rig shows the
    balance body only (it once showed body 0 too, grey and green at the same place), and every
    later mode change hides the body it replaces."""
    rig = Rig(server.scene, 0.2, 0.3)
    for mode in modes:
        rig.set_pose(0.1, 0.2, mode)
        assert rig.shown_bodies == tuple(m == mode for m in range(len(rig.shown_bodies)))
    rig.set_lengths(0.25, 0.35)  # redrawn bodies keep the current mode's colour
    assert rig.shown_bodies == tuple(m == modes[-1] for m in range(len(rig.shown_bodies)))
