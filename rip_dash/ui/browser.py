"""How rip_dash drives Debian's Chromium headless (tests, screenshot, latency benchmark).

Playwright never downloads a browser here: it launches the system ``chromium``
with SwiftShader for WebGL, and without the background services that would
try to reach the internet (NOTES section 5).
"""

from __future__ import annotations

import shutil
from typing import Any

__all__ = ["CHROMIUM_ARGS", "chromium_path", "launch_chromium"]

CHROMIUM_ARGS: tuple[str, ...] = (
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def chromium_path() -> str | None:
    """The system Chromium, or None when it is not installed."""
    return shutil.which("chromium")


def launch_chromium(playwright: Any, **kwargs: Any) -> Any:
    """Launch headless Chromium from a ``sync_playwright()`` context.

    Raises
    ------
    RuntimeError
        When Debian's ``chromium`` is not installed (``apt-get install chromium``).
    """
    path = chromium_path()
    if path is None:
        raise RuntimeError("chromium is not installed: apt-get install chromium")
    return playwright.chromium.launch(executable_path=path, args=list(CHROMIUM_ARGS), **kwargs)
