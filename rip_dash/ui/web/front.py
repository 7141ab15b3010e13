"""A small asyncio front: one public port, several dashboard processes behind it.

What nginx does for ``rip-dash serve`` behind it, in one process and without viser:
:class:`Front` reads each connection's HTTP request head, and

* a websocket upgrade (a browser tab) goes to the backend with the fewest open websockets
  (ties: round robin), and stays there for the life of the connection, which is the life
  of the tab's session;
* any other request (viser's static client files) goes to the next live backend.

Then the bytes are spliced both ways with asyncio protocols and transports: what one side
sends is written to the other, and when the other side's write buffer is full the first
side's reading pauses (``pause_reading`` / ``resume_reading``), so a slow browser never
makes the front buffer without bound. A backend that refuses a connection is marked dead
and the next one is tried.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Backend", "Front", "parse_head"]

log = logging.getLogger("rip_dash.ui.web")

#: The most a request head may take before the front gives up on it [bytes].
MAX_HEAD = 64 * 1024
#: How long a new connection may take to send its request head [s].
HEAD_TIMEOUT = 30.0


@dataclass(eq=False)  # each backend is itself: compared and hashed by identity
class Backend:
    """One dashboard process behind the front.

    Parameters
    ----------
    host, port
        Where it listens (internal: ``127.0.0.1`` and a port it chose).
    name
        A label for logs (e.g. ``worker 1``).
    """

    host: str
    port: int
    name: str = ""
    websockets: int = 0  # open websocket connections routed here
    alive: bool = True


def parse_head(head: bytes) -> tuple[str, dict[str, str]]:
    """The request line and the headers (names lower-cased) of an HTTP request head.

    Parameters
    ----------
    head : bytes
        Everything up to and including the blank line ``\\r\\n\\r\\n``.

    Returns
    -------
    request_line : str
    headers : dict of str to str
    """
    lines = head.decode("latin-1").split("\r\n")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    return lines[0], headers


def is_websocket(headers: dict[str, str]) -> bool:
    """Whether a request asks to upgrade to a websocket."""
    return headers.get("upgrade", "").lower() == "websocket"


class _Side(asyncio.Protocol):
    """One end of a spliced connection: what arrives is written to :attr:`peer`."""

    def __init__(self) -> None:
        self.transport: asyncio.Transport | None = None
        self.peer: _Side | None = None
        self.closed = False
        self.on_close: Callable[[], None] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        peer = self.peer
        if peer is not None and peer.transport is not None and not peer.closed:
            peer.transport.write(data)

    # the peer's write buffer is what our reading fills: pause and resume together
    def pause_writing(self) -> None:
        if self.peer is not None and self.peer.transport is not None:
            self.peer.transport.pause_reading()

    def resume_writing(self) -> None:
        if self.peer is not None and self.peer.transport is not None and not self.peer.closed:
            self.peer.transport.resume_reading()

    def eof_received(self) -> bool:
        return False  # close this side; connection_lost closes the peer after its buffer drains

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        if self.peer is not None and self.peer.transport is not None and not self.peer.closed:
            self.peer.transport.close()  # writes what is buffered, then closes
        if self.on_close is not None:
            callback, self.on_close = self.on_close, None
            callback()


class _ClientSide(_Side):
    """The browser's end: buffers the request head, then asks the front for a backend."""

    def __init__(self, front: Front) -> None:
        super().__init__()
        self.front = front
        self.head = bytearray()
        self.routed = False
        self.timer: asyncio.TimerHandle | None = None
        self.routing: asyncio.Future[None] | None = None  # the backend's connect

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        self.timer = asyncio.get_running_loop().call_later(HEAD_TIMEOUT, self._give_up)

    def _give_up(self) -> None:
        if not self.routed and self.transport is not None:
            self.transport.close()

    def data_received(self, data: bytes) -> None:
        if self.routed:
            super().data_received(data)
            return
        self.head += data
        end = self.head.find(b"\r\n\r\n")
        if end < 0:
            if len(self.head) > MAX_HEAD:
                self._reply(431, "Request Header Fields Too Large")
            return
        self.routed = True
        if self.timer is not None:
            self.timer.cancel()
        assert self.transport is not None
        self.transport.pause_reading()  # until the backend is connected
        _, headers = parse_head(bytes(self.head[: end + 4]))
        self.routing = asyncio.ensure_future(self.front.route(self, is_websocket(headers), bytes(self.head)))
        self.head = bytearray()

    def _reply(self, status: int, reason: str) -> None:
        if self.transport is not None:
            body = f"{status} {reason}\n".encode()
            self.transport.write(
                f"HTTP/1.1 {status} {reason}\r\nContent-Type: text/plain\r\n"
                f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
                + body
            )
            self.transport.close()

    def connection_lost(self, exc: Exception | None) -> None:
        if self.timer is not None:
            self.timer.cancel()
        super().connection_lost(exc)


class Front:
    """The public listener in front of several backends.

    Parameters
    ----------
    backends : list of Backend
        The dashboard processes; :meth:`add` and :meth:`mark_dead` change the set later.
    host : str
        Interface to bind (``127.0.0.1`` unless asked otherwise).
    port : int
        Public TCP port; 0 picks a free one (see :attr:`port` after :meth:`start`).
    pin : Backend, optional
        Send every websocket to this one backend (``--shared``: one shared session).
    """

    def __init__(
        self, backends: list[Backend], host: str = "127.0.0.1", port: int = 8080, pin: Backend | None = None
    ) -> None:
        self.backends = list(backends)
        self.host = host
        self.requested_port = port
        self.pin = pin
        self.server: asyncio.base_events.Server | None = None
        self._turn = itertools.count()

    async def start(self) -> Front:
        """Bind the public port and start accepting; returns self."""
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(lambda: _ClientSide(self), self.host, self.requested_port)
        return self

    @property
    def port(self) -> int:
        """The public port actually bound."""
        assert self.server is not None, "start() the front first"
        return self.server.sockets[0].getsockname()[1]

    async def close(self) -> None:
        """Stop accepting (open connections are left to their ends)."""
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()

    def mark_dead(self, backend: Backend) -> None:
        """Route nothing more to ``backend`` (its process has ended)."""
        if backend.alive:
            backend.alive = False
            log.warning("%s is gone: its tabs are lost; new tabs go to the others", backend.name or backend)

    def choose(self, websocket: bool) -> Backend | None:
        """The backend for a new connection (see the module doc), or None if none is alive."""
        live = [b for b in self.backends if b.alive]
        if not live:
            return None
        if websocket and self.pin is not None:
            return self.pin if self.pin.alive else None
        turn = next(self._turn)
        if not websocket:
            return live[turn % len(live)]
        fewest = min(b.websockets for b in live)
        tied = [b for b in live if b.websockets == fewest]
        return tied[turn % len(tied)]

    async def route(self, client: _ClientSide, websocket: bool, head: bytes) -> None:
        """Connect ``client`` to a backend, send it the buffered ``head`` and splice."""
        loop = asyncio.get_running_loop()
        for _ in range(len(self.backends)):
            backend = self.choose(websocket)
            if backend is None or client.closed:
                break
            if websocket:
                backend.websockets += 1  # counted before the connect, so a burst of tabs spreads
            try:
                _, side = await loop.create_connection(_Side, backend.host, backend.port)
            except OSError:
                if websocket:
                    backend.websockets -= 1
                self.mark_dead(backend)
                continue
            if websocket:
                side.on_close = lambda b=backend: setattr(b, "websockets", b.websockets - 1)
            if client.closed:
                assert side.transport is not None
                side.transport.close()
                return
            side.peer, client.peer = client, side
            assert side.transport is not None and client.transport is not None
            side.transport.write(head)
            client.transport.resume_reading()
            return
        client._reply(503, "Service Unavailable")
