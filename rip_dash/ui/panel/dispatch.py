"""Stable ids of the dashboard's actions, and the table that dispatches them (no viser).

Every action has an id (:class:`ActionId`); widgets translate their labels to
ids once, where they are built, and :class:`ActionTable` maps an id to its
handler. Nothing here compares label text at dispatch time, so relabelling a
button (or the Pause button reading "Play") cannot change what it does.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable
from typing import Any

__all__ = ["ActionId", "ActionTable"]

log = logging.getLogger("rip_dash.ui")


class ActionId(enum.StrEnum):
    """Stable ids of the dashboard's actions."""

    PAUSE = "pause"  # Pause / Play toggle
    RESTART = "restart"
    TAP = "tap"
    CLEAR_TAP = "clear_tap"
    EXPORT_JSON = "export_json"
    EXPORT_M = "export_m"
    EXPORT_H = "export_h"
    EXPORT_PY = "export_py"
    EXPORT_REPORT = "export_report"
    UPLOAD = "upload"
    PRESET = "preset"
    SCENARIO = "scenario"
    RESET = "reset"


class ActionTable:
    """Handlers by :class:`ActionId`.

    ``dispatch(id, event)`` calls the handler registered for ``id`` with the
    widget event (or None when called from Python). An id without a handler
    is logged and ignored: a stale click must not raise inside viser.

    Parameters
    ----------
    handlers : dict, optional
        The first handlers by id; :meth:`register` sets more.
    """

    def __init__(self, handlers: dict[ActionId, Callable[[Any], None]] | None = None) -> None:
        self._handlers: dict[ActionId, Callable[[Any], None]] = dict(handlers or {})

    def register(self, action: ActionId, handler: Callable[[Any], None]) -> None:
        """Set the handler of ``action``."""
        self._handlers[action] = handler

    def __contains__(self, action: object) -> bool:
        return action in self._handlers

    def dispatch(self, action: str, event: Any = None) -> bool:
        """Run the handler of ``action``; False when there is none."""
        try:
            handler = self._handlers[ActionId(action)]
        except (ValueError, KeyError):
            log.warning("no handler for action %r", action)
            return False
        handler(event)
        return True
