"""The Live rig tab's refresh: the 3D rig, the charts and the readouts kept up with the telemetry.

A :class:`LiveRefresh` runs one thread per tab, from a connect until the tab leaves the rig or
goes. Every :data:`REFRESH` (30 times a second) it poses the 3D rig at the last telemetry;
every :data:`CHART_EVERY` refreshes it redraws the strip charts and the comparison after a gain
change (simulating the change once enough telemetry has followed it:
:func:`rip_dash.ui.live.twin.simulate_change`); it shows the device's mode and faults as they
change, and every :data:`STATS_EVERY` refreshes the link's statistics. It draws what the tab
(:class:`rip_dash.ui.live.live_view.LiveView`) holds, and calls the tab back for the tab's own
jobs (the holder shown again, a design sent on its own).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any, Protocol

import numpy as np

from rip_dash.controllers import LABELS
from rip_dash.errors import RipDashError
from rip_dash.recording import MIN_ROWS, Recording
from rip_dash.sim.angles import wrap_array
from rip_dash.ui.live import live_plots as lp
from rip_dash.ui.live import texts as tx
from rip_dash.ui.live.feed import Sample
from rip_dash.ui.live.hub import SharedRig
from rip_dash.ui.live.twin import CHANGE_WINDOW, RigDesign, simulate_change
from rip_dash.ui.rig.rig_texts import escape

__all__ = [
    "CHART_EVERY",
    "REFRESH",
    "STATS_EVERY",
    "GainChange",
    "LiveRefresh",
    "RefreshedTab",
    "change_markdown",
    "mode_markdown",
]

log = logging.getLogger("rip_dash.ui")

#: The refresh period of the 3D rig [s]; strip charts every :data:`CHART_EVERY` refreshes, the
#: link's statistics every :data:`STATS_EVERY`.
REFRESH = 1.0 / 30.0
CHART_EVERY = 4
STATS_EVERY = 15


class GainChange:
    """A gain change sent while armed.

    Attributes
    ----------
    sent : RigDesign
        What was sent.
    t : float
        When: the device's clock at the change [s] (the telemetry feed's, unwrapped).
    sim : SimResult or None
        Its simulation from the rig's state at ``t`` (None until enough telemetry has followed).
    failed : bool
        True if it could not be simulated (the tab says why).
    """

    def __init__(self, sent: RigDesign, t: float) -> None:
        self.sent, self.t = sent, t
        self.sim: Any = None
        self.failed = False


class RefreshedTab(Protocol):
    """What :class:`LiveRefresh` reads of its tab: the rig it is at, the last gain change, whether
    the tab has gone, and the widgets it draws (viser handles)."""

    rig: SharedRig | None
    strips: dict[str, Any]
    change_plots: dict[str, Any]
    change_md: Any
    mode_md: Any
    stats_md: Any

    @property
    def change(self) -> GainChange | None: ...

    @property
    def closed(self) -> bool: ...


class LiveRefresh:
    """The refresh thread of one Live rig tab (module docstring).

    Parameters
    ----------
    tab : RefreshedTab
        The tab (read on each refresh: its rig, its gain change, its widgets).
    put : callable
        ``put(handle, attr, value)``: set a widget's property through the page's writer.
    flush : callable
        Send buffered messages now (once per refresh).
    atomic : callable
        A context manager grouping messages (around each change of the 3D rig).
    pose : callable
        ``pose(theta, alpha, mode)``: pose the 3D rig [rad] (mode 0 off, 1 swing-up, 2 balance).
    label : callable
        ``label(text)``: the text above the 3D rig.
    on_charts : callable
        ``on_charts(latest)`` with the last :class:`~rip_dash.ui.live.feed.Sample` (or None),
        after each redraw of the charts.
    on_stats : callable
        ``on_stats()`` before each update of the statistics.
    """

    def __init__(
        self,
        tab: RefreshedTab,
        *,
        put: Callable[[Any, str, Any], None],
        flush: Callable[[], None],
        atomic: Callable[[], AbstractContextManager[Any]],
        pose: Callable[[float, float, int], None],
        label: Callable[[str], None],
        on_charts: Callable[[Sample | None], None],
        on_stats: Callable[[], None],
    ) -> None:
        self._tab = tab
        self._put, self._flush, self._atomic = put, flush, atomic
        self._pose, self._label = pose, label
        self._on_charts, self._on_stats = on_charts, on_stats
        self._thread: threading.Thread | None = None
        self._wake = threading.Event()
        self.refreshes = 0  #: refreshes done (poses, charts)

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        thread = self._thread
        return thread is not None and thread.is_alive()

    def start(self) -> None:
        """Run the thread (a thread still running from before serves the tab's new rig)."""
        self._wake.clear()  # first: a thread still running from before serves the new rig, unhurried
        if self.running:
            return
        self._thread = threading.Thread(target=self._loop, name="rip-dash-live", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        """End the wait before the next refresh now (the tab left its rig or went: the thread ends)."""
        self._wake.set()

    def _loop(self) -> None:
        tab = self._tab
        shown: tuple[Sample | None, int, int] = (None, -1, -1)
        n = 0
        while not tab.closed:
            rig = tab.rig
            if rig is None:
                return
            try:
                shown = self.refresh(rig, n, shown)
            except Exception:  # a closed connection must not kill the loop noisily
                if tab.closed:
                    return
                log.warning("Live rig refresh failed", exc_info=True)
            n += 1
            self._wake.wait(REFRESH)

    def refresh(
        self, rig: SharedRig, n: int, shown: tuple[Sample | None, int, int]
    ) -> tuple[Sample | None, int, int]:
        """The ``n``-th refresh: the 3D rig; every few, the charts, mode, faults and statistics.

        ``shown`` is what the last refresh returned, ``(latest, mode, faults)``: the sample the
        3D rig shows and the mode and faults the tab shows (``-1`` before any).
        """
        latest = rig.feed.latest()
        if latest is not None and latest is not shown[0]:
            mode = int(latest.mode) if latest.mode in (0, 1, 2) else 0
            with self._atomic():
                self._pose(latest.theta, latest.alpha, mode)
        if n % CHART_EVERY == 0:
            self._draw_strips(rig)
            self._draw_change(rig)
            self._on_charts(latest)
        mode = -1 if latest is None else int(latest.mode)
        faults = -1 if latest is None else int(latest.faults)
        if (mode, faults) != shown[1:]:
            self._put(self._tab.mode_md, "content", mode_markdown(latest))
            word = "no telemetry" if latest is None else tx.mode_text(mode)
            with self._atomic():
                self._label(f"live rig · {word}")
        if n % STATS_EVERY == 0:
            self._on_stats()  # the holder may have left
            overruns = getattr(getattr(rig.link, "latest", None), "overruns", None)
            self._put(self._tab.stats_md, "content", tx.stats_markdown(rig.link.stats, overruns))
        self.refreshes += 1
        self._flush()
        return latest, mode, faults

    def _draw_strips(self, rig: SharedRig) -> None:
        window = rig.feed.window(lp.STRIP_SECONDS)
        for key, handle in self._tab.strips.items():
            data = lp.strip_data(window, key)
            self._put(handle, "scales", lp.y_scales(data, (-lp.STRIP_SECONDS, 0.0)))
            self._put(handle, "data", data)

    def _draw_change(self, rig: SharedRig) -> None:
        change = self._tab.change
        if change is None:
            return
        window = rig.feed.window(lp.CHANGE_BEFORE + CHANGE_WINDOW + 1.0)
        if change.sim is None and not change.failed:
            after = window.t >= change.t
            if int(np.count_nonzero(after)) < MIN_ROWS:
                return
            md = self._tab.change_md
            try:
                rec = Recording(
                    window.t[after] - change.t, window.theta[after], window.alpha[after], window.volts[after]
                )
                change.sim = simulate_change(change.sent, rec)
                self._put(md, "content", change_markdown(change.sent, change.sim))
            except RipDashError as exc:
                change.failed = True
                self._put(md, "content", f"✖ cannot simulate the change: {escape(str(exc))}")
        if window.n and window.t[-1] > change.t + CHANGE_WINDOW + 0.5:
            return  # the comparison is complete: it stays on screen as drawn
        for key, handle in self._tab.change_plots.items():
            data = lp.change_data(window, change.t, change.sim, key)
            self._put(handle, "scales", lp.y_scales(data, (-lp.CHANGE_BEFORE, CHANGE_WINDOW)))
            self._put(handle, "data", data)


def mode_markdown(latest: Sample | None) -> str:
    """The tab's line on the device: its mode, angles [°] and voltage [V], and a latched fault."""
    if latest is None:
        return "No telemetry yet."
    text = (
        f"Mode: **{tx.mode_text(latest.mode)}** · θ {math.degrees(latest.theta):+.1f}° · "
        f"α {math.degrees(float(wrap_array(latest.alpha))):+.1f}° · {latest.volts:+.2f} V"
    )
    faults = tx.fault_text(latest.faults)
    if faults:
        text += f"\n\n⚠ **Fault latched:** {faults}. *Disarm* clears it."
    return text


def change_markdown(sent: RigDesign, sim: Any) -> str:
    """The line under the comparison of a gain change: what was sent, and the simulated end [°]."""
    label = LABELS.get(sent.controller, sent.controller)
    end = float(np.degrees(np.abs(sim.x[-1, 1]))) if sim.t.size else float("nan")
    return (
        f"{label} sent while armed: the rig (solid) and the simulation of the same change (dashed), "
        f"from the rig's state at the change; simulated |α| after {sim.t[-1]:g} s: {end:.2f}°."
    )
