"""The host's side of the rig link: :class:`RigLink` talks to one device (docs/protocol.md).

A :class:`RigLink` is the session: it owns a :class:`~rip_dash.link.transport.Transport` (the
port, its reader and heartbeat threads, the frames, their seqs, the ACK waits, the counts and
the reconnects), says ``HELLO`` and keeps the device's ``INFO`` as :attr:`RigLink.info`.

Commands (:meth:`~RigLink.arm`, :meth:`~RigLink.send_controller`, ...) wait for the device's
``ACK`` or ``NAK`` (``timeout``, 2 s by default) and raise :class:`LinkError` with one line in
words for a refusal, a silent device or a version mismatch. Telemetry arrives once per sample:
:attr:`~RigLink.latest` holds the last one, :meth:`~RigLink.subscribe` calls a function with
each one on the reader thread, :meth:`~RigLink.recorder` collects them into arrays or a
:class:`rip_dash.recording.Recording`.

If the port goes away (the device was unplugged, the emulator's TCP connection dropped), the
transport reopens it every 0.2 s until :meth:`~RigLink.close`, then the session says ``HELLO``
again. It never re-arms: the device comes back in whatever mode it is in (``OFF``, or ``FAULT``
after its watchdog fired), and arming stays the user's explicit command.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

from rip_dash.link import controller_upload, open_loop
from rip_dash.link.protocol import Fault, Frame, LinkMode, Msg, Nak, pack_body
from rip_dash.link.readings import (
    NAK_WORDS,
    DeviceInfo,
    LinkError,
    LinkRefused,
    LinkStats,
    Telemetry,
    serial_url,
)
from rip_dash.link.recorder import Recorder
from rip_dash.link.transport import HEARTBEAT_S, REOPEN_S, RESEND_S, Transport, Waiter

__all__ = [
    "HEARTBEAT_S",
    "NAK_WORDS",
    "REOPEN_S",
    "RESEND_S",
    "DeviceInfo",
    "LinkError",
    "LinkRefused",
    "LinkStats",
    "Recorder",
    "RigLink",
    "Telemetry",
    "Transport",
    "serial_url",
]


class RigLink:
    """A session with one rig (docs/protocol.md): hello, commands, telemetry, over a transport.

    Parameters
    ----------
    port : str
        A serial device (``/dev/ttyACM0``, ``COM3``), a pty path, ``tcp://HOST:PORT`` or any
        pyserial URL.
    timeout : float
        How long a command waits for its answer [s], > 0 (``HELLO`` included).
    baudrate : int
        Serial speed [bit/s] (a pty, a socket and USB CDC ignore it).

    Raises
    ------
    LinkError
        The port cannot be opened, the device does not answer ``HELLO`` within ``timeout``, or
        it speaks another protocol version.

    Examples
    --------
    >>> with RigLink("tcp://127.0.0.1:5555") as link:  # doctest: +SKIP
    ...     print(link.info.ts, link.latest.alpha)
    """

    def __init__(self, port: str, *, timeout: float = 2.0, baudrate: int = 921600) -> None:
        if not (isinstance(timeout, int | float) and math.isfinite(timeout) and timeout > 0):
            raise LinkError(f"the link's timeout must be a number of seconds > 0, not {timeout!r}")
        self.port = str(port)
        self.timeout = float(timeout)
        self.baudrate = int(baudrate)
        self._cond = threading.Condition()  # telemetry arrivals
        self._subs: list[Callable[[Telemetry], None]] = []
        self._latest: Telemetry | None = None
        self._telemetry = 0
        self._callback_errors = 0
        self._clock = (0, 0)  # (last t_us, wraps) of the device's clock on this connection
        self.info: DeviceInfo | None = None
        self._transport = Transport(
            port,
            timeout=self.timeout,
            baudrate=self.baudrate,
            on_message=self._on_message,
            on_reconnect=self._on_reconnect,
        )
        self._transport.start()
        try:
            self.info = self.hello()
        except BaseException:
            self.close()
            raise

    @property
    def transport(self) -> Transport:
        """The :class:`~rip_dash.link.transport.Transport` this session talks through."""
        return self._transport

    # --- what arrives ---------------------------------------------------------------------------

    def _on_message(self, msg: Msg, fields: dict[str, Any], frame: Frame, now: float) -> None:
        if msg is Msg.TELEMETRY:
            self._on_telemetry(frame, fields, now)
        elif msg is Msg.INFO:
            self.info = DeviceInfo(**{k: v for k, v in fields.items() if k != "reserved"})

    def _on_reconnect(self) -> None:
        """The transport reopened a lost port: a new device clock; HELLO (INFO updates
        :attr:`info`; nothing re-arms)."""
        self._clock = (0, 0)
        self._transport.send(Msg.HELLO)

    def _device_time(self, t_us: int) -> float:
        last, wraps = self._clock
        if t_us < last and last - t_us > 1 << 31:
            wraps += 1
        self._clock = (t_us, wraps)
        return (t_us + (wraps << 32)) * 1e-6

    def _on_telemetry(self, frame: Frame, f: dict[str, Any], now: float) -> None:
        info = self.info
        ct, ca = (info.counts_theta, info.counts_alpha) if info is not None else (4096, 4096)
        tel = Telemetry(
            t=self._device_time(frame.t_us),
            theta=f["theta_counts"] * (2.0 * math.pi / ct),
            alpha=f["alpha_counts"] * (2.0 * math.pi / ca),
            volts=f["volts"],
            mode=_mode(f["mode"]),
            faults=Fault(f["faults"] & 0x0F),
            overruns=f["overruns"],
            ol_left=f["ol_left"],
            ack_seq=f["ack_seq"],
            theta_counts=f["theta_counts"],
            alpha_counts=f["alpha_counts"],
            seq=frame.seq,
            received=now,
        )
        with self._cond:
            self._latest = tel
            self._telemetry += 1
            self._cond.notify_all()
        for callback in list(self._subs):
            try:
                callback(tel)
            except Exception:  # a subscriber's bug must not stop the reader
                self._callback_errors += 1

    # --- requests -------------------------------------------------------------------------------

    def request(
        self,
        msg: Msg,
        body: bytes = b"",
        what: str = "",
        *,
        resend: bool = False,
        done_if: int = 0,
        every: float = RESEND_S,
    ) -> Waiter:
        """Send ``msg`` and wait for its ACK; LinkError on a NAK (its reason in words) or silence.

        The one way a command reaches the device (:mod:`~rip_dash.link.controller_upload` and
        :mod:`~rip_dash.link.open_loop` send theirs through it); returns the ACK's waiter, whose
        ``telemetry_count`` is the telemetry received when it came.

        ``resend``: sent again (a new seq, the same waiter) every :data:`RESEND_S` without an
        answer, for messages a second copy cannot harm (HELLO, DISARM, STOP, CTRL_BEGIN,
        CTRL_PART). ``done_if``: a NAK reason that, answering a *repeated* copy, means the first
        copy arrived and its ACK was lost: ``ARMED`` for ARM, ``SET_BAD`` for CTRL_COMMIT (the
        device takes one commit per set), so those two can be repeated too.
        """
        link = self._transport
        if link.closed:
            raise LinkError(f"the link to {self.port} is closed")
        waiter = Waiter()
        sent = [link.send(msg, body, waiter)]
        again = (lambda: sent.append(link.send(msg, body, waiter))) if resend else None
        answer, fields = link.wait(waiter, what or msg.name, again, every)
        if answer is Msg.NAK:
            reason = fields["reason"]
            if done_if and reason == done_if and fields["of_seq"] != sent[0]:
                return waiter
            words = NAK_WORDS.get(reason, f"reason {reason}")
            raise LinkRefused(f"the rig refused {what or msg.name}: {words}", reason)
        return waiter

    def hello(self) -> DeviceInfo:
        """Say ``HELLO`` (again every :data:`RESEND_S` until INFO comes, up to the timeout); the
        device's :class:`DeviceInfo` (also kept as :attr:`info`)."""
        link = self._transport
        waiter = link.expect(Msg.INFO)
        link.send(Msg.HELLO)
        link.wait(waiter, "HELLO", lambda: link.send(Msg.HELLO))
        assert self.info is not None
        return self.info

    def arm(self) -> None:
        """Arm the loaded controller. LinkError: refused (the reason in words) or no answer."""
        self.request(Msg.ARM, pack_body(Msg.ARM, what=0), "to arm", resend=True, done_if=Nak.ARMED)

    def arm_open_loop(self) -> int:
        """Play the open-loop buffer (see :meth:`play_open_loop`); the telemetry count at the ACK.

        LinkError if refused.
        """
        body = pack_body(Msg.ARM, what=1)
        return self.request(Msg.ARM, body, "to arm open loop", resend=True, done_if=Nak.ARMED).telemetry_count

    def disarm(self) -> None:
        """0 V, faults cleared, buffer cleared, mode OFF (always accepted)."""
        self.request(Msg.DISARM, b"", "DISARM", resend=True)

    def stop(self) -> None:
        """0 V and the open-loop buffer cleared; a latched fault stays (always accepted)."""
        self.request(Msg.STOP, b"", "STOP", resend=True)

    def send_controller(self, spec: Any, *, check: bool = True) -> None:
        """Load the controller of a :class:`~rip_dash.firmware.spec.FirmwareSpec` onto the device.

        In parts, checked against :attr:`info` unless ``check`` is False, committed at a sample
        boundary: :func:`rip_dash.link.controller_upload.send_controller`, which says how.

        Raises
        ------
        LinkError
            The device (or ``check``) refused it: the field that does not match its INFO, named
            with both values; too many states; a malformed set; or no answer.
        """
        controller_upload.send_controller(self, spec, check=check)

    # --- telemetry ------------------------------------------------------------------------------

    @property
    def latest(self) -> Telemetry | None:
        """The last telemetry received (None before the first)."""
        return self._latest

    @property
    def connected(self) -> bool:
        """Whether the port is open (False while a lost port is being reopened)."""
        return self._transport.connected

    def wait_connected(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the port to be open; whether it is."""
        return self._transport.wait_connected(timeout)

    def wait_telemetry(self, after: int | None = None, timeout: float | None = None) -> Telemetry:
        """The first telemetry after the ``after``-th one (default: the next one from now).

        Raises LinkError when none comes within ``timeout`` (default: the link's).
        """
        return self.next_telemetry(self._telemetry if after is None else after, timeout)[0]

    def next_telemetry(self, after: int, timeout: float | None = None) -> tuple[Telemetry, int]:
        """The telemetry after the ``after``-th, and its number (LinkError as :meth:`wait_telemetry`)."""
        timeout = self.timeout if timeout is None else timeout
        with self._cond:
            if not self._cond.wait_for(lambda: self._telemetry > after, timeout):
                raise LinkError(f"no telemetry from the rig at {self.port} within {timeout:g} s")
            assert self._latest is not None
            return self._latest, self._telemetry

    @property
    def telemetry_count(self) -> int:
        """Telemetry frames received so far."""
        return self._telemetry

    def subscribe(self, callback: Callable[[Telemetry], None]) -> None:
        """Call ``callback(telemetry)`` on the reader thread for each frame (keep it short)."""
        self._subs.append(callback)

    def unsubscribe(self, callback: Callable[[Telemetry], None]) -> None:
        """Stop calling ``callback`` (no error if it was not subscribed)."""
        try:
            self._subs.remove(callback)
        except ValueError:
            pass

    @property
    def stats(self) -> LinkStats:
        """The link's counters now (:class:`LinkStats`)."""
        last = self._latest
        return LinkStats(
            telemetry=self._telemetry,
            overruns=last.overruns if last is not None else 0,
            callback_errors=self._callback_errors,
            **self._transport.counts(),
        )

    def rtt_samples(self, clear: bool = False) -> list[float]:
        """The round trips measured [s] (the last 20,000), oldest first; ``clear`` removes them."""
        return self._transport.rtt_samples(clear)

    def recorder(self) -> Recorder:
        """A :class:`Recorder` collecting telemetry from now on (stop it, or use ``with``)."""
        return Recorder(self)

    # --- open loop ------------------------------------------------------------------------------

    def play_open_loop(self, volts: Sequence[float]) -> None:
        """Play ``volts`` [V], one per sample, open loop, and return when the device is done.

        Streamed as the device's buffer empties: :func:`rip_dash.link.open_loop.play_open_loop`,
        which says how.

        Raises
        ------
        LinkError
            Non-finite or empty voltages; the rig armed, not at rest, faulted; the buffer ran dry
            (the host fell behind); a fault during the experiment; no answer.
        """
        open_loop.play_open_loop(self, volts)

    # --- closing --------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the threads and close the port (heartbeats stop: an armed device will fault)."""
        self._transport.close()

    def __enter__(self) -> RigLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _mode(value: int) -> LinkMode | int:
    try:
        return LinkMode(value)
    except ValueError:  # a newer device's mode: shown as its number
        return value
