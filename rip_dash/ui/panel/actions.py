"""What the dashboard's buttons and choices do, dispatched by stable ids.

Every action has an id (:class:`~rip_dash.ui.panel.dispatch.ActionId`), and an
:class:`~rip_dash.ui.panel.dispatch.ActionTable` maps it to its handler (both in
:mod:`rip_dash.ui.panel.dispatch`, re-exported here). :class:`Setup` holds what the
dashboard computes from besides the widget values: the preset, its plant and the
tap. :class:`Actions` implements the handlers on the session's parts: the
playback buttons, the tap, the scenario, reset and the plant (a preset, a fitted
plant, a loaded file's state). The file actions (downloads, the HTML report,
uploads) are a :class:`~rip_dash.ui.panel.files.Files` it composes and delegates to;
that module's names are re-exported here too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from rip_dash.design import DesignSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import DEFAULT_ENCODER_COUNTS, PRESETS, PlantParams, preset_info
from rip_dash.ui.panel.controls import CONTROL_BY_NAME
from rip_dash.ui.panel.dispatch import ActionId, ActionTable
from rip_dash.ui.panel.files import (
    EXPORT_LABELS,
    EXPORT_WAIT,
    MAX_UPLOAD_BYTES,
    REPORT_LABEL,
    ExportPanel,
    Files,
)
from rip_dash.ui.panel.panel import ControlPanel
from rip_dash.ui.panel.values import (
    DEFAULT_FILTER_HZ,
    check_value,
    control_ranges,
    default_values,
    preset_values,
    values_from_specs,
)
from rip_dash.ui.playback.playback import Toggle
from rip_dash.ui.playback.player import Player
from rip_dash.ui.playback.scene import Rig
from rip_dash.ui.results.state import Results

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

TAP_PREROLL = 0.3  # after a tap the rig replays from this long [s] before it
TAP_END_GUARD = 1.5  # a tap needs this much run after it [s]; later, it goes to min(1 s, duration / 2)
TAP_DEFAULT = 3.0  # tap size without a tap control [rad/s]
MAX_OWN_PLANTS = 4  # fitted or loaded plants the preset dropdown offers besides the built-in ones
MAX_PLANT_LABEL = 48  # a loaded file's name for its plant is shown at most this long [characters]
_SWINGUP_MIN_DURATION = 10.0  # the swing-up scenario simulates at least this long [s]


@dataclass
class Setup:
    """Inputs of the computation that are not widget values."""

    preset: str
    params: PlantParams  # the preset's (or a loaded file's) plant; Vmax comes from the widgets
    tap: tuple[float, float] | None = None  # (time [s], size [rad/s]) of a tap on the pendulum
    counts: int = DEFAULT_ENCODER_COUNTS  # the preset's (or a loaded file's) encoder counts/rev
    estimator: str = "true"  # the preset's (or a loaded file's) estimator, which a reset restores
    filter_hz: float = DEFAULT_FILTER_HZ  # and its derivative filter's cutoff [Hz]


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
        Where the file actions report (:attr:`files` writes it).
    request : callable
        Ask for a recompute.
    wait_idle : callable
        ``wait_idle(timeout)``: wait for a recompute in progress (before an export).
    results : callable
        The latest results, or None.
    show_error : callable
        Report bad input in the status line.
    report_sweeps : callable, optional
        The HTML report's sweep sizes (:class:`rip_dash.ui.panel.files.Files`).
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
        report_sweeps: Callable[[], Mapping[str, Any]] | None = None,
        flush: Callable[[], None] = lambda: None,
    ) -> None:
        self.setup, self.panel, self.player, self.rig = setup, panel, player, rig
        self._request, self._show_error = request, show_error
        self._loading = False
        #: Downloads, the HTML report and uploads; a loaded file's state comes back to :meth:`load_state`.
        self.files = Files(
            export,
            preset=lambda: setup.preset,
            wait_idle=wait_idle,
            results=results,
            load_state=self.load_state,
            report_sweeps=report_sweeps,
            flush=flush,
        )
        #: The session's own plants (fitted in the Rig tab, loaded from a file), offered in the
        #: preset dropdown after the built-in presets: label -> (plant, encoder counts/rev).
        self.own_plants: dict[str, tuple[PlantParams, int]] = {}
        self.table = ActionTable(
            {
                ActionId.PAUSE: lambda _: player.handle(Toggle()),
                ActionId.RESTART: lambda _: player.seek(0.0, play=True),
                ActionId.TAP: lambda _: self.tap(),
                ActionId.CLEAR_TAP: lambda _: self.clear_tap(),
                ActionId.PRESET: lambda _: self.preset(),
                ActionId.SCENARIO: lambda _: self.scenario(),
                ActionId.RESET: lambda _: self.reset(),
                **self.files.handlers(),  # every download, the HTML report, the upload
            }
        )
        panel.report_rejections_to(show_error)
        if setup.preset in PRESETS:  # the starting preset's encoders, estimator and slider ranges
            info = preset_info(setup.preset)
            setup.counts, setup.estimator = info.encoder_counts, info.estimator
            setup.filter_hz = info.filter_hz
            now = panel.values()
            start = {"counts": setup.counts, "estimator": setup.estimator, "filter_hz": setup.filter_hz}
            changes = {k: v for k, v in start.items() if now.get(k) != v}
            if changes:
                panel.apply(changes)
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
            s = self.setup
            self.panel.apply(default_values(s.params, s.counts, estimator=s.estimator, filter_hz=s.filter_hz))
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
        """Slider ranges that follow the plant (:func:`rip_dash.ui.panel.values.control_ranges`)."""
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
        self.use_plant(name, info.params, info.encoder_counts, estimator=(info.estimator, info.filter_hz))

    def use_plant(
        self, label: str, params: PlantParams, counts: int, *, estimator: tuple[str, float] | None = None
    ) -> bool:
        """Make ``params`` the session's plant as choosing a preset does (the Rig tab's fitted plant).

        The rig is redrawn; the plant's inputs (the Plant folder), its design defaults (every
        controller redesigned on it, the swing-up scaled to it) and its encoders ``counts``
        are applied, the slider ranges follow it; the scenario and the loop's sampling stay.
        ``label`` names it in the page and in exports. A built-in preset also gives its
        ``estimator``, ``(name, filter_hz [Hz])`` (:class:`rip_dash.plant.params.PresetInfo`), which
        the Estimator folder takes; a fitted or loaded plant leaves the estimator as it is.
        False (and a message) if its design defaults cannot be computed.
        """
        name, hz = estimator if estimator is not None else (None, None)
        try:
            values = preset_values(params, counts, estimator=name, filter_hz=hz)
        except RipDashError as exc:
            self._show_error(str(exc))
            return False
        self.setup.preset, self.setup.params, self.setup.counts = label, params, counts
        if name is not None and hz is not None:
            self.setup.estimator, self.setup.filter_hz = name, hz
        self.panel.show_plant(label, params, self._offer(label, params, counts))
        self.rig.set_lengths(params.r, params.L)
        self.panel.apply(values)
        self._follow_plant(params)
        self._request()
        return True

    # ------------------------------------------------------------------ files (delegated)
    def download(self, fmt: str, event: Any = None) -> str | None:
        """Export the current results as ``fmt`` (:meth:`rip_dash.ui.panel.files.Files.download`)."""
        return self.files.download(fmt, event)

    def report(self, event: Any = None) -> Future[str | None]:
        """Build and send the HTML report off viser's thread (:meth:`.files.Files.report`)."""
        return self.files.report(event)

    def load_file(self, name: str, content: bytes) -> bool:
        """Load a saved JSON export given as bytes (:meth:`rip_dash.ui.panel.files.Files.load_file`)."""
        return self.files.load_file(name, content)

    def load_state(self, preset: str, params: PlantParams, design: DesignSpec, sim: Any) -> None:
        """Make the dashboard show a saved state (plant, design and simulation inputs)."""
        preset = " ".join(preset.split())  # a file's name for its plant, shown in the preset dropdown
        if len(preset) > MAX_PLANT_LABEL:
            preset = preset[: MAX_PLANT_LABEL - 1] + "…"
        self._loading = True
        try:
            self.setup.preset, self.setup.params, self.setup.tap = preset, params, None
            self.setup.counts = sim.counts
            self.setup.estimator, self.setup.filter_hz = sim.estimator_name, sim.filter_hz
            self.panel.show_plant(preset, params, self._offer(preset, params, sim.counts))
            self.rig.set_lengths(params.r, params.L)
            self.panel.apply(values_from_specs(params, design, sim))
            self._follow_plant(params)
        finally:
            self._loading = False
        self._request()
        self.player.seek(0.0, play=True)
