"""The emulator's byte streams: a pseudo-terminal or a TCP port, and the seeded corruption of bytes.

Both transports are non-blocking and hold one host at a time:

* :class:`PtyTransport` (``--port pty``): ``os.openpty`` in raw mode; the host opens the slave's
  path (``/dev/pts/N``) as a serial port. The emulator does not keep the slave open itself, so it
  sees when the host has it open (reading the master fails with ``EIO`` when nobody has), drops
  what it would send to nobody (a UART with no listener), flushes what the last host left unread,
  and serves the next host that opens the path.
* :class:`TcpTransport` (``--port tcp://127.0.0.1:PORT``, 0 for any free port): one client at a
  time; a second client waits in the listen queue until the first leaves, then is served
  (a reconnecting host). Only 127.0.0.1 / localhost is served.

:class:`Corruptor` flips each byte with probability ``p`` (XOR with a random non-zero byte) from
its own seeded stream: ``--corrupt P`` on both directions.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import termios
import tty

import numpy as np

from rip_dash.emulator.errors import EmulatorError

__all__ = ["MAX_PENDING", "Corruptor", "PtyTransport", "TcpTransport", "Transport", "open_transport"]

#: Bytes held for a host that does not read; beyond this they are dropped, as a UART would.
MAX_PENDING = 1 << 16
_TCP = re.compile(r"^tcp://(127\.0\.0\.1|localhost):(\d{1,5})$")


class Transport:
    """A byte stream to one host at a time (the interface both transports have).

    ``name`` is the port a host opens (printed as ``serving NAME``); :meth:`read` returns the
    bytes that arrived (``b""`` for none), :meth:`write` queues bytes for the host (dropped
    while none is there), :meth:`wait_fd` the descriptor to ``select`` on for the next event,
    ``connected`` whether a host is there, and ``connects`` how many hosts have come so far.
    """

    name: str = ""
    connected: bool = False
    connects: int = 0

    def __init__(self) -> None:
        self._pending = bytearray()

    def read(self) -> bytes:
        raise NotImplementedError

    def wait_fd(self) -> int | None:
        raise NotImplementedError

    def _send(self, data: bytes) -> int:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        """Send ``data`` (after anything still pending); keep at most :data:`MAX_PENDING` unsent."""
        if not self.connected:
            self._pending.clear()
            return
        self._pending += data
        if not self._pending:
            return
        try:
            n = self._send(bytes(self._pending))
        except BlockingIOError:
            n = 0
        except OSError:
            self._hang_up()
            return
        del self._pending[:n]
        if len(self._pending) > MAX_PENDING:
            self._pending.clear()

    def _hang_up(self) -> None:
        self.connected = False
        self._pending.clear()

    def close(self) -> None:
        raise NotImplementedError


class PtyTransport(Transport):
    """A pseudo-terminal in raw mode; :attr:`name` is the slave's path."""

    def __init__(self) -> None:
        super().__init__()
        self._master, slave = os.openpty()
        try:
            tty.setraw(slave, termios.TCSANOW)
            self.name = os.ttyname(slave)
        finally:
            os.close(slave)
        os.set_blocking(self._master, False)

    def read(self) -> bytes:
        try:
            data = os.read(self._master, 65536)
        except BlockingIOError:  # a host has the slave open and sent nothing
            if not self.connected:
                self.connected, self.connects = True, self.connects + 1
            return b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self._hang_up()  # nobody has the slave open
            return b""
        if not self.connected:
            self.connected, self.connects = True, self.connects + 1
        return data

    def _hang_up(self) -> None:
        if self.connected:  # drop what the host left unread, or the next host would read it first
            try:
                fd = os.open(self.name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
                try:
                    termios.tcflush(fd, termios.TCIFLUSH)
                finally:
                    os.close(fd)
            except OSError:
                pass
        super()._hang_up()

    def wait_fd(self) -> int | None:
        return self._master if self.connected else None  # with no host the master is always readable

    def _send(self, data: bytes) -> int:
        return os.write(self._master, data)

    def close(self) -> None:
        if self._master >= 0:
            os.close(self._master)
            self._master = -1


class TcpTransport(Transport):
    """A TCP server on 127.0.0.1; :attr:`name` is ``tcp://127.0.0.1:PORT`` with the bound port."""

    def __init__(self, port: int) -> None:
        super().__init__()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind(("127.0.0.1", port))
        except OSError as exc:
            self._listener.close()
            raise EmulatorError(f"cannot listen on tcp://127.0.0.1:{port}: {exc.strerror or exc}") from None
        self._listener.listen(4)
        self._listener.setblocking(False)
        self.name = f"tcp://127.0.0.1:{self._listener.getsockname()[1]}"
        self._client: socket.socket | None = None

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client, self.connected, self.connects = client, True, self.connects + 1

    def read(self) -> bytes:
        if self._client is None:
            self._accept()
            if self._client is None:
                return b""
        try:
            data = self._client.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the host left
            self._hang_up()
        return data

    def _hang_up(self) -> None:
        super()._hang_up()
        if self._client is not None:
            self._client.close()
            self._client = None

    def wait_fd(self) -> int | None:
        return (self._client or self._listener).fileno()

    def _send(self, data: bytes) -> int:
        assert self._client is not None
        return self._client.send(data)

    def close(self) -> None:
        self._hang_up()
        self._listener.close()


def open_transport(port: str) -> Transport:
    """``'pty'`` or ``'tcp://127.0.0.1:PORT'`` as a transport; :class:`EmulatorError` otherwise."""
    if port == "pty":
        return PtyTransport()
    m = _TCP.match(port)
    if m is None or int(m.group(2)) > 65535:
        raise EmulatorError(f"--port must be pty or tcp://127.0.0.1:PORT (PORT 0 to 65535), got {port!r}")
    return TcpTransport(int(m.group(2)))


class Corruptor:
    """Flip each byte with probability ``p`` (XOR with a random non-zero byte), seeded.

    ``flipped`` counts the bytes changed.
    """

    def __init__(self, p: float, seed: int) -> None:
        if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
            raise EmulatorError(f"--corrupt must be a probability in [0, 1], got {p!r}")
        self.p = float(p)
        self._rng = np.random.default_rng([seed, 0xC0FFEE])
        self.flipped = 0

    def __call__(self, data: bytes) -> bytes:
        if self.p == 0.0 or not data:
            return data
        hit = np.flatnonzero(self._rng.random(len(data)) < self.p)
        if hit.size == 0:
            return data
        out = np.frombuffer(data, dtype=np.uint8).copy()
        out[hit] ^= self._rng.integers(1, 256, size=hit.size, dtype=np.uint8)
        self.flipped += int(hit.size)
        return out.tobytes()
