"""A raw host for the link tests: frames to and from an emulator's port (a pty path or tcp://)."""

from __future__ import annotations

import os
import select
import socket
import termios
import time
import tty

from rip_dash.link.protocol import Frame, FrameDecoder, Msg, encode_frame, pack_body, unpack_body


class RawHost:
    """Opens ``port``, sends frames with its own ``seq``, collects the frames that come back."""

    def __init__(self, port: str, timeout: float = 5.0) -> None:
        self.decoder = FrameDecoder()
        self.frames: list[Frame] = []
        self.seq = 0
        self._sock: socket.socket | None = None
        self._fd = -1
        end = time.monotonic() + timeout
        if port.startswith("tcp://"):
            host, p = port[len("tcp://") :].rsplit(":", 1)
            self._sock = socket.create_connection((host, int(p)), timeout=timeout)
            self._sock.setblocking(False)
        else:
            while True:
                try:
                    self._fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
                    break
                except OSError:
                    if time.monotonic() > end:
                        raise
                    time.sleep(0.01)
            tty.setraw(self._fd, termios.TCSANOW)  # not TCSAFLUSH: a host sees what is queued

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else self._fd

    def write(self, data: bytes) -> None:
        if self._sock is not None:
            self._send_all(data)
        else:
            os.write(self._fd, data)

    def _send_all(self, data: bytes) -> None:
        assert self._sock is not None
        view = memoryview(data)
        while view:
            select.select([], [self._sock], [], 1.0)
            n = self._sock.send(view)
            view = view[n:]

    def send(self, msg: Msg, tail: bytes = b"", **fields: int | float) -> int:
        """Send one message; return its seq."""
        seq = self.seq
        body = pack_body(msg, tail, **fields)
        self.write(encode_frame(Frame(int(msg), seq, 0, body)))
        self.seq = (self.seq + 1) & 0xFFFF
        return seq

    def read(self, duration: float) -> list[Frame]:
        """Frames that arrive within ``duration`` [s] (also appended to :attr:`frames`)."""
        got: list[Frame] = []
        end = time.monotonic() + duration
        while (left := end - time.monotonic()) > 0:
            r, _, _ = select.select([self.fileno()], [], [], left)
            if not r:
                break
            try:
                data = self._sock.recv(65536) if self._sock is not None else os.read(self._fd, 65536)
            except (BlockingIOError, InterruptedError):
                continue
            if not data:
                break
            got += self.decoder.feed(data)
        self.frames += got
        return got

    def wait_for(self, msg: Msg, timeout: float = 2.0, **match: int) -> dict:
        """The fields of the first frame of type ``msg`` (whose fields equal ``match``)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for f in self.read(0.02):
                if f.type == msg:
                    fields = unpack_body(f)[1]
                    if all(fields[k] == v for k, v in match.items()):
                        return fields
        raise AssertionError(f"no {msg.name} {match or ''} within {timeout} s")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def request(
    host: RawHost, msg: Msg, tail: bytes = b"", retries: int = 1, wait: float = 0.2, **fields
) -> dict:
    """Send ``msg`` until it is ACKed or NAKed (``retries`` sends, ``wait`` [s] each, heartbeats
    meanwhile); the answer's fields with ``"answer"`` the Msg. A NAK ``ARMED`` to a resent ARM
    means an earlier copy was acted on."""
    for _ in range(retries):
        seq = host.send(msg, tail, **fields)
        end = time.monotonic() + wait
        while time.monotonic() < end:
            for f in host.read(0.02):
                if f.type in (Msg.ACK, Msg.NAK):
                    m, got, _ = unpack_body(f)
                    if got["of_seq"] == seq:
                        return {"answer": m, **got}
            host.send(Msg.HEARTBEAT)
    raise AssertionError(f"no answer to {msg.name} in {retries} tries")


def load_controller(host: RawHost, data: bytes, part: int = 200, retries: int = 1) -> dict:
    """Send a controller set (``encode_set``'s bytes) in parts and commit; the commit's answer."""
    from rip_dash.link.protocol import crc16

    ans = request(host, Msg.CTRL_BEGIN, retries=retries, total=len(data), crc=crc16(data))
    assert ans["answer"] == Msg.ACK, ("begin", ans)
    for off in range(0, len(data), part):
        ans = request(host, Msg.CTRL_PART, data[off : off + part], retries=retries, offset=off)
        assert ans["answer"] == Msg.ACK, (off, ans)
    ans = request(host, Msg.CTRL_COMMIT, retries=retries)
    if ans["answer"] == Msg.NAK and retries > 1:  # a resent commit: was an earlier copy applied?
        for _ in range(retries):
            host.send(Msg.HELLO)
            infos = [f for f in host.read(0.1) if f.type == Msg.INFO]
            if infos:
                return {"answer": Msg.ACK if unpack_body(infos[0])[1]["flags"] & 1 else Msg.NAK}
    return ans


def heartbeat_for(host: RawHost, duration: float) -> list[Frame]:
    """Send HEARTBEAT every 20 ms for ``duration`` [s]; the frames that came meanwhile."""
    got: list[Frame] = []
    end = time.monotonic() + duration
    while time.monotonic() < end:
        host.send(Msg.HEARTBEAT)
        got += host.read(0.02)
    return got
