"""Which browser tab holds the rig: the open rig links of this process, shared by port.

One rig, one driver. A tab that connects to a port opens its link
(:class:`~rip_dash.link.client.RigLink`) and *holds* the rig: only it may send a controller,
arm, or play an experiment. Another tab that connects to the same port joins the same link
and *watches*: it sees the same telemetry and statistics, and may press Stop (a Stop anyone
can press is the safe choice), but cannot arm. When the holder leaves (Disconnect, a closed
tab) the rig is disarmed (0 V, faults cleared: nothing runs without a driver) and any watcher
may take it; the link closes with its last tab.

:class:`RigHub` is that registry (:data:`HUB` is the process's own; tests make their own with
a fake opener). It holds no viser and no physics. It is one process's: tabs of other worker
processes (``serve --workers N``) do not share its links (the emulator serves one host at a time,
so a second process's HELLO goes unanswered and its tab says so; a serial device is not locked
against a second process), so a rig is driven from ``serve --workers 1``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.ui.live.feed import TelemetryFeed

__all__ = ["HUB", "LiveError", "RigHub", "Seat", "SharedRig", "open_rig_link"]

log = logging.getLogger("rip_dash.ui")


class LiveError(RipDashError):
    """A Live rig action that cannot be done (not connected, not the holder, a bad port...)."""


def open_rig_link(port: str) -> Any:
    """Open a :class:`~rip_dash.link.client.RigLink` on ``port`` (a LinkError says why not)."""
    from rip_dash.link.client import RigLink

    return RigLink(port)


class Seat:
    """One tab's place at a rig: a token the hub compares by identity.

    Parameters
    ----------
    name : str
        How other tabs call this one ("tab 3"), for their messages.
    """

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return f"Seat({self.name!r})"


class SharedRig:
    """One open rig link and the tabs at it.

    Attributes
    ----------
    port : str
        The port as the tabs asked for it.
    link : RigLink
        The open link (its ``info``: the device's INFO).
    feed : TelemetryFeed
        Its telemetry, one store for every tab at it.
    """

    def __init__(self, port: str, link: Any) -> None:
        self.port, self.link = port, link
        self.feed = TelemetryFeed()
        self.seats: list[Seat] = []
        self.holder: Seat | None = None
        self._lock = threading.RLock()
        link.subscribe(self.feed.push)

    @property
    def info(self) -> Any:
        """The device's INFO (a DeviceInfo)."""
        return self.link.info

    def holds(self, seat: Seat) -> bool:
        """True if ``seat`` holds the rig."""
        with self._lock:
            return self.holder is seat

    def take(self, seat: Seat) -> bool:
        """``seat`` holds the rig if nobody does; True if it holds it now."""
        with self._lock:
            if seat not in self.seats:
                return False
            if self.holder is None:
                self.holder = seat
            return self.holder is seat

    def require(self, seat: Seat) -> None:
        """Raise :class:`LiveError` unless ``seat`` holds the rig."""
        with self._lock:
            holder = self.holder
        if holder is not seat:
            who = "nobody" if holder is None else holder.name
            raise LiveError(f"this tab watches the rig ({who} holds it): only the holder may arm or send")

    def stop(self) -> None:
        """STOP: 0 V now (any tab may)."""
        self.link.stop()


class RigHub:
    """The rig links this process has open, by port, and who holds each.

    Parameters
    ----------
    opener : callable
        ``opener(port) -> RigLink``; raises a RipDashError (LinkError) naming the problem.
    """

    def __init__(self, opener: Callable[[str], Any] = open_rig_link) -> None:
        self._opener = opener
        self._rigs: dict[str, SharedRig] = {}
        self._lock = threading.Lock()

    def join(self, port: str, seat: Seat) -> SharedRig:
        """Join the rig on ``port``, opening its link if no tab has; the first tab holds it.

        Raises
        ------
        LiveError
            An empty port.
        RipDashError
            What the opener raises (no such port, no answer within 2 s, a version mismatch).
        """
        port = port.strip()
        if not port:
            raise LiveError("type the rig's port first (a serial device, a pty, or tcp://HOST:PORT)")
        with self._lock:  # opening takes up to the link's timeout; a second tab waits for it
            rig = self._rigs.get(port)
            if rig is None:
                rig = SharedRig(port, self._opener(port))
                self._rigs[port] = rig
            with rig._lock:
                if seat not in rig.seats:
                    rig.seats.append(seat)
                if rig.holder is None:
                    rig.holder = seat
        return rig

    def leave(self, rig: SharedRig, seat: Seat) -> None:
        """``seat`` leaves ``rig``: a holder's leaving disarms it; the last one closes the link."""
        with self._lock:
            with rig._lock:
                if seat in rig.seats:
                    rig.seats.remove(seat)
                held = rig.holder is seat
                if held:
                    rig.holder = None
                last = not rig.seats
            if last and self._rigs.get(rig.port) is rig:
                del self._rigs[rig.port]
        if held:
            try:
                rig.link.disarm()
            except Exception as exc:  # the link is gone: the device's watchdog stops the rig
                log.info("disarm on leaving %s failed: %s", rig.port, exc)
        if last:
            try:
                rig.link.unsubscribe(rig.feed.push)
                rig.link.close()
            except Exception as exc:  # a closed tab must not fail on a dead link
                log.info("closing the link to %s failed: %s", rig.port, exc)

    def rigs(self) -> dict[str, SharedRig]:
        """The open rigs, by port (a copy)."""
        with self._lock:
            return dict(self._rigs)


#: This process's rigs.
HUB = RigHub()
