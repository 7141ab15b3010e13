"""A small stand-in device for the host link's tests: docs/protocol.md's framing and answers in
Python over TCP, with no plant (the encoders hold still unless a test moves them).

It is not the firmware (that is rip_dash/firmware/c, run by ``rip-dash emulate``): it answers
HELLO with INFO, sends TELEMETRY every ``ts`` from the first HELLO on, ACKs HEARTBEAT-free
commands, keeps a controller flag and an open-loop buffer that it plays one sample per tick, and
faults when armed and the host is silent for ``watchdog_ms``. Knobs let a test make it silent,
speak another version, refuse to arm, or refuse a controller set.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time
import tty
from dataclasses import dataclass, field

from rip_dash.link.controller_set import decode_set
from rip_dash.link.protocol import (
    Fault,
    Frame,
    FrameDecoder,
    LinkMode,
    Msg,
    Nak,
    ProtocolError,
    crc16,
    encode_frame,
    pack_body,
    unpack_body,
)

#: A watchdog for the tests not about it [ms]. The stand-in, the host's heartbeat thread and the
#: test share one process: on a loaded 2-core machine it was not scheduled for over 100 ms (once in
#: CI, in ``rig run``; once in three runs at a load of 6 to 10), and the armed stand-in then faulted
#: (WATCHDOG), as a real board should.
PATIENT_MS = 1000


@dataclass
class FakeConfig:
    ts_us: int = 1000
    counts: int = 4096
    vmax: float = 10.0
    watchdog_ms: int = 100
    ol_capacity: int = 256
    version: int = 1
    silent: bool = False
    refuse_arm: int = 0  # a Nak reason, or 0
    busy_begins: int = 0  # CTRL_BEGINs to refuse with SET_BAD, as a device whose last set is pending
    theta_counts: int = 0
    alpha_counts: int = 2048  # hanging
    received: list[int] = field(default_factory=list)  # the types the device accepted, in order


class FakeRig:
    """A TCP server on 127.0.0.1 (``url``), one client at a time, a device behind it; or, with
    ``pty=True``, the device behind a pseudo-terminal whose path is ``url``."""

    def __init__(self, config: FakeConfig | None = None, *, pty: bool = False) -> None:
        self.cfg = config or FakeConfig()
        self.pty = pty
        if pty:
            self.master, slave = os.openpty()
            tty.setraw(slave)
            self.url = os.ttyname(slave)
            self._slave = slave
        else:
            self.srv = socket.create_server(("127.0.0.1", 0))
            self.port = self.srv.getsockname()[1]
            self.url = f"tcp://127.0.0.1:{self.port}"
        self.mode = LinkMode.OFF
        self.faults = 0
        self.loaded = False
        self.ol: list[float] = []
        self.ol_next = 0
        self.volts = 0.0
        self.seq = 0
        self.ack_seq = 0
        self.last_rx = time.monotonic()
        self.streaming = False
        self.conn: socket.socket | None = None
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.set_buf = bytearray()
        self.set_head = (0, 0)
        self.played: list[float] = []
        serve = self._serve_pty if pty else self._serve
        threading.Thread(target=serve, daemon=True).start()
        threading.Thread(target=self._tick, daemon=True).start()

    # --- the wire -----------------------------------------------------------------------------
    def _send(self, msg: Msg, body: bytes = b"") -> None:
        frame = Frame(int(msg), self.seq, int(time.monotonic() * 1e6) & 0xFFFFFFFF, body, self.cfg.version)
        self.seq = (self.seq + 1) & 0xFFFF
        try:
            if self.pty:
                os.write(self.master, encode_frame(frame))
            elif self.conn is not None:
                self.conn.sendall(encode_frame(frame))
        except OSError:
            pass

    def drop_client(self) -> None:
        """Close the current connection (the host sees its port go away)."""
        conn, self.conn = self.conn, None
        if conn is not None:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            conn.close()

    def close(self) -> None:
        self.stop_event.set()
        if self.pty:
            os.close(self.master)
            os.close(self._slave)
            return
        self.drop_client()
        try:
            self.srv.shutdown(socket.SHUT_RDWR)  # wakes the accept() (a bare close() would not)
        except OSError:
            pass
        self.srv.close()

    def _serve_pty(self) -> None:
        dec = FrameDecoder()
        while not self.stop_event.is_set():
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            for f in dec.feed(data):
                with self.lock:
                    self._on_frame(f)

    def _serve(self) -> None:
        while not self.stop_event.is_set():
            try:
                conn, _ = self.srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.conn = conn
            dec = FrameDecoder()
            while not self.stop_event.is_set():
                try:
                    data = conn.recv(4096)
                except OSError:
                    break
                if not data:
                    break
                for f in dec.feed(data):
                    with self.lock:
                        self._on_frame(f)
            self.conn = None

    # --- the device ---------------------------------------------------------------------------
    def _ack(self, f: Frame) -> None:
        self._send(Msg.ACK, pack_body(Msg.ACK, of_type=f.type, of_seq=f.seq))

    def _nak(self, f: Frame, reason: int) -> None:
        self._send(Msg.NAK, pack_body(Msg.NAK, of_type=f.type, of_seq=f.seq, reason=reason))

    def _on_frame(self, f: Frame) -> None:
        if self.cfg.silent:
            return
        if f.version != self.cfg.version:
            self._nak(f, Nak.VERSION)
            return
        try:
            msg, fields, tail = unpack_body(f)
        except ProtocolError:
            self._nak(f, Nak.TYPE)
            return
        self.last_rx = time.monotonic()
        self.ack_seq = f.seq
        self.cfg.received.append(int(msg))
        handler = getattr(self, f"_on_{msg.name.lower()}", None)
        if handler is not None:
            handler(f, fields, tail)

    def _on_hello(self, f, fields, tail) -> None:
        c = self.cfg
        self._send(
            Msg.INFO,
            pack_body(
                Msg.INFO, fw_major=1, fw_minor=0, flags=int(self.loaded), ts_us=c.ts_us,
                counts_theta=c.counts, counts_alpha=c.counts, vmax=c.vmax, theta_limit=1.5,
                watchdog_ms=c.watchdog_ms, max_nc=8, reserved=0, ol_capacity=c.ol_capacity,
            ),
        )  # fmt: skip
        self.streaming = True

    def _on_arm(self, f, fields, tail) -> None:
        if self.mode not in (LinkMode.OFF,):
            return self._nak(f, Nak.FAULTED if self.mode == LinkMode.FAULT else Nak.ARMED)
        if self.cfg.refuse_arm:
            return self._nak(f, self.cfg.refuse_arm)
        if fields["what"] == 1:
            if not self.ol:
                return self._nak(f, Nak.OL_EMPTY)
            self.mode = LinkMode.OPEN_LOOP
        else:
            if not self.loaded:
                return self._nak(f, Nak.NO_CONTROLLER)
            self.mode = LinkMode.BALANCE
        self._ack(f)

    def _on_disarm(self, f, fields, tail) -> None:
        self.mode, self.faults, self.ol, self.ol_next, self.volts = LinkMode.OFF, 0, [], 0, 0.0
        self._ack(f)

    def _on_stop(self, f, fields, tail) -> None:
        if self.mode != LinkMode.FAULT:
            self.mode = LinkMode.OFF
        self.ol, self.ol_next, self.volts = [], 0, 0.0
        self._ack(f)

    def _on_ctrl_begin(self, f, fields, tail) -> None:
        if self.cfg.busy_begins > 0:
            self.cfg.busy_begins -= 1
            return self._nak(f, Nak.SET_BAD)
        self.set_head = (fields["total"], fields["crc"])
        self.set_buf = bytearray()
        self._ack(f)

    def _on_ctrl_part(self, f, fields, tail) -> None:
        if fields["offset"] != len(self.set_buf):
            return self._nak(f, Nak.SET_BAD)
        self.set_buf += tail
        self._ack(f)

    def _on_ctrl_commit(self, f, fields, tail) -> None:
        data = bytes(self.set_buf)
        if (len(data), crc16(data)) != self.set_head:
            return self._nak(f, Nak.SET_CRC)
        s = decode_set(data)
        c = self.cfg
        if s.ts_us != c.ts_us:
            return self._nak(f, Nak.SET_TS)
        if (s.counts_theta, s.counts_alpha) != (c.counts, c.counts):
            return self._nak(f, Nak.SET_COUNTS)
        if struct.pack("<f", s.vmax) != struct.pack("<f", c.vmax):
            return self._nak(f, Nak.SET_VMAX)
        self.loaded = True
        self._ack(f)

    def _on_ol_data(self, f, fields, tail) -> None:
        n = len(tail) // 4
        if fields["index"] != self.ol_next or len(self.ol) + n > self.cfg.ol_capacity:
            return self._nak(f, Nak.OL_ORDER)
        self.ol += list(struct.unpack(f"<{n}f", tail))
        self.ol_next += n
        self._ack(f)

    def _step(self) -> None:
        c = self.cfg
        if self.mode in (LinkMode.BALANCE, LinkMode.OPEN_LOOP):
            if time.monotonic() - self.last_rx > c.watchdog_ms * 1e-3:
                self.mode, self.faults, self.volts = LinkMode.FAULT, self.faults | Fault.WATCHDOG, 0.0
        if self.mode == LinkMode.OPEN_LOOP:
            if self.ol:
                self.volts = self.ol.pop(0)
                self.played.append(self.volts)
            else:
                self.mode, self.volts, self.ol_next = LinkMode.OFF, 0.0, 0
        elif self.mode != LinkMode.BALANCE:
            self.volts = 0.0
        if self.streaming:
            body = pack_body(
                Msg.TELEMETRY, theta_counts=c.theta_counts, alpha_counts=c.alpha_counts, volts=self.volts,
                mode=int(self.mode), faults=self.faults, overruns=0, ol_left=len(self.ol),
                ack_seq=self.ack_seq,
            )  # fmt: skip
            self._send(Msg.TELEMETRY, body)

    def _tick(self) -> None:
        period = self.cfg.ts_us * 1e-6
        nxt = time.perf_counter()
        while not self.stop_event.is_set():
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                nxt = time.perf_counter()
            with self.lock:
                self._step()
