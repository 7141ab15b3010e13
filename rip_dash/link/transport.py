"""The rig link's transport: one port, its threads and its frames (docs/protocol.md).

A :class:`Transport` opens a serial port with pyserial (a device path, a pty, ``socket://H:P`` or
``tcp://H:P``, which it reads as ``socket://H:P``). Once started it runs a reader thread that
decodes every frame and a heartbeat thread that sends ``HEARTBEAT`` every 20 ms while the port
is open (the device's watchdog latches a fault after ``watchdog_ms`` of silence, 100 ms by
default). It numbers the frames it sends (the host's seq), matches each ``ACK`` or ``NAK`` to
the :class:`Waiter` of its seq, measures round trips (a frame sent to the first telemetry whose
``ack_seq`` names it), counts frames, and hands every other message to its owner.

If the port goes away (the device was unplugged, the emulator's TCP connection dropped), the
reader reopens it every 0.2 s until :meth:`~Transport.close`, then calls the owner's
``on_reconnect``. The transport knows no commands: :class:`rip_dash.link.client.RigLink`, the
session, owns one and says what to send.
"""

from __future__ import annotations

import errno
import math
import select
import socket
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from rip_dash.link.protocol import (
    VERSION,
    Frame,
    FrameDecoder,
    Msg,
    ProtocolError,
    encode_frame,
    unpack_body,
)
from rip_dash.link.readings import LinkError, serial_url

__all__ = ["HEARTBEAT_S", "REOPEN_S", "RESEND_S", "Transport", "Waiter"]

#: How often the host sends HEARTBEAT [s] (docs/protocol.md: at least every 20 ms).
HEARTBEAT_S = 0.02
#: How often a lost port is tried again [s].
REOPEN_S = 0.2
#: How long an idempotent command waits for its answer before it is sent again [s] (an answer
#: takes about a millisecond, a commit's up to one sample period).
RESEND_S = 0.05

#: A message handed to the transport's owner: ``(msg, fields, frame, received)``, ``received``
#: the host's ``perf_counter`` when its bytes arrived [s].
OnMessage = Callable[[Msg, dict[str, Any], Frame, float], None]


class Waiter:
    """One answer awaited by a caller: an ACK or NAK to a seq, or a message of a type.

    ``telemetry_count`` is, for an ACK or NAK, the number of ``TELEMETRY`` messages the
    transport had handed to its owner before the answer arrived.
    """

    __slots__ = ("answer", "error", "event", "telemetry_count")

    def __init__(self) -> None:
        self.event = threading.Event()
        self.answer: tuple[Msg, dict[str, Any]] | None = None
        self.error: LinkError | None = None
        self.telemetry_count = 0

    def resolve(self, answer: tuple[Msg, dict[str, Any]] | None, error: LinkError | None = None) -> None:
        """Give the waiter its ``answer`` (``(msg, fields)``) or its ``error``, and wake it."""
        self.answer, self.error = answer, error
        self.event.set()


def _read_some(ser: Any) -> bytes:
    """The bytes that arrived, waiting up to 50 ms for the first (the port is non-blocking).

    ``ser.read(ser.in_waiting or 1)`` reads one byte at a time from a ``socket://`` port
    (pyserial's ``in_waiting`` there is 0 or 1), too slow for 32 kB/s of telemetry; a blocking
    ``read(n)`` waits for all ``n`` bytes or the timeout. So: select on the port, then read all.
    """
    ready, _, _ = select.select([ser.fileno()], [], [], 0.05)
    return ser.read(1 << 16) if ready else b""


def _no_delay(ser: Any) -> None:
    """TCP_NODELAY on a ``socket://`` port: without it Nagle's algorithm holds each small frame
    for the peer's delayed ACK (measured: a 40 ms round trip instead of 1 ms, and heartbeats late
    enough to trip a 100 ms watchdog). pyserial keeps the socket as ``_socket`` and sets nothing."""
    sock = getattr(ser, "_socket", None)
    if isinstance(sock, socket.socket):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class Transport:
    """One rig's port: reader and heartbeat threads, frames out and in, answers, counts.

    Parameters
    ----------
    port : str
        A serial device (``/dev/ttyACM0``, ``COM3``), a pty path, ``tcp://HOST:PORT`` or any
        pyserial URL.
    timeout : float
        How long :meth:`wait` waits for an answer [s], and the port's write timeout [s].
    baudrate : int
        Serial speed [bit/s] (a pty, a socket and USB CDC ignore it).
    on_message : callable
        ``on_message(msg, fields, frame, received)`` on the reader thread for every decoded
        message but ``ACK`` and ``NAK`` (``received``: ``perf_counter`` [s]).
    on_reconnect : callable
        ``on_reconnect()`` on the reader thread once a lost port is open again; a
        :class:`LinkError` from it counts as the port lost again.

    Raises
    ------
    LinkError
        The port cannot be opened.

    Notes
    -----
    The threads start with :meth:`start`, so the owner can finish setting itself up first.
    """

    def __init__(
        self,
        port: str,
        *,
        timeout: float,
        baudrate: int,
        on_message: OnMessage,
        on_reconnect: Callable[[], None],
    ) -> None:
        self.port = str(port)
        self.timeout = float(timeout)
        self.baudrate = int(baudrate)
        self._url = serial_url(port)
        self._on_message = on_message
        self._on_reconnect = on_reconnect
        self._wlock = threading.Lock()  # the port's writes, the host's seq and the waiters
        self._closed = threading.Event()
        self._connected = threading.Event()
        self._seq = 0
        self._pending: dict[int, Waiter] = {}
        self._expected: list[tuple[Msg, Waiter]] = []
        self._sent: OrderedDict[int, float] = OrderedDict()  # host seq -> perf_counter when sent
        self._rtt: deque[float] = deque(maxlen=20000)
        self._arrivals: deque[float] = deque(maxlen=5000)
        self._last_ack: int | None = None  # the last telemetry's ack_seq
        self._telemetry = 0  # TELEMETRY messages handed to the owner
        self._reconnects = 0
        self._peer_version: int | None = None
        self._old = FrameDecoder()  # the counts of earlier connections' decoders
        self._decoder = FrameDecoder()
        self._ser = self._open()
        self._connected.set()
        self._reader = threading.Thread(target=self._read_loop, name=f"riglink-read {port}", daemon=True)
        self._beater = threading.Thread(target=self._beat_loop, name=f"riglink-beat {port}", daemon=True)

    def start(self) -> None:
        """Start the reader and heartbeat threads."""
        self._reader.start()
        self._beater.start()

    # --- the port -------------------------------------------------------------------------------

    def _open(self) -> Any:
        import serial

        try:
            # exclusive: a second host (another rip-dash, another worker's tab) cannot open the
            # rig's port and drive it too (a lock on POSIX serial ports; Windows ports are so anyway)
            ser = serial.serial_for_url(
                self._url, baudrate=self.baudrate, timeout=0, write_timeout=self.timeout, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            if getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
                raise LinkError(
                    f"the rig's port {self.port} is in use by another program (another rip-dash?)"
                ) from None
            raise LinkError(f"cannot open the rig's port {self.port}: {_one_line(exc)}") from None
        _no_delay(ser)
        return ser

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed.is_set()

    @property
    def connected(self) -> bool:
        """Whether the port is open (False while a lost port is being reopened)."""
        return self._connected.is_set() and not self._closed.is_set()

    def wait_connected(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the port to be open; whether it is."""
        return self._connected.wait(timeout) and not self._closed.is_set()

    def send(self, msg: Msg, body: bytes = b"", waiter: Waiter | None = None) -> int:
        """Send one frame under the next host seq; ``waiter`` first awaits its ACK or NAK.

        Returns the frame's seq. Raises LinkError if the port is down.
        """
        with self._wlock:
            seq = self._seq
            self._seq = (seq + 1) & 0xFFFF
            t_us = int(time.monotonic() * 1e6) & 0xFFFFFFFF
            data = encode_frame(Frame(int(msg), seq, t_us, body))
            if waiter is not None:
                self._pending[seq] = waiter
            self._sent[seq] = time.perf_counter()
            while len(self._sent) > 1024:
                self._sent.popitem(last=False)
            try:
                self._ser.write(data)
            except Exception as exc:  # pyserial raises several types on a lost port
                self._pending.pop(seq, None)
                raise LinkError(f"the link to {self.port} is down: {_one_line(exc)}") from None
        return seq

    def _read_loop(self) -> None:
        while not self._closed.is_set():
            ser = self._ser
            try:
                data = _read_some(ser)
            except Exception:  # a lost port: SerialException, OSError, TypeError
                if self._closed.is_set():
                    return
                self._lost()
                continue
            if data:
                now = time.perf_counter()
                for frame in self._decoder.feed(data):
                    self._dispatch(frame, now)

    def _lost(self) -> None:
        """The port went away: fail what waits, reopen it until closed, tell the owner."""
        self._connected.clear()
        self._fail_all(LinkError(f"the link to {self.port} was lost"))
        try:
            self._ser.close()
        except Exception:  # closing a dead port may raise anything
            pass
        while not self._closed.wait(REOPEN_S):
            try:
                ser = self._open()
            except LinkError:
                continue
            self._accumulate_counts()
            self._ser = ser
            self._reconnects += 1
            self._connected.set()
            try:
                self._on_reconnect()
            except LinkError:
                continue
            return

    def _accumulate_counts(self) -> None:
        old, dec = self._old, self._decoder
        for name in ("bad_frames", "crc_errors", "version_errors", "lost", "frames"):
            setattr(old, name, getattr(old, name) + getattr(dec, name))
        self._decoder = FrameDecoder()

    def _fail_all(self, error: LinkError) -> None:
        with self._wlock:
            waiters = [*self._pending.values(), *(w for _, w in self._expected)]
            self._pending.clear()
            self._expected.clear()
        for w in waiters:
            w.resolve(None, error)

    def _beat_loop(self) -> None:
        next_beat = time.monotonic()
        while True:
            next_beat += HEARTBEAT_S
            now = time.monotonic()
            if next_beat < now:  # late (a busy machine): beat now, and keep the rhythm from here
                next_beat = now
            if self._closed.wait(next_beat - now):
                return
            if self._connected.is_set():
                try:
                    self.send(Msg.HEARTBEAT)
                except LinkError:
                    pass  # the reader notices the lost port and reopens it

    # --- what arrives ---------------------------------------------------------------------------

    def _dispatch(self, frame: Frame, now: float) -> None:
        if frame.version != VERSION:
            self._peer_version = frame.version
            self._fail_all(self._version_error())
            return
        try:
            msg, fields, _ = unpack_body(frame)
        except ProtocolError:
            return  # an unknown type or length from the device: counted by nobody, acted on never
        if msg in (Msg.ACK, Msg.NAK):
            with self._wlock:
                w = self._pending.pop(fields["of_seq"], None)
            if w is not None:
                w.telemetry_count = self._telemetry
                w.resolve((msg, fields))
            return
        if msg is Msg.TELEMETRY:
            self._round_trip(fields["ack_seq"], now)
        self._on_message(msg, fields, frame, now)
        if msg is Msg.TELEMETRY:
            self._telemetry += 1
        if self._expected:
            self._resolve_expected(msg, fields)

    def _round_trip(self, ack_seq: int, now: float) -> None:
        """A telemetry frame naming a new ``ack_seq``: that frame's round trip; the arrival."""
        if self._last_ack != ack_seq:
            self._last_ack = ack_seq
            sent = self._sent.get(ack_seq)
            if sent is not None:
                self._rtt.append(now - sent)
                self._sent.pop(ack_seq, None)
        self._arrivals.append(now)

    def _resolve_expected(self, msg: Msg, fields: dict[str, Any]) -> None:
        with self._wlock:
            hit = [w for m, w in self._expected if m is msg]
            if hit:
                self._expected = [(m, w) for m, w in self._expected if m is not msg]
        for w in hit:
            w.resolve((msg, fields))

    def _version_error(self) -> LinkError:
        return LinkError(
            f"version mismatch: the device at {self.port} speaks protocol version {self._peer_version}, "
            f"rip_dash speaks version {VERSION} (update the firmware or rip_dash)"
        )

    # --- answers --------------------------------------------------------------------------------

    def expect(self, msg: Msg) -> Waiter:
        """A :class:`Waiter` for the next message of type ``msg`` (given to ``on_message``
        first); pass it to :meth:`wait`."""
        waiter = Waiter()
        with self._wlock:
            self._expected.append((msg, waiter))
        return waiter

    def wait(
        self,
        waiter: Waiter,
        what: str,
        resend: Callable[[], object] | None = None,
        every: float = RESEND_S,
    ) -> tuple[Msg, dict[str, Any]]:
        """The answer ``waiter`` gets within the timeout, ``(msg, fields)``.

        ``resend`` is called every ``every`` [s] of silence (a lost frame or a lost answer on a
        noisy line). Raises LinkError, naming ``what``, on silence, a lost or closed port or a
        device of another protocol version.
        """
        end = time.monotonic() + self.timeout
        while not waiter.event.is_set():
            left = end - time.monotonic()
            if left <= 0:
                break
            if waiter.event.wait(min(left, every) if resend is not None else left):
                break
            if resend is not None and end - time.monotonic() > 0 and not self._closed.is_set():
                try:
                    resend()
                except LinkError:
                    pass  # the port is being reopened: the next try or the timeout tells
        with self._wlock:  # the seqs it was sent under, answered or not
            for key, w in list(self._pending.items()):
                if w is waiter:
                    del self._pending[key]
            self._expected = [(m, w) for m, w in self._expected if w is not waiter]
        if not waiter.event.is_set():
            if self._peer_version is not None:
                raise self._version_error()
            raise LinkError(f"no answer from the rig at {self.port} within {self.timeout:g} s to {what}")
        if waiter.error is not None:
            raise waiter.error
        assert waiter.answer is not None
        return waiter.answer

    # --- counts ---------------------------------------------------------------------------------

    @property
    def reconnects(self) -> int:
        """How many times a lost port was opened again."""
        return self._reconnects

    def counts(self) -> dict[str, float | int]:
        """The transport's counters now, named as :class:`~rip_dash.link.readings.LinkStats`'s
        fields: ``frames_per_s`` (telemetry in the last second), ``frames``, ``crc_errors``,
        ``bad_frames``, ``version_errors``, ``lost`` (over all connections), ``rtt_p50``,
        ``rtt_p99`` [s] (NaN before the first), ``rtt_count`` and ``reconnects``."""
        dec, old = self._decoder, self._old
        now = time.perf_counter()
        recent = sum(1 for t in list(self._arrivals) if now - t <= 1.0)
        rtt = np.array(self._rtt, dtype=float)
        p50, p99 = np.percentile(rtt, [50, 99]) if rtt.size else (math.nan, math.nan)
        return {
            "frames_per_s": float(recent),
            "frames": dec.frames + old.frames,
            "crc_errors": dec.crc_errors + old.crc_errors,
            "bad_frames": dec.bad_frames + old.bad_frames,
            "version_errors": dec.version_errors + old.version_errors,
            "lost": dec.lost + old.lost,
            "rtt_p50": float(p50),
            "rtt_p99": float(p99),
            "rtt_count": int(rtt.size),
            "reconnects": self._reconnects,
        }

    def rtt_samples(self, clear: bool = False) -> list[float]:
        """The round trips measured [s] (the last 20,000), oldest first; ``clear`` removes them."""
        rtt = self._rtt
        return [rtt.popleft() for _ in range(len(rtt))] if clear else list(rtt)

    # --- closing --------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the threads and close the port (heartbeats stop: an armed device will fault).
        Fails what waits; idempotent."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._fail_all(LinkError(f"the link to {self.port} is closed"))
        for thread in (self._beater, self._reader):
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=1.0)
        try:
            self._ser.close()
        except Exception:  # closing a dead port may raise anything
            pass
