"""One log line, not a traceback, for connections that never speak HTTP.

A port probe or a health check that connects and closes (or sends bytes that are not
an HTTP request) makes the ``websockets`` library log ``"opening handshake failed"``
on the ``websockets.server`` logger at ERROR level, with a three-part traceback.
Nothing is wrong with the server, so :func:`install` adds a filter to that logger which
rewrites such a record into one INFO line naming the peer and the reason::

    websockets.server: connection from 127.0.0.1:51234 closed before a valid HTTP
    request (InvalidMessage: did not receive a valid HTTP request)

The same goes for a malformed message inside a websocket frame (a GUI update whose
value has the wrong type, an unknown property): viser raises in the asyncio task that
handles it, and asyncio logs "Task exception was never retrieved" with a traceback that
quotes the value (10 MB of it, if the client sent that). :class:`BadMessageFilter` on
the ``asyncio`` logger turns exactly those records (tracebacks through viser's
``_handle_incoming_message``) into one WARNING line, the value cut to
:data:`MAX_DETAIL` characters.

A frame that is not a viser message at all (random bytes, a text frame, an unknown
message type) ends viser's reader of that connection; ``websockets`` then logs
``"connection handler failed"`` with a traceback. :class:`HandshakeFilter` turns those
(tracebacks through viser's ``_message_consumer``) into one WARNING line too.

Any other record passes unchanged.
"""

from __future__ import annotations

import logging

__all__ = ["HANDSHAKE_LOGGER", "MAX_DETAIL", "BadMessageFilter", "HandshakeFilter", "install"]

#: The logger ``websockets`` reports failed opening handshakes on.
HANDSHAKE_LOGGER = "websockets.server"

_FAILED = "opening handshake failed"
_HANDLER_FAILED = "connection handler failed"
_VISER_READER = "_message_consumer"
_NEVER_RETRIEVED = "Task exception was never retrieved"
_VISER_HANDLER = "_handle_incoming_message"

#: Characters of an exception's text kept in the one-line message.
MAX_DETAIL = 200


class HandshakeFilter(logging.Filter):
    """One INFO line for a failed opening handshake (a probe, garbage bytes), one WARNING
    line for a connection closed because its frame was not a viser message."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not record.exc_info:
            return True
        exc = record.exc_info[1]
        if record.msg == _HANDLER_FAILED and exc is not None and _raised_in(exc, _VISER_READER):
            _one_line(
                record,
                logging.WARNING,
                "closed the connection from %s: a frame was not a viser message (%s)",
                (_peer(record), _short(exc)),
            )
            return True
        if record.msg != _FAILED:
            return True
        cause = exc.__cause__ if exc is not None and exc.__cause__ is not None else None
        reason = f"{type(exc).__name__}: {exc}" if exc is not None else "unknown reason"
        if cause is not None and str(cause):
            reason += f"; {cause}"
        _one_line(
            record,
            logging.INFO,
            "connection from %s closed before a valid HTTP request (%s)",
            (_peer(record), reason),
        )
        return True


class BadMessageFilter(logging.Filter):
    """Turn viser's failure on a malformed client message into one WARNING line."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not isinstance(record.msg, str) or not record.msg.startswith(_NEVER_RETRIEVED):
            return True
        exc = record.exc_info[1] if record.exc_info else None
        if exc is None or not _raised_in(exc, _VISER_HANDLER):
            return True
        _one_line(record, logging.WARNING, "ignored a malformed message from a client (%s)", (_short(exc),))
        return True


def _one_line(record: logging.LogRecord, level: int, msg: str, args: tuple[object, ...]) -> None:
    """Rewrite ``record`` in place: this message and level, no traceback."""
    record.msg = msg
    record.args = args
    record.exc_info = None
    record.exc_text = None
    record.stack_info = None
    record.levelno = level
    record.levelname = logging.getLevelName(level)


def _raised_in(exc: BaseException, function: str) -> bool:
    """True if ``exc``'s traceback passes through viser's ``function``."""
    tb = exc.__traceback__
    while tb is not None:
        code = tb.tb_frame.f_code
        if code.co_name == function and "viser" in code.co_filename:
            return True
        tb = tb.tb_next
    return False


def _short(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    text = " ".join(text.split())  # one line
    return text if len(text) <= MAX_DETAIL else text[:MAX_DETAIL] + f"… ({len(text)} characters)"


def _peer(record: logging.LogRecord) -> str:
    """``host:port`` of the connection a websockets record is about, if it says."""
    connection = getattr(record, "websocket", None)  # websockets' LoggerAdapter adds it
    address = getattr(connection, "remote_address", None)
    if isinstance(address, tuple) and len(address) >= 2:
        return f"{address[0]}:{address[1]}"
    return "an unknown peer"


def install() -> None:
    """Add :class:`HandshakeFilter` to ``websockets.server`` and :class:`BadMessageFilter` to
    ``asyncio``, each once (calling again changes nothing)."""
    for name, kind in ((HANDSHAKE_LOGGER, HandshakeFilter), ("asyncio", BadMessageFilter)):
        logger = logging.getLogger(name)
        if not any(isinstance(f, kind) for f in logger.filters):
            logger.addFilter(kind())
