"""Waiting in tests for what another thread or process does (not part of the package)."""

from __future__ import annotations

import time
from collections.abc import Callable


def until(cond: Callable[[], object], timeout: float = 3.0, poll: float = 0.01) -> bool:
    """Poll ``cond`` every ``poll`` [s] until it is true or ``timeout`` [s] has passed; its last value.

    The condition is asked once more at the end, so a slow machine that overslept still sees it.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(poll)
    return bool(cond())
