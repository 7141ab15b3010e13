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
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rip_dash.link.controller_set import encode_set
from rip_dash.link.protocol import Fault, Frame, LinkMode, Msg, Nak, ProtocolError, crc16, pack_body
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

#: Bytes of the controller set per CTRL_PART (the protocol allows 1 to 200). Smaller than the
#: most, so a part gets through a noisy line: with 1 % of bytes flipped a 200-byte part and its
#: ACK arrive intact 1 time in 9, a 64-byte one 2 times in 5 (measured: 200 failed within 2 s).
PART_BYTES = 64
#: Voltages per OL_DATA (the protocol allows 1 to 48), and how soon one without an answer is sent
#: again [s]: the device plays a sample per period from a buffer of a few hundred, so a lost frame
#: must cost milliseconds, not tens (measured at 0.2 % flipped bytes: 48 voltages repeated after
#: 50 ms ran the 256-sample buffer dry in most 1.5 s experiments).
OL_CHUNK = 24
OL_RESEND_S = 0.01
#: Times a CTRL_BEGIN refused with ``SET_BAD`` is sent again, a device sample apart: the device
#: refuses a new set while the last one waits for its sample boundary, and a commit whose ACK was
#: lost is taken as applied when its repeat is refused (``done_if``), up to a sample early.
BEGIN_TRIES = 5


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

    def _request(
        self,
        msg: Msg,
        body: bytes = b"",
        what: str = "",
        *,
        resend: bool = False,
        done_if: int = 0,
        every: float = RESEND_S,
    ) -> Waiter:
        """Send ``msg``, wait for ACK; LinkError on a NAK (its reason in words) or silence.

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
        self._request(Msg.ARM, pack_body(Msg.ARM, what=0), "to arm", resend=True, done_if=Nak.ARMED)

    def arm_open_loop(self) -> None:
        """Play the open-loop buffer (see :meth:`play_open_loop`). LinkError if refused."""
        self._arm_open_loop()

    def _arm_open_loop(self) -> Waiter:
        body = pack_body(Msg.ARM, what=1)
        return self._request(Msg.ARM, body, "to arm open loop", resend=True, done_if=Nak.ARMED)

    def disarm(self) -> None:
        """0 V, faults cleared, buffer cleared, mode OFF (always accepted)."""
        self._request(Msg.DISARM, b"", "DISARM", resend=True)

    def stop(self) -> None:
        """0 V and the open-loop buffer cleared; a latched fault stays (always accepted)."""
        self._request(Msg.STOP, b"", "STOP", resend=True)

    def send_controller(self, spec: Any, *, check: bool = True) -> None:
        """Load the controller of a :class:`~rip_dash.firmware.spec.FirmwareSpec` onto the device.

        The set (rip_dash.link.controller_set) goes in parts; the commit is acknowledged once
        the device applied it at a sample boundary (while armed, bumpless when the number of
        states is unchanged). ``check`` first compares the set's sample period, counts, Vmax and
        size with :attr:`info` (the device checks them again, whatever the host says; ``False``
        leaves it to the device alone).

        On a noisy line every part and the commit are sent again after :data:`RESEND_S`
        without an answer (parts are idempotent). A repeated commit that the device answers with
        ``SET_BAD`` means the first one arrived and its ACK was lost (the device takes one commit
        per set): with ``check`` the set matches the device, so that is taken as applied.

        Raises
        ------
        LinkError
            The device (or ``check``) refused it: the field that does not match its INFO, named
            with both values; too many states; a malformed set; or no answer.
        """
        try:
            data = encode_set(spec)
        except ProtocolError as exc:
            raise LinkError(f"cannot send the controller: {exc}") from None
        if check:
            self._check_set(spec)
        total, crc = len(data), crc16(data)
        parts = [(off, data[off : off + PART_BYTES]) for off in range(0, total, PART_BYTES)]
        try:
            self._begin(pack_body(Msg.CTRL_BEGIN, total=total, crc=crc))
            for offset, part in parts:
                body = pack_body(Msg.CTRL_PART, part, offset=offset)
                self._request(Msg.CTRL_PART, body, "the controller", resend=True)
            self._request(Msg.CTRL_COMMIT, b"", "the controller", resend=check, done_if=Nak.SET_BAD)
        except LinkRefused as exc:
            raise LinkError(self._set_refusal(exc.reason, spec)) from None

    def _begin(self, body: bytes) -> None:
        """CTRL_BEGIN, sent again while the device still holds the last set (:data:`BEGIN_TRIES`)."""
        period = max(1e-3, self.info.ts_us * 1e-6) if self.info is not None else 1e-3
        for attempt in range(BEGIN_TRIES):
            try:
                self._request(Msg.CTRL_BEGIN, body, "the controller", resend=True)
                return
            except LinkRefused as exc:
                if exc.reason != Nak.SET_BAD or attempt == BEGIN_TRIES - 1:
                    raise
            time.sleep(period)

    def _check_set(self, spec: Any) -> None:
        info = self.info
        if info is None:
            return
        reason = None
        if round(spec.ts * 1e6) != info.ts_us:
            reason = Nak.SET_TS
        elif (spec.counts_theta, spec.counts_alpha) != (info.counts_theta, info.counts_alpha):
            reason = Nak.SET_COUNTS
        elif np.float32(spec.vmax) != np.float32(info.vmax):
            reason = Nak.SET_VMAX
        elif spec.nc > info.max_nc:
            reason = Nak.SET_TOO_BIG
        if reason is not None:
            raise LinkError(self._set_refusal(reason, spec))

    def _set_refusal(self, reason: int, spec: Any) -> str:
        info = self.info
        head = f"the rig refused the controller {getattr(spec, 'name', '')!r}"
        if info is not None and reason == Nak.SET_TS:
            return f"{head}: its sample period is {spec.ts * 1e6:g} µs, the device's {info.ts_us} µs"
        if info is not None and reason == Nak.SET_COUNTS:
            return (
                f"{head}: its encoder counts per rev are {spec.counts_theta} (arm) and {spec.counts_alpha} "
                f"(pendulum), the device's {info.counts_theta} and {info.counts_alpha}"
            )
        if info is not None and reason == Nak.SET_VMAX:
            return f"{head}: its Vmax is {spec.vmax:g} V, the device's {info.vmax:g} V"
        if info is not None and reason == Nak.SET_TOO_BIG:
            return f"{head}: it has {spec.nc} states, the device holds at most {info.max_nc}"
        return f"{head}: {NAK_WORDS.get(reason, f'reason {reason}')}"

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
        timeout = self.timeout if timeout is None else timeout
        with self._cond:
            count = self._telemetry if after is None else after
            if not self._cond.wait_for(lambda: self._telemetry > count, timeout):
                raise LinkError(f"no telemetry from the rig at {self.port} within {timeout:g} s")
            assert self._latest is not None
            return self._latest

    def _next_telemetry(self, after: int) -> tuple[Telemetry, int]:
        """The telemetry after the ``after``-th, and its number."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._telemetry > after, self.timeout):
                raise LinkError(f"no telemetry from the rig at {self.port} within {self.timeout:g} s")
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

        The device must be disarmed (``OFF``; a latched fault is refused by the device) and at
        rest. The sequence goes in ``OL_DATA`` frames of :data:`OL_CHUNK` (24) voltages: the
        buffer is filled, the device armed open loop, then the rest is streamed as the device
        consumes it, a frame as soon as one fits, so ``ol_left`` stays within a frame of the buffer's
        capacity. A frame without an answer is sent again after :data:`OL_RESEND_S` (on a
        noisy line). Returns once the device is back to ``OFF``.

        Raises
        ------
        LinkError
            Non-finite or empty voltages; the rig armed, not at rest, faulted; the buffer ran dry
            (the host fell behind); a fault during the experiment; no answer.
        """
        v = np.asarray(volts, dtype=float).ravel()
        if v.size == 0 or not np.all(np.isfinite(v)):
            raise LinkError("the open-loop voltages must be a non-empty sequence of finite numbers [V]")
        info = self.info
        assert info is not None
        now = self.latest if self.latest is not None else self.wait_telemetry()
        if now.mode not in (LinkMode.OFF, LinkMode.FAULT):
            mode = getattr(now.mode, "name", now.mode)
            raise LinkError(f"the rig is armed ({mode}): disarm it before an open-loop experiment")
        self.stop()  # the buffer empty, the next index 0
        cap, n = info.ol_capacity, v.size
        sent, left, seen = 0, 0, False
        count: int | None = None  # the telemetry seen last, once armed
        deadline = time.monotonic() + n * info.ts + 10.0 * self.timeout
        while time.monotonic() < deadline:
            while sent < n and cap - left >= min(OL_CHUNK, n - sent):
                k = min(OL_CHUNK, n - sent, cap - left)
                tail = v[sent : sent + k].astype("<f4").tobytes()
                body = pack_body(Msg.OL_DATA, tail, index=sent)
                # a repeat answered OL_ORDER: the first copy arrived (the index moved on); the
                # space cannot be short, k fits what the last telemetry after the last ACK left
                try:
                    w = self._request(
                        Msg.OL_DATA, body, "open-loop data", resend=True, done_if=Nak.OL_ORDER,
                        every=OL_RESEND_S,
                    )  # fmt: skip
                except LinkRefused as exc:
                    if count is not None and exc.reason == Nak.OL_ORDER:  # armed: the buffer ran dry
                        self._check_end(self.wait_telemetry(), sent, n)
                    raise
                sent += k
                tel, count_now = self._next_telemetry(w.telemetry_count)
                left = tel.ol_left
                if count is not None:
                    count = count_now
            if count is None:
                count = self._arm_open_loop().telemetry_count
            tel, count = self._next_telemetry(count)
            left = tel.ol_left
            if tel.mode is LinkMode.OPEN_LOOP:
                seen = True
            elif seen or tel.faults:
                self._check_end(tel, sent, n)
                return
        raise LinkError(f"the open-loop experiment on {self.port} did not end in time")

    def _check_end(self, tel: Telemetry, sent: int, n: int) -> None:
        if tel.faults:
            raise LinkError(f"the open-loop experiment stopped on a fault: {_fault_words(tel.faults)}")
        if sent < n:
            raise LinkError(
                f"the open-loop buffer ran dry after {sent} of {n} samples: the host fell behind the rig "
                "(or the rig's own loop stalled and caught up)"
            )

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


def _fault_words(faults: int) -> str:
    names = [f.name for f in Fault if faults & f]
    return ", ".join(n for n in names if n) or "none"
