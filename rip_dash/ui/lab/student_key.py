"""The browser's student key: :class:`StudentKey` reads it from localStorage, or makes one.

A private session learns its browser's random key (shared by the browser's tabs, under
:data:`STUDENT_KEY`) on a thread of its own, as :mod:`rip_dash.ui.web.restart` does, so a slow or
silent client never holds a viser thread; the key then binds the session's progress.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["STUDENT_KEY", "StudentKey"]

log = logging.getLogger("rip_dash.ui")

STUDENT_KEY = "rip-dash-student"
"""The browser's localStorage key holding its random student key (shared by its tabs)."""
_MAX_KEY = 64  # characters: a longer stored value is not one of ours


class StudentKey:
    """Read one client's student key once and pass it to ``bind``.

    Parameters
    ----------
    bind : callable
        ``bind(key)``, called on the reading thread.
    """

    def __init__(self, bind: Callable[[str], Any]) -> None:
        self._bind = bind
        self.asked = False  #: a read was started (it is started once)

    def read(self, client: Any, timeout: float) -> threading.Thread:
        """Start reading ``client``'s key (a new random key if it has none, stored back)."""
        self.asked = True

        def run() -> None:
            try:
                key = client.local_storage.get_item(STUDENT_KEY, timeout=timeout)
            except TimeoutError:  # a client that never answers: a key for this tab only
                key = None
            except RuntimeError:  # the tab left, or its browser blocks localStorage
                return
            if not key or len(key) > _MAX_KEY:
                key = secrets.token_urlsafe(16)
                try:
                    client.local_storage.set_item(STUDENT_KEY, key)
                except Exception as exc:  # the tab left meanwhile
                    log.debug("student key: %s", exc)
            self._bind(key)

        thread = threading.Thread(target=run, name="rip-dash-lab-student", daemon=True)
        thread.start()
        return thread
