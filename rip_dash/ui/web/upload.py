"""An upload button that lets go of each uploaded file, once the page has said it arrived.

viser keeps an uploaded file's bytes as its upload button's value for as long as the
button lives, and offers no public way to empty it: the dashboard drops them by
replacing the button with a new, empty one in the same place (a folder of its own).

When to replace it matters. viser's page draws the "Uploading <file>" notification from
the upload button's own component: the server acknowledges every part it receives
(``FileTransferPartAck``), the page stores the bytes acknowledged under the *button's*
id, and the component's effect turns that into the notification's progress, and at
100 % into its done state ("File uploaded successfully.", closed by itself after a few
seconds). The last acknowledgement leaves the server just before the upload callback
runs. A callback that removes the button at once sends the removal in the same batch of
messages; the page applies a batch in one frame, so the component is unmounted before
its effect ever sees 100 %, and the notification spins, on every tab of the dashboard,
for as long as the page lives (the replacement has another id and knows nothing of it).

:class:`UploadSlot` therefore replaces the button :data:`RENEW_AFTER` seconds after an
upload, on a timer: by then the page has drawn many frames (a software-rendered page
draws several a second). Uploads in the meantime go through the old button, which is
still there, and the one renewal that follows covers them all.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from rip_dash.errors import RipDashError

__all__ = ["RENEW_AFTER", "UploadSlot"]

RENEW_AFTER = 2.0
"""Delay from an upload to the button's replacement [s]: frames enough for the page to show the
upload's done state first (see the module's docstring)."""


class UploadSlot:
    """The current upload button of one place in the GUI, renewed after each upload.

    Parameters
    ----------
    container : context manager
        Where the buttons go (a ``gui.add_folder(...)`` handle holding only them).
    build : callable
        ``build()`` adds one upload button (in the current container), callbacks attached,
        and returns its handle.
    delay : float
        :data:`RENEW_AFTER` unless given [s], >= 0.

    Raises
    ------
    RipDashError
        If ``delay`` is negative or not a number.
    """

    def __init__(self, container: Any, build: Callable[[], Any], delay: float = RENEW_AFTER) -> None:
        if not delay >= 0.0:
            raise RipDashError(f"upload renewal delay must be >= 0 s, got {delay!r}")
        self._container, self._build, self._delay = container, build, delay
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._closed = False
        with container:
            self._button = build()

    @property
    def button(self) -> Any:
        """The upload button on the page now."""
        return self._button

    @property
    def pending(self) -> bool:
        """True while a renewal waits for its timer."""
        with self._lock:
            return self._timer is not None

    def renew_later(self) -> None:
        """Replace the button after the delay (one renewal covers any uploads meanwhile)."""
        with self._lock:
            if self._closed or self._timer is not None:
                return
            self._timer = threading.Timer(self._delay, self._on_timer)
            self._timer.name = "rip-dash-upload-renew"
            self._timer.daemon = True
            self._timer.start()

    def renew(self) -> None:
        """Replace the button by an empty one now (dropping the uploaded bytes viser holds)."""
        with self._lock:
            if self._closed:
                return
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            self._replace()

    def close(self) -> None:
        """Renew nothing more (the tab has gone)."""
        with self._lock:
            self._closed = True
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None

    def _on_timer(self) -> None:
        with self._lock:
            if self._closed or self._timer is None:
                return
            self._timer = None
            self._replace()

    def _replace(self) -> None:
        """Under the lock: the new button first, then the old one goes."""
        old = self._button
        with self._container:
            self._button = self._build()
        old.remove()
