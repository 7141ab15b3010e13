"""Side-panel widths that leave the 3D view room on small screens (projectors).

The dashboard docks its control panel on the left and its results panel on
the right. At their desktop widths (390 px and 540 px) a 1024×768 projector
keeps about 120 px of 3D view (viser's client never squeezes it below
``MIN_CANVAS_PX`` = 120 px) and a 1280×720 one about 340 px.

:func:`layout_for` is the pure rule: the two panels together take at most
``1 - VIEW_SHARE`` of the window, shrinking proportionally but never below
the widths at which their widgets stay usable; when even those do not fit,
the results panel starts minimized (a 36 px rail the user opens with one
click) and the control panel keeps its full width.

viser's public API reports no window size. What it does report is the 3D
canvas's size in each camera message (:attr:`viser.CameraHandle.image_width`,
in device pixels), and the client sends its first camera message as soon as
the canvas exists, before the docked panels inset it: that first width is the
window's width. :class:`ViewportLayout` applies :func:`layout_for` once per
connection, from that first message, through the panel handles' own
``set_width`` / ``minimize`` commands. After that the user's own dragging and
minimizing win (viser treats placement as commands, never as synced state).

On a high-density screen (``devicePixelRatio`` 2) the device-pixel width is
twice the CSS width, so the estimate errs wide and the desktop widths stay:
the failure mode is today's layout, never a cramped one.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError

__all__ = [
    "DESKTOP_LEFT",
    "DESKTOP_RIGHT",
    "MIN_LEFT",
    "MIN_RIGHT",
    "RAIL",
    "TAB_ICONS",
    "VIEW_SHARE",
    "PanelLayout",
    "ViewportLayout",
    "adapt_to_viewport",
    "layout_for",
    "tab_icon",
]

DESKTOP_LEFT = 390  # control panel width on a wide screen [CSS px] (the dashboard's original)
DESKTOP_RIGHT = 540  # results panel width on a wide screen [CSS px]
MIN_LEFT = 290  # narrowest control panel whose slider rows keep label, track and box [CSS px]
MIN_RIGHT = 300  # narrowest results panel whose plots and gains table stay legible [CSS px]
RAIL = 36  # width of a minimized docked panel (viser's client: MINIMIZED_STRIP_PX) [CSS px]
VIEW_SHARE = 0.52  # the 3D view keeps at least this share of the window width (0.5 + divider chrome)


@dataclass(frozen=True)
class PanelLayout:
    """Widths of the two docked panels.

    Attributes
    ----------
    left : int
        Control panel width [CSS px].
    right : int
        Results panel width when expanded [CSS px].
    right_minimized : bool
        The results panel starts minimized to a rail.
    """

    left: int
    right: int
    right_minimized: bool = False

    @property
    def reserved(self) -> int:
        """Window width the panels cover [CSS px]."""
        return self.left + (RAIL if self.right_minimized else self.right)


DESKTOP = PanelLayout(DESKTOP_LEFT, DESKTOP_RIGHT)


def layout_for(window_width: float) -> PanelLayout:
    """The panel layout for a browser window ``window_width`` [CSS px] wide.

    Parameters
    ----------
    window_width : float
        Width of the browser window's page area [CSS px], > 0.

    Returns
    -------
    PanelLayout
        :data:`DESKTOP` when both panels fit in ``(1 - VIEW_SHARE)`` of the
        window; else both shrink in proportion (neither below its minimum);
        else the results panel is minimized and the control panel takes what
        is left, up to its desktop width.

    Raises
    ------
    RipDashError
        If ``window_width`` is not a positive finite number.
    """
    number = isinstance(window_width, int | float) and not isinstance(window_width, bool)
    if not (number and math.isfinite(window_width) and window_width > 0):
        raise RipDashError(f"window width must be a positive number of pixels, got {window_width!r}")
    budget = (1.0 - VIEW_SHARE) * float(window_width)
    if budget >= DESKTOP_LEFT + DESKTOP_RIGHT:
        return DESKTOP
    left = max(MIN_LEFT, math.floor(budget * DESKTOP_LEFT / (DESKTOP_LEFT + DESKTOP_RIGHT)))
    right = math.floor(budget) - left
    if right >= MIN_RIGHT:
        return PanelLayout(left, right)
    left = max(MIN_LEFT, min(DESKTOP_LEFT, math.floor(budget) - RAIL))
    return PanelLayout(left, MIN_RIGHT, right_minimized=True)


class ViewportLayout:
    """Lays out one client's two panels once, for the window its first camera message reveals.

    Parameters
    ----------
    main_panel : viser.MainPanelHandle
        ``client.gui.main_panel`` (docked left).
    panel : viser.PanelHandle
        The results panel (docked right).
    """

    def __init__(self, main_panel: Any, panel: Any) -> None:
        self._main_panel = main_panel
        self._panel = panel
        self._lock = threading.Lock()
        self.layout: PanelLayout | None = None  # what was applied, once it was

    def on_canvas(self, canvas_width: float) -> PanelLayout | None:
        """Take the canvas width [px] of a camera message; lays out on the first one.

        Returns the layout applied now, or None (already laid out, or the width
        is not usable yet).
        """
        if not (math.isfinite(canvas_width) and canvas_width > 0):
            return None
        with self._lock:
            if self.layout is not None:
                return None
            self.layout = layout_for(canvas_width)
        self.apply(self.layout)
        return self.layout

    def apply(self, layout: PanelLayout) -> None:
        """Send ``layout`` to the client (viser placement commands)."""
        self._main_panel.set_width(layout.left)
        self._panel.set_width(layout.right)
        if layout.right_minimized:
            self._panel.minimize()


def adapt_to_viewport(client: Any, panel: Any) -> ViewportLayout:
    """Make ``client``'s panels fit its window: the hook for a private session.

    Call once the session's GUI is built, in the connect callback::

        adapt_to_viewport(client, session.panel)

    Only for a client's own panels: a shared session's panels are server-wide,
    and one window's size must not resize everyone's. Keeps no state outside
    the client's own camera callbacks, which go with the client. Calling it
    twice for one client is harmless (both apply the same layout, once).

    Parameters
    ----------
    client : viser.ClientHandle
        The connected browser tab.
    panel : viser.PanelHandle
        Its results panel (``client.gui.add_panel()``, docked right).
    """
    layout = ViewportLayout(client.gui.main_panel, panel)
    client.camera.on_update(lambda camera: layout.on_canvas(float(camera.image_width)))
    try:  # the first camera message may have come while the session was being built
        width = client.camera.image_width
    except AssertionError:  # viser's way of saying "no camera message yet"
        pass
    else:
        layout.on_canvas(float(width))
    return layout


TAB_ICONS = False
"""Whether tabs carry their icons. Off: viser 1.1 reads a tab icon's SVG from its 1.9 MB
icon zip each time, and rebuilds every tab of a group on each ``add_tab``, so the 8 tab
icons cost 21 zip reads, 80 % of a new tab's server CPU (about 200 ms of 255 ms, py-spy
on ``benchmarks/bench_load.py``): a class of 30 joining at once would stall everyone for
about 6 s. The tab labels say what the icons said."""


def tab_icon(icon: Any) -> Any:
    """``icon`` for a tab if :data:`TAB_ICONS`, else None."""
    return icon if TAB_ICONS else None
