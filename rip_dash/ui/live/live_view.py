"""The Live rig tab: the dashboard as the rig's digital twin.

Connect to a port (a rig's serial device, or ``rip-dash emulate``'s pty or tcp address) and the
tab opens a :class:`~rip_dash.link.client.RigLink` to it (shared with other tabs of this process
at the same port: :mod:`rip_dash.ui.live.hub`). From then on:

* the 3D rig follows the telemetry's angles (the playback stands aside:
  :meth:`Player.hold <rip_dash.ui.playback.player.Player.hold>`), and strip charts show the last
  10 s of θ, α and V, with the link's statistics (frames/s, CRC errors, bad frames, lost
  sequence numbers, loop overruns, round trip);
* the device's mode and latched faults are shown as they happen;
* *Send controller* sends the dashboard's current design of the chosen controller (as the rig can
  run it: :func:`rip_dash.ui.live.twin.rig_design`) and *Arm* arms it. Sent while armed (change
  q22, send again, or tick *send each new design*), the rig takes the new gains at a sample
  boundary and the tab draws the simulation of the same change, from the rig's state at the
  change, beside the measurement (:func:`rip_dash.ui.live.twin.simulate_change`);
* *Record* plays an identification experiment open loop and loads the recording into the Rig
  tab, which fits it;
* a Stop button, always visible at the top of the left panel while connected, sends STOP.

Only the tab that holds the rig may send, arm or record; other tabs watch. Bad input and link
errors are one line in the tab (:attr:`LiveView.message`), never a crash.
"""

from __future__ import annotations

import itertools
import logging
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from rip_dash.controllers import LABELS
from rip_dash.errors import RipDashError
from rip_dash.link.protocol import LinkMode
from rip_dash.ui.live import live_plots as lp
from rip_dash.ui.live import texts as tx
from rip_dash.ui.live.experiment import ExperimentJob
from rip_dash.ui.live.experiment_folder import ExperimentFolder
from rip_dash.ui.live.feed import Sample
from rip_dash.ui.live.hub import HUB, LiveError, RigHub, Seat, SharedRig
from rip_dash.ui.live.refresh import REFRESH, GainChange, LiveRefresh
from rip_dash.ui.live.twin import CHANGE_WINDOW, RigDesign, rig_design
from rip_dash.ui.results.results_view import SentCache
from rip_dash.ui.rig.rig_texts import escape

__all__ = ["REFRESH", "SENDABLE", "GainChange", "LiveLink", "LiveView", "stop_button"]

log = logging.getLogger("rip_dash.ui")

#: Controllers the tab can send, as shown -> id.
SENDABLE: dict[str, str] = {LABELS.get(k, k.upper()): k for k in ("lqr", "fsf", "pid")}
_NAMES = itertools.count(1)
_ARMED = (LinkMode.SWING, LinkMode.BALANCE)
_INTERNAL = "internal error (see the server log)"
_INTRO = (
    "Your rig (or `rip-dash emulate`) live: type its port (a serial device such as `/dev/ttyUSB0`, "
    "a pty, or `tcp://127.0.0.1:PORT`) and connect. The 3D rig then follows the rig."
)


@dataclass(frozen=True)
class LiveLink:
    """The session's seams the Live rig tab uses.

    Attributes
    ----------
    current : callable
        ``current() -> (preset, params, design, sim)``: the dashboard's inputs (RipDashError if unusable).
    hold : callable
        ``hold(True)`` hands the 3D rig to this tab, ``hold(False)`` gives it back to the playback.
    pose : callable
        ``pose(theta, alpha, mode)``: pose the 3D rig [rad] (mode 0 off, 1 swing-up, 2 balance).
    record : callable
        ``record(name, csv_bytes) -> bool``: show a recording in the Rig tab.
    fit : callable
        Start the Rig tab's fit of the recording it shows.
    designs_changed : callable
        A token that changes with every new result of the dashboard (for *send each new design*).
    label : callable
        ``label(text)``: the text above the 3D rig.
    """

    current: Callable[[], tuple[str, Any, Any, Any]]
    hold: Callable[[bool], None]
    pose: Callable[[float, float, int], None]
    record: Callable[[str, bytes], bool]
    fit: Callable[[], Any]
    designs_changed: Callable[[], object] = lambda: None
    label: Callable[[str], None] = lambda _: None


def stop_button(gui: viser.GuiApi, order: float | None = None) -> Any:
    """The red Stop of the rig (hidden until a tab connects), at ``order`` in its container."""
    return gui.add_button("■ STOP the rig", color="red", visible=False, order=order, hint="0 V now (STOP)")


class LiveView:
    """The Live rig tab's widgets and what they do (build it inside the tab).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build.
    cache : SentCache
        The page's writer (closed when the tab goes).
    link : LiveLink
        The session's seams.
    stop : viser button handle
        The Stop button (:func:`stop_button`, made where it is always seen).
    hub : RigHub, optional
        Who holds which rig (this module's ``HUB`` when None: the process's,
        :data:`rip_dash.ui.live.hub.HUB`).
    name : str, optional
        This tab's name in other tabs' messages (``tab N`` in the order tabs were made).
    atomic, flush : callable
        Group messages; send buffered messages now.
    container : viser container handle, optional
        The tab this view is built in: given, only the port, Connect and the status lines are
        made at once, and the rest (charts, controller, experiment) at the first connect, inside
        it; None: everything now.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        cache: SentCache,
        link: LiveLink,
        stop: Any,
        *,
        hub: RigHub | None = None,
        name: str | None = None,
        atomic: Callable[[], AbstractContextManager[Any]] = nullcontext,
        flush: Callable[[], None] = lambda: None,
        container: Any = None,
    ) -> None:
        self.gui, self._cache, self._link = gui, cache, link
        self._container, self._built = container, False
        self._hub = hub if hub is not None else HUB
        self._atomic, self._flush = atomic, flush
        self.seat = Seat(name if name is not None else f"tab {next(_NAMES)}")
        self.rig: SharedRig | None = None
        self._lock = threading.RLock()  # one command at a time; the refresh reads under it briefly
        self._closed = False
        self._change: GainChange | None = None
        self._sent: RigDesign | None = None
        self._token: object = None
        self.experiments: ExperimentFolder | None = None  #: the experiment folder, once built
        self.stop_button = stop
        stop.on_click(lambda _: self._guarded(self.stop_rig))
        self._build(gui)
        self.refresher = LiveRefresh(
            self,
            put=self._put,
            flush=flush,
            atomic=atomic,
            pose=link.pose,
            label=link.label,
            on_charts=self._maybe_auto_send,
            on_stats=self._show_role,
        )  #: the refresh thread (from a connect until the tab leaves the rig)

    # ------------------------------------------------------------------ building
    def _build(self, gui: viser.GuiApi) -> None:
        gui.add_markdown(_INTRO)
        self.port = gui.add_text("Port", "", hint="a serial device, a pty, or tcp://HOST:PORT")
        self.connect_button = gui.add_button("Connect")
        self.connect_button.on_click(lambda _: self._guarded(self.connect, self.port.value))
        self.disconnect_button = gui.add_button("Disconnect", disabled=True)
        self.disconnect_button.on_click(lambda _: self._guarded(self.disconnect))
        self.take_button = gui.add_button("Take the rig", visible=False, hint="nobody holds it: drive it")
        self.take_button.on_click(lambda _: self._guarded(self.take))
        self.message = gui.add_markdown("")  #: one line: what the last action did, or why not
        self.info_md = gui.add_markdown("Not connected.")  #: the device, and this tab's role
        if self._container is None:
            self._build_rig(gui)

    def _build_rig(self, gui: viser.GuiApi) -> None:
        """The widgets of a connected tab (made at the first connect when the tab has a container:
        a classroom's tabs that never connect do not pay for them)."""
        self._built = True
        self.mode_md = gui.add_markdown("")  #: the device's mode and latched faults
        self.stats_md = gui.add_markdown("")  #: the link's statistics
        self.strips = {
            key: gui.add_uplot(
                (np.zeros(1), np.zeros(1)),
                lp.strip_series(key),
                title=title,
                axes=({"label": "t − now [s]"}, {"label": ylabel, "size": 50}),
                scales=lp.y_scales((np.zeros(1), np.zeros(1)), (-lp.STRIP_SECONDS, 0.0)),
                aspect=3.2,
                legend={"show": False},
            )
            for key, (title, ylabel) in lp.STRIPS.items()
        }
        with gui.add_folder("Controller"):
            self.controller = gui.add_dropdown("Controller", tuple(SENDABLE), initial_value="LQR")
            self.send_button = gui.add_button("Send controller", disabled=True)
            self.send_button.on_click(lambda _: self._guarded(self.send))
            self.arm_button = gui.add_button("Arm", disabled=True)
            self.arm_button.on_click(lambda _: self._guarded(self.arm))
            self.disarm_button = gui.add_button("Disarm", disabled=True)
            self.disarm_button.on_click(lambda _: self._guarded(self.disarm))
            self.auto_send = gui.add_checkbox(
                "Send each new design while armed", False, hint="live tuning: each design change is sent"
            )
            self.sent_md = gui.add_markdown("")  #: what was sent last
        with gui.add_folder("After a gain change: rig and simulation"):
            self.change_md = gui.add_markdown("Send a controller while the rig balances to compare.")
            self.change_plots = {
                key: gui.add_uplot(
                    (np.zeros(1), np.zeros(1), np.zeros(1)),
                    lp.change_series(key),
                    title=lp.CHANGE_TITLES[key],
                    axes=({"label": "t − change [s]"}, {"label": lp.STRIPS[key][1], "size": 50}),
                    scales=lp.y_scales((np.zeros(1), np.zeros(1)), (-lp.CHANGE_BEFORE, CHANGE_WINDOW)),
                    aspect=2.6,
                )
                for key in ("alpha", "volts")
            }
        self.experiments = ExperimentFolder(
            gui, put=self._put, flush=self._flush, record=self._link.record, fit=self._link.fit
        )
        self.record_button = self.experiments.button
        self.record_button.on_click(lambda _: self._guarded(self.record))

    # ------------------------------------------------------------------ public seams
    @property
    def connected(self) -> bool:
        """True while this tab is at a rig."""
        return self.rig is not None

    @property
    def holds(self) -> bool:
        """True if this tab holds the rig it is at."""
        rig = self.rig
        return rig is not None and rig.holds(self.seat)

    @property
    def built(self) -> bool:
        """True once the connected tab's widgets exist (charts, controller, experiment)."""
        return self._built

    @property
    def refreshing(self) -> bool:
        """True while the refresh thread runs (from a connect until the tab leaves the rig)."""
        return self.refresher.running

    @property
    def refreshes(self) -> int:
        """Refreshes done (poses, charts)."""
        return self.refresher.refreshes

    @property
    def closed(self) -> bool:
        """True once the browser tab has gone (:meth:`stop`)."""
        return self._closed

    @property
    def change(self) -> GainChange | None:
        """The last gain change sent while armed (its design, time and simulation), or None."""
        return self._change

    def connect(self, port: str) -> bool:
        """Connect to the rig on ``port`` (hold it if no tab does); True if connected."""
        with self._lock:
            if self._closed:
                return False
            if self.rig is not None:
                if self.rig.port == port.strip():
                    return True
                self._leave()
            self._say(f"connecting to **{escape(port.strip())}**…")
            self._flush()
            try:
                rig = self._hub.join(port, self.seat)
            except RipDashError as exc:
                return self._refuse(f"could not connect: {escape(str(exc))}")
            if not self._built:
                with self._container:
                    self._build_rig(self.gui)
            self.rig = rig
            self._change, self._sent, self._token = None, None, self._link.designs_changed()
            self._link.hold(True)
            self._show_role()
            self._say(f"✔ connected to **{escape(rig.port)}**")
            self.refresher.start()
        self._flush()
        return True

    def disconnect(self) -> None:
        """Leave the rig (a holder's leaving disarms it); the 3D rig returns to the simulation."""
        with self._lock:
            if self.rig is None:
                return
            self._leave()
            self._say("disconnected")
        self._flush()

    def take(self) -> bool:
        """Hold the rig if no tab does; True if this tab holds it now."""
        with self._lock:
            if self.rig is None:
                return self._refuse("connect first")
            if not self.rig.take(self.seat):
                return self._refuse("another tab holds the rig")
            self._show_role()
            self._say("✔ this tab holds the rig")
        self._flush()
        return True

    def send(self) -> RigDesign | None:
        """Send the dashboard's current design of the chosen controller; the design sent, or None."""
        with self._lock:
            try:
                rig = self._holding()
                _, params, design, sim = self._link.current()
                controller = SENDABLE[str(self.controller.value)]
                sent = rig_design(params, design, sim, rig.info, controller)
                before = rig.feed.latest()
                rig.link.send_controller(sent.spec)
            except RipDashError as exc:
                self._refuse(f"not sent: {escape(str(exc))}")
                return None
            self._sent = sent
            latest = rig.feed.latest()
            if before is not None and before.mode in _ARMED and latest is not None:
                self._change = GainChange(sent, latest.t)
                self._put(self.change_md, "content", "measuring the change…")
            notes = f" ({'; '.join(sent.notes)})" if sent.notes else ""
            self._put(self.sent_md, "content", f"sent **{LABELS.get(controller, controller)}**{notes}")
            self._say(f"✔ sent {LABELS.get(controller, controller)}: the rig took it at a sample boundary")
        self._flush()
        return sent

    def arm(self) -> bool:
        """Arm the controller sent; True if the rig armed (a refusal is a message saying why)."""
        return self._command("arm", "✔ armed")

    def disarm(self) -> bool:
        """Disarm: 0 V, faults cleared, mode off."""
        return self._command("disarm", "✔ disarmed: 0 V, faults cleared")

    def stop_rig(self) -> bool:
        """STOP: 0 V now. Any tab at the rig may."""
        with self._lock:
            rig = self.rig
            if rig is None:
                return self._refuse("not connected")
            if self.experiments is not None:
                self.experiments.cancel()
            try:
                rig.stop()
            except RipDashError as exc:
                return self._refuse(f"STOP failed: {escape(str(exc))}: the rig's watchdog stops it")
            self._say("■ stopped: 0 V")
        self._flush()
        return True

    def record(self) -> ExperimentJob | None:
        """Start the chosen identification experiment (into the Rig tab); the job, or None."""
        with self._lock:
            try:
                rig = self._holding()
                assert self.experiments is not None  # built at the connect
                job = self.experiments.start(rig)
            except RipDashError as exc:
                self._refuse(f"not recorded: {escape(str(exc))}")
                return None
        self._flush()
        return job

    def stop(self) -> None:
        """The browser tab has gone: leave the rig; nothing more is sent."""
        with self._lock:
            self._closed = True
            if self.rig is not None:
                self._leave(quiet=True)
        self.refresher.wake()

    # ------------------------------------------------------------------ internals
    def _guarded(self, action: Callable[..., Any], *args: Any) -> None:
        """Run a widget's action on viser's thread; a bug is a line in the page, never a dead tab."""
        if self._closed:
            return
        try:
            action(*args)
        except Exception:
            log.exception("Live rig action failed")
            self._say(f"✖ {_INTERNAL}")
            self._flush()

    def _put(self, handle: Any, attr: str, value: Any) -> None:
        self._cache.put(handle, attr, value)

    def _say(self, text: str) -> None:
        self._put(self.message, "content", text)

    def _refuse(self, text: str) -> bool:
        self._say(f"✖ {text}")
        self._flush()
        return False

    def _holding(self) -> SharedRig:
        rig = self.rig
        if rig is None:
            raise LiveError("connect to a rig first")
        rig.require(self.seat)
        return rig

    def _command(self, what: str, done: str) -> bool:
        with self._lock:
            try:
                rig = self._holding()
                getattr(rig.link, what)()
            except RipDashError as exc:
                return self._refuse(f"{what} refused: {escape(str(exc))}")
            self._say(done)
        self._flush()
        return True

    def _show_role(self) -> None:
        rig = self.rig
        if rig is None:
            return
        holds = rig.holds(self.seat)
        holder = rig.holder
        if holds:
            role = "**This tab holds the rig.**"
        elif holder is None:
            role = "Nobody holds the rig: *Take the rig* to drive it."
        else:
            role = f"Watching: {escape(holder.name)} holds the rig (this tab cannot arm)."
        self._put(self.info_md, "content", tx.info_markdown(rig.port, rig.info, role))
        for button in (self.send_button, self.arm_button, self.disarm_button, self.record_button):
            self._put(button, "disabled", not holds)
        self._put(self.take_button, "visible", holder is None)
        self._put(self.connect_button, "disabled", False)
        self._put(self.disconnect_button, "disabled", False)
        self._put(self.stop_button, "visible", True)

    def _leave(self, quiet: bool = False) -> None:
        """Leave the rig (under the lock)."""
        rig, self.rig = self.rig, None
        self.refresher.wake()
        if self.experiments is not None:
            self.experiments.cancel()
        if rig is not None:
            self._hub.leave(rig, self.seat)
        self._link.hold(False)
        if quiet:
            return
        self._put(self.info_md, "content", "Not connected.")
        self._put(self.mode_md, "content", "")
        for button in (self.send_button, self.arm_button, self.disarm_button, self.record_button):
            self._put(button, "disabled", True)
        self._put(self.take_button, "visible", False)
        self._put(self.disconnect_button, "disabled", True)
        self._put(self.stop_button, "visible", False)

    # ------------------------------------------------------------------ the refresh's hooks
    def _maybe_auto_send(self, latest: Sample | None) -> None:
        token = self._link.designs_changed()
        if token is self._token:
            return
        self._token = token
        if self.auto_send.value and self.holds and latest is not None and latest.mode in _ARMED:
            self.send()
