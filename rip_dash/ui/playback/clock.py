"""One clock thread for every player of a process, instead of a thread per browser tab.

Each :class:`~rip_dash.ui.playback.player.Player` used to tick on a thread of its own every
:data:`~rip_dash.ui.playback.player.TICK`: a class of 30 tabs kept 30 threads waking 20 times
a second each, 600 wake-ups a second that each had to take the GIL from whatever was building
a new tab's page (issue 14). A :class:`Clock` wakes once a period and ticks its members one
after another. Its thread runs while it has members: it starts with the first and ends, within
a period, after the last has left, so a server with no tabs has no playback thread.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

__all__ = ["Clock", "Ticking"]


class Ticking(Protocol):
    """A member of a :class:`Clock`."""

    def clock_tick(self) -> None:
        """One tick; must not raise (a member logs its own failures)."""


class Clock:
    """Ticks its members every ``period`` [s] on one thread named ``name``.

    Parameters
    ----------
    period : float
        Time between ticks [s]. A round of ticks that overruns it starts the next round at
        once, without catching up on the missed ones.
    name : str
        The thread's name.
    """

    def __init__(self, period: float, name: str = "rip-dash-clock") -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        self.period = period
        self.name = name
        self._members: dict[int, Ticking] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._wake = threading.Event()  # never set: a wait with a timeout, not a sleep

    def join(self, member: Ticking) -> None:
        """Tick ``member`` from the next round on (starts the thread if it is not running)."""
        with self._lock:
            self._members[id(member)] = member
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()

    def leave(self, member: Ticking) -> None:
        """Tick ``member`` no more (a tick of it in progress finishes)."""
        with self._lock:
            self._members.pop(id(member), None)

    def ticking(self, member: Ticking) -> bool:
        """True while ``member`` is ticked."""
        with self._lock:
            return id(member) in self._members and self._thread is not None

    @property
    def members(self) -> int:
        """How many members it ticks."""
        with self._lock:
            return len(self._members)

    def _run(self) -> None:
        due = time.perf_counter()
        while True:
            with self._lock:
                members = list(self._members.values())
                if not members:
                    self._thread = None  # the next join starts another
                    return
            for member in members:
                member.clock_tick()
            due += self.period
            wait = due - time.perf_counter()
            if wait < 0:  # overran: go on at once, without a burst of catch-up rounds
                due, wait = time.perf_counter(), 0.0
            self._wake.wait(wait)
