"""What the dashboard's buttons and choices do, dispatched by stable ids.

Every action has an id (:class:`ActionId`); widgets translate their labels to
ids once, where they are built, and :class:`ActionTable` maps an id to its
handler. Nothing here compares label text at dispatch time, so relabelling a
button (or the Pause button reading "Play") cannot change what it does.

:class:`Setup` holds what the dashboard computes from besides the widget
values: the preset, its plant and the tap. :class:`Actions` implements the
handlers on the session's parts.
"""

from __future__ import annotations

import enum
import json
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import viser

from rip_dash.design import DesignSpec, default_design
from rip_dash.errors import RipDashError
from rip_dash.export import EXPORT_FORMATS, default_filename, export_text, load_json
from rip_dash.params import DEFAULT_ENCODER_COUNTS, PRESETS, PlantParams, preset_info
from rip_dash.ui.controls import (
    CONTROL_BY_NAME,
    check_value,
    control_ranges,
    default_values,
    preset_values,
    values_from_specs,
)
from rip_dash.ui.panel import ControlPanel
from rip_dash.ui.playback import Toggle
from rip_dash.ui.player import Player
from rip_dash.ui.scene import Rig
from rip_dash.ui.state import Results

__all__ = [
    "EXPORT_LABELS",
    "EXPORT_WAIT",
    "MAX_OWN_PLANTS",
    "MAX_PLANT_LABEL",
    "MAX_UPLOAD_BYTES",
    "REPORT_LABEL",
    "TAP_END_GUARD",
    "TAP_PREROLL",
    "ActionId",
    "ActionTable",
    "Actions",
    "ExportPanel",
    "Setup",
]

log = logging.getLogger("rip_dash.ui")

EXPORT_WAIT = 1.0  # an export waits at most this long [s] for a recompute in progress
TAP_PREROLL = 0.3  # after a tap the rig replays from this long [s] before it
TAP_END_GUARD = 1.5  # a tap needs this much run after it [s]; later, it goes to min(1 s, duration / 2)
TAP_DEFAULT = 3.0  # tap size without a tap control [rad/s]
MAX_UPLOAD_BYTES = 1024 * 1024
MAX_OWN_PLANTS = 4  # fitted or loaded plants the preset dropdown offers besides the built-in ones
MAX_PLANT_LABEL = 48  # a loaded file's name for its plant is shown at most this long [characters]
"""Largest file the upload button accepts [bytes] (1 MB): an export is a few kB. Larger files are
refused before they are decoded, and no uploaded content is kept once it has been read."""
_SWINGUP_MIN_DURATION = 10.0  # the swing-up scenario simulates at least this long [s]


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


#: Download buttons: export format -> label.
EXPORT_LABELS: dict[str, str] = {"json": "JSON", "m": "MATLAB", "h": "C header", "py": "Python"}
REPORT_LABEL = "HTML report"  # the download button of rip_dash.report's page


class ActionTable:
    """Handlers by :class:`ActionId`.

    ``dispatch(id, event)`` calls the handler registered for ``id`` with the
    widget event (or None when called from Python). An id without a handler
    is logged and ignored: a stale click must not raise inside viser.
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


@dataclass
class Setup:
    """Inputs of the computation that are not widget values."""

    preset: str
    params: PlantParams  # the preset's (or a loaded file's) plant; Vmax comes from the widgets
    tap: tuple[float, float] | None = None  # (time [s], size [rad/s]) of a tap on the pendulum
    counts: int = DEFAULT_ENCODER_COUNTS  # the preset's (or a loaded file's) encoder counts/rev


class ExportPanel:
    """The Export tab's widgets (build it inside the tab); clicks go to ``dispatch(id, event)``.

    viser keeps an uploaded file's bytes as the upload button's value until the tab closes,
    and offers no public way to empty it; :meth:`renew_upload` replaces the button by a new,
    empty one in the same place (its own folder), so no upload stays in memory.
    """

    def __init__(self, gui: viser.GuiApi, dispatch: Callable[[str, Any], Any]) -> None:
        self.gui, self._dispatch = gui, dispatch
        gui.add_markdown("Download the current gains and the inputs that made them, or a report of it all.")
        labels = (*(EXPORT_LABELS[f] for f in EXPORT_FORMATS), REPORT_LABEL)
        self.downloads = gui.add_button_group("download", labels)
        ids = {EXPORT_LABELS[f]: f"export_{f}" for f in EXPORT_FORMATS} | {
            REPORT_LABEL: ActionId.EXPORT_REPORT
        }
        self.downloads.on_click(lambda e: dispatch(ids.get(self.downloads.value, ""), e))
        self._load_folder = gui.add_folder("Load a saved file")
        with self._load_folder:
            self.upload = self._add_upload()
        self.message = gui.add_markdown("")

    def _add_upload(self) -> Any:
        upload = self.gui.add_upload_button(
            "Load a saved JSON",
            icon=viser.Icon.UPLOAD,
            mime_type="application/json",
            hint=f"A JSON export or preset file, at most {MAX_UPLOAD_BYTES // (1024 * 1024)} MB.",
        )
        upload.on_upload(lambda e: self._dispatch(ActionId.UPLOAD, e))
        return upload

    def renew_upload(self) -> None:
        """Replace the upload button by an empty one (dropping the uploaded bytes viser holds)."""
        old = self.upload
        with self._load_folder:
            self.upload = self._add_upload()
        old.remove()


class Actions:
    """The handlers, on one session's parts; :attr:`table` dispatches them.

    Parameters
    ----------
    setup : Setup
        Changed by preset, tap and load.
    panel : ControlPanel
        The inputs.
    player : Player
        The rig's playback.
    rig : Rig
        Redrawn for a new plant.
    export : ExportPanel
        Where export and upload report.
    request : callable
        Ask for a recompute.
    wait_idle : callable
        ``wait_idle(timeout)``: wait for a recompute in progress.
    results : callable
        The latest results, or None.
    show_error : callable
        Report bad input in the status line.
    flush : callable
        Send buffered messages now.
    """

    def __init__(
        self,
        setup: Setup,
        panel: ControlPanel,
        player: Player,
        rig: Rig,
        export: ExportPanel,
        *,
        request: Callable[[], None],
        wait_idle: Callable[[float], bool],
        results: Callable[[], Results | None],
        show_error: Callable[[str], None],
        flush: Callable[[], None] = lambda: None,
    ) -> None:
        self.setup, self.panel, self.player, self.rig, self.export = setup, panel, player, rig, export
        self._request, self._wait_idle, self._results = request, wait_idle, results
        self._show_error, self._flush = show_error, flush
        self._loading = False
        self._report: Future[str | None] | None = None  # the HTML report being built
        #: The session's own plants (fitted in the Rig tab, loaded from a file), offered in the
        #: preset dropdown after the built-in presets: label -> (plant, encoder counts/rev).
        self.own_plants: dict[str, tuple[PlantParams, int]] = {}
        self.table = ActionTable(
            {
                ActionId.PAUSE: lambda _: player.handle(Toggle()),
                ActionId.RESTART: lambda _: player.seek(0.0, play=True),
                ActionId.TAP: lambda _: self.tap(),
                ActionId.CLEAR_TAP: lambda _: self.clear_tap(),
                ActionId.UPLOAD: self.upload,
                ActionId.PRESET: lambda _: self.preset(),
                ActionId.SCENARIO: lambda _: self.scenario(),
                ActionId.RESET: lambda _: self.reset(),
                ActionId.EXPORT_REPORT: self.report,
            }
        )
        for fmt in EXPORT_FORMATS:
            self.table.register(ActionId(f"export_{fmt}"), lambda e, f=fmt: self.download(f, e))
        panel.report_rejections_to(show_error)
        if setup.preset in PRESETS:  # the starting preset's encoders and slider ranges
            setup.counts = preset_info(setup.preset).encoder_counts
            if panel.values().get("counts") != setup.counts:
                panel.apply({"counts": setup.counts})
        self._follow_plant(setup.params)

    def dispatch(self, action: str, event: Any = None) -> bool:
        """Run the action ``action`` (an :class:`ActionId` value)."""
        return self.table.dispatch(action, event)

    # ------------------------------------------------------------------ playback
    def tap(self) -> None:
        """Tap the pendulum now (a step in α̇) and replay from just before the tap."""
        values = self.panel.values()
        try:  # a NaN from the socket must not be stored in the tap, where no slider mends it
            size = check_value(CONTROL_BY_NAME["tap"], values.get("tap", TAP_DEFAULT))
            duration = check_value(CONTROL_BY_NAME["duration"], values["duration"])
        except RipDashError as exc:
            self._show_error(str(exc))
            return
        t = self.player.playback_time
        t_tap = t if t < duration - TAP_END_GUARD else min(1.0, duration / 2)
        self.setup.tap = (round(t_tap, 3), size)
        self._request()
        self.player.seek(max(0.0, t_tap - TAP_PREROLL), play=True)

    def clear_tap(self) -> None:
        """Take the tap away."""
        self.setup.tap = None
        self._request()

    # ------------------------------------------------------------------ choices
    def scenario(self) -> None:
        """The user chose a scenario: its initial state, and play it from the start."""
        values = self.panel.values()
        swing = values["scenario"] == "swingup"
        changes: dict[str, float] = (
            {"alpha0": 180.0, "alphadot0": 0.0, "theta0": 0.0, "thetadot0": 0.0} if swing else {"alpha0": 5.0}
        )
        duration = float(values["duration"])
        changes["duration"] = max(_SWINGUP_MIN_DURATION, duration) if swing else duration
        self.setup.tap = None
        self.panel.apply(changes)
        self._request()
        self.player.seek(0.0, play=True)

    def reset(self) -> None:
        """Every input back to the defaults of the current plant (the preset's or a loaded file's)."""
        try:
            self.panel.apply(default_values(self.setup.params, self.setup.counts))
        except RipDashError as exc:  # a plant whose swing-up defaults cannot be computed
            self._show_error(str(exc))

    def _offer(self, label: str, params: PlantParams, counts: int) -> tuple[str, ...]:
        """The preset dropdown's choices once ``label`` is the plant: the built-in presets, then
        the session's own plants, ``label`` among them unless it is built in (at most
        :data:`MAX_OWN_PLANTS`, the oldest dropped first)."""
        if label not in PRESETS:
            self.own_plants.pop(label, None)
            self.own_plants[label] = (params, counts)
            while len(self.own_plants) > MAX_OWN_PLANTS:
                del self.own_plants[next(iter(self.own_plants))]
        return (*PRESETS, *self.own_plants)

    def _follow_plant(self, params: PlantParams) -> None:
        """Slider ranges that follow the plant (:func:`rip_dash.ui.controls.control_ranges`)."""
        self.panel.set_ranges(control_ranges(params))

    def preset(self) -> None:
        """A new preset was chosen: its plant (the rig redrawn), its design defaults (the swing-up
        scaled to it), its voltage limit and encoders, and slider ranges that follow it."""
        if self._loading:  # load_state sets the preset itself
            return
        name = self.panel.preset_name
        if name in self.own_plants:  # a plant fitted or loaded earlier in this session, chosen again
            self.use_plant(name, *self.own_plants[name])
            return
        if name not in PRESETS:  # never a path: the panel accepts only its own choices
            self._show_error(f"unknown preset {name[:40]!r}; built-in presets: {', '.join(PRESETS)}")
            return
        try:
            info = preset_info(name)
        except RipDashError as exc:
            self._show_error(str(exc))
            return
        self.use_plant(name, info.params, info.encoder_counts)

    def use_plant(self, label: str, params: PlantParams, counts: int) -> bool:
        """Make ``params`` the session's plant as choosing a preset does (the Rig tab's fitted plant).

        The rig is redrawn; the plant's inputs (the Plant folder), its design defaults (every
        controller redesigned on it, the swing-up scaled to it) and its encoders ``counts``
        are applied, the slider ranges follow it; the scenario and the loop's sampling stay.
        ``label`` names it in the page and in exports. False (and a message) if its design
        defaults cannot be computed.
        """
        try:
            values = preset_values(params, counts)
        except RipDashError as exc:
            self._show_error(str(exc))
            return False
        self.setup.preset, self.setup.params, self.setup.counts = label, params, counts
        self.panel.show_plant(label, params, self._offer(label, params, counts))
        self.rig.set_lengths(params.r, params.L)
        self.panel.apply(values)
        self._follow_plant(params)
        self._request()
        return True

    # ------------------------------------------------------------------ files
    def download(self, fmt: str, event: Any = None) -> str | None:
        """Export the current results as ``fmt``; sends the file to the clicking tab. Returns the text."""
        self._wait_idle(EXPORT_WAIT)
        res = self._results()
        if res is None:
            self.export.message.content = "✖ nothing to export yet"
            return None
        try:
            text = export_text(fmt, res.designs, sim=res.sim, preset=self.setup.preset)
        except RipDashError as exc:
            self.export.message.content = f"✖ export failed: {exc}"
            return None
        name = default_filename(fmt)
        client = getattr(event, "client", None)
        if client is not None:
            client.send_file_download(name, text.encode("utf-8"), save_immediately=True)
        self.export.message.content = f"✔ downloaded **{name}** ({len(text)} bytes)"
        self._flush()
        return text

    def report(self, event: Any = None) -> Future[str | None]:
        """Build the HTML report of the current inputs off viser's thread (it takes about a second:
        the sweeps) and send it to the clicking tab; the future gives its text (None on failure)."""
        if self._report is not None and not self._report.done():
            self.export.message.content = "the HTML report is still being built…"
            self._flush()
            return self._report
        future: Future[str | None] = Future()
        self._report = future
        self.export.message.content = "building the HTML report (robustness and region of attraction)…"
        self._flush()

        def build() -> None:
            try:
                future.set_result(self._build_report(getattr(event, "client", None)))
            except BaseException as exc:  # a bug: logged, and the page says so
                log.exception("HTML report failed")
                self.export.message.content = "✖ the HTML report failed (internal error, see the server log)"
                self._flush()
                future.set_exception(exc)

        threading.Thread(target=build, name="rip-dash-report", daemon=True).start()
        return future

    def _build_report(self, client: Any) -> str | None:
        from rip_dash.report import REPORT_FILENAME, build_report  # plotly: on the first report only

        self._wait_idle(EXPORT_WAIT)
        res = self._results()
        if res is None:
            self.export.message.content = "✖ nothing to report yet"
            self._flush()
            return None
        try:
            text = build_report(
                res.params, res.designs.spec, res.sim, preset=self.setup.preset, skip_failed_sweeps=True
            )
        except RipDashError as exc:
            self.export.message.content = f"✖ the HTML report failed: {exc}"
            self._flush()
            return None
        data = text.encode("utf-8")
        if client is not None:
            client.send_file_download(REPORT_FILENAME, data, save_immediately=True)
        self.export.message.content = f"✔ downloaded **{REPORT_FILENAME}** ({len(data) / 1e6:.1f} MB)"
        self._flush()
        return text

    def upload(self, event: Any = None) -> None:
        """Load the uploaded JSON file (a message in the page when it cannot be); keep no bytes."""
        target = getattr(event, "target", None)
        file = (target if target is not None else self.export.upload).value
        self.export.renew_upload()
        self.load_file(file.name, file.content)

    def load_file(self, name: str, content: bytes) -> bool:
        """Load a saved JSON export given as bytes; True if it was loaded.

        Files over :data:`MAX_UPLOAD_BYTES` are refused before they are decoded.
        """
        name = name if len(name) <= 80 else name[:80] + "…"
        if len(content) > MAX_UPLOAD_BYTES:
            self.export.message.content = (
                f"✖ could not load **{name}**: {len(content) / (1024 * 1024):.1f} MB is over the "
                f"{MAX_UPLOAD_BYTES // (1024 * 1024)} MB limit of an upload"
            )
            self._flush()
            return False
        try:
            state = load_json(content.decode("utf-8"))
        except UnicodeDecodeError:
            self.export.message.content = f"✖ could not load **{name}**: not UTF-8 text"
            self._flush()
            return False
        except RipDashError as exc:
            self.export.message.content = f"✖ could not load **{name}**: {exc}"
            self._flush()
            return False
        design, sim = state.design, state.sim
        data = json.loads(content)  # valid: load_json read it
        try:
            if data.get("design") is None:  # a preset file: the plant's own design defaults
                design = default_design(state.params)
            if data.get("sim") is None and isinstance(data.get("encoder_counts"), int):
                sim = sim.replace(counts=data["encoder_counts"])
        except RipDashError as exc:
            self.export.message.content = f"✖ could not load **{name}**: {exc}"
            self._flush()
            return False
        self.load_state(state.preset, state.params, design, sim)
        self.export.message.content = f"✔ loaded **{name}** (preset {self.setup.preset})"
        self._flush()
        return True

    def load_state(self, preset: str, params: PlantParams, design: DesignSpec, sim: Any) -> None:
        """Make the dashboard show a saved state (plant, design and simulation inputs)."""
        preset = " ".join(preset.split())  # a file's name for its plant, shown in the preset dropdown
        if len(preset) > MAX_PLANT_LABEL:
            preset = preset[: MAX_PLANT_LABEL - 1] + "…"
        self._loading = True
        try:
            self.setup.preset, self.setup.params, self.setup.tap = preset, params, None
            self.setup.counts = sim.counts
            self.panel.show_plant(preset, params, self._offer(preset, params, sim.counts))
            self.rig.set_lengths(params.r, params.L)
            self.panel.apply(values_from_specs(params, design, sim))
            self._follow_plant(params)
        finally:
            self._loading = False
        self._request()
        self.player.seek(0.0, play=True)
