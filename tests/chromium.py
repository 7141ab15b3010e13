"""How the tests, scripts and benchmarks drive Debian's Chromium headless (not part of the package).

Playwright never downloads a browser here: it launches the system ``chromium``
with SwiftShader for WebGL, and without the background services that would
try to reach the internet (docs/hardware.md §4).
"""

from __future__ import annotations

import re
import shutil
from typing import Any

__all__ = ["CHROMIUM_ARGS", "chromium_path", "launch_chromium", "text_box"]

CHROMIUM_ARGS: tuple[str, ...] = (
    "--no-sandbox",
    # WebGL (and compositing) on SwiftShader, the CPU stand-in for a GPU ...
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    # ... but pages and 2D canvases rastered by Skia on the CPU, as Chrome itself does
    # on a machine whose GPU it cannot use. Rastering them on SwiftShader too cost the
    # 3D view most of its frames whenever the plots redrew (measured with
    # benchmarks/bench_latency.py --playing: 3.5 -> 11.7 frames/s while sliders move).
    "--disable-gpu-rasterization",
    "--disable-accelerated-2d-canvas",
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


def text_box(page: Any, label: str) -> Any:
    """The ``<input>`` of the dashboard's text box labelled ``label`` (a Playwright locator).

    viser's text inputs carry no id tying them to their label, so the box is
    found through the label's row (the Q and R weight boxes are text boxes).
    """
    label_el = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    return label_el.locator("xpath=../../..").locator("input")
