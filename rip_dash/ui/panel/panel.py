"""The control panel: the widgets of the inputs and their values.

:class:`ControlPanel` builds one widget per :class:`~rip_dash.ui.panel.controls.Control`
in the Design, Swing-up and Scenario tabs, plus the scenario, preset, model,
encoder and compare choices. It offers :meth:`~ControlPanel.values` (the
current inputs, in displayed units), :meth:`~ControlPanel.apply` (set inputs
from Python) and one change callback, ``on_change(name, by_user)``.

The Scenario tab's Plant folder edits the model effects ``lp`` and ``Jp`` (shown
as the uniform rod's ``L/2`` and ``m L^2/12``, and not editable, while "uniform
rod" is ticked: the plant then has them absent), ``Bp`` and ``Tc``; the Design
tab's Sampling folder the FSF/LQR sample period, the discrete design's delay
and which gains the simulation uses; its Estimator folder
(:class:`~rip_dash.ui.panel.estimator.EstimatorFolder`) what gives the FSF/LQR its state and
the inputs the chosen estimator reads, with the Kalman filter's derived measurement noise.

The Q and R weights span decades (and so do Jp, Bp and Tc). Each is a
:class:`~rip_dash.ui.panel.weight_box.WeightBox`: a text box (scientific notation
welcome) above a ``log10`` slider, kept in sync both ways. Text that is not an
acceptable value is reported by :meth:`~ControlPanel.problem` and leaves the
last good value in place; accepted text is rewritten into its canonical form
once the typing pauses (:data:`~rip_dash.ui.panel.weight_box.NORMALISE_AFTER`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from typing import Any

import viser

from rip_dash.plant.params import PRESETS, PlantParams
from rip_dash.ui.panel.controls import CONTROL_BY_NAME, CONTROLLERS, SCENARIOS, Control
from rip_dash.ui.panel.estimator import EstimatorFolder
from rip_dash.ui.panel.weight_box import NORMALISE_AFTER, WeightBox, fit_slider
from rip_dash.ui.web.layout import tab_icon

# NORMALISE_AFTER is weight_box's, re-exported for the callers that import it from here
__all__ = ["MODELS", "NORMALISE_AFTER", "ControlPanel", "encoder_label", "plant_markdown"]

#: The simulation models offered.
MODELS = ("paper", "full")

_SHOWN_CHARS = 40  # a refused dropdown value is quoted at most this long in the message

#: The tabs of the left panel built here, and the folders of controls in each.
TABS: tuple[tuple[str, Any, tuple[str, ...]], ...] = (
    ("Design", viser.Icon.ADJUSTMENTS, ("FSF", "LQR", "PID", "Sampling", "Estimator")),
    ("Swing-up", viser.Icon.ROTATE, ()),
    ("Scenario", viser.Icon.PLAYER_PLAY, ()),
)


def plant_markdown(preset: str, p: PlantParams) -> str:
    """The plant line of the Scenario tab."""
    return (
        f"**Plant** ({preset}): r = {p.r:.4f} m, L = {p.L:.4f} m, m = {p.m:.4f} kg, "
        f"Jeq = {p.Jeq:.3e} kg m², η = {p.eta:.4f}, Beq = {p.Beq:.4g} N m s/rad"
    )


class ControlPanel:
    """The input widgets of one session.

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build.
    tabs : viser.GuiTabGroupHandle
        The left panel's tab group; the Design, Swing-up and Scenario tabs are
        added to it (more can follow, from other builders).
    defaults : mapping
        Initial values (:func:`rip_dash.ui.panel.values.default_values`).
    preset : str
        Initial preset.
    params : PlantParams
        Its plant (for the plant line).
    on_change : callable
        ``on_change(name, by_user)`` after any input changed: ``name`` is a
        control name, ``"scenario"``, ``"preset"``, ``"model"``, ``"estimator"``, ``"quantize"``,
        ``"discrete"``, ``"uniform_rod"`` or ``"show_<key>"``; ``by_user`` is False
        for changes made from Python. A dropdown value that is not one of its
        options never gets here: it is put back, and its message goes where
        :meth:`report_rejections_to` says.
    on_reset : callable
        Called by the "Reset to the preset's defaults" button.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        tabs: Any,
        defaults: Mapping[str, Any],
        *,
        preset: str,
        params: PlantParams,
        on_change: Callable[[str, bool], None],
        on_reset: Callable[[], None] = lambda: None,
    ) -> None:
        self.gui = gui
        self._on_change = on_change
        self._lock = threading.RLock()
        self.inputs: dict[str, Any] = {}  #: control name -> its widget (a text box for log controls)
        self.log_sliders: dict[str, Any] = {}  #: log control name -> its log10 slider
        self.weights: dict[str, WeightBox] = {}  #: log control name -> its text box and slider
        self._problem_order: dict[str, None] = {}  # weights holding bad text, oldest problem first
        self._choices: dict[str, str] = {}  # dropdown name -> its last accepted value
        self._options: dict[str, tuple[str, ...]] = {}  # dropdown name -> its options
        self._restoring = False  # a refused value is being put back: its callback is ours
        self._reject: Callable[[str], None] = lambda message: None
        self._params = params  # the plant whose uniform-rod lp and Jp the panel shows
        self.tabs: dict[str, Any] = {}
        for label, icon, folders in TABS:
            tab = tabs.add_tab(label, tab_icon(icon))
            self.tabs[label] = tab
            with tab:
                if label == "Design":
                    for folder in folders:
                        with gui.add_folder(folder):
                            if folder == "Estimator":
                                self.estimator_folder = EstimatorFolder(
                                    gui,
                                    defaults,
                                    add_choice=self._add_choice,
                                    add_control=self._add_control,
                                    lock=self._lock,
                                )  #: the Estimator folder's widgets
                                self.estimator = self.estimator_folder.choice  #: its dropdown
                                self.noise_md = self.estimator_folder.noise_md  #: its noise line
                                continue
                            self._build_controls(folder, defaults)
                            if folder == "Sampling":
                                self.discrete = gui.add_checkbox(
                                    "simulate the discrete FSF/LQR gains",
                                    bool(defaults.get("discrete", False)),
                                    hint="Off: the continuous gains, held every T_fb. On: the gains "
                                    "designed in discrete time at T_fb for d samples of delay.",
                                )
                                self.discrete.on_update(lambda e: self._changed("discrete", e))
                elif label == "Swing-up":
                    self._build_controls("Swing-up & catch", defaults)
                else:
                    self._build_scenario(defaults, preset, params, on_reset)

    # ------------------------------------------------------------------ building
    def _build_controls(self, folder: str, defaults: Mapping[str, Any]) -> None:
        for ctl in CONTROL_BY_NAME.values():
            if ctl.folder == folder:
                self._add_control(ctl, float(defaults.get(ctl.name, ctl.lo)))

    def _add_control(self, ctl: Control, value: float) -> Any:
        """The widget of ``ctl`` (a WeightBox for a log control, else a viser handle), kept in
        :attr:`inputs` (and :attr:`weights`, :attr:`log_sliders`)."""
        gui, name = self.gui, ctl.name
        if ctl.kind == "log":
            box = WeightBox(
                gui,
                ctl,
                value,
                lock=self._lock,
                on_change=lambda by_user: self._on_weight(name, by_user),
                on_reject=lambda message: self._reject(message),
            )
            self.weights[name], self.inputs[name], self.log_sliders[name] = box, box.text, box.slider
            return box
        if ctl.kind == "number":
            handle = gui.add_number(ctl.label, value, step=ctl.step, hint=ctl.hint)
        else:
            # the engine's defaults may move: a slider always covers its value
            handle = gui.add_slider(
                ctl.label, min(ctl.lo, value), max(ctl.hi, value), ctl.step, value, hint=ctl.hint
            )
        handle.on_update(lambda e: self._changed(name, e))
        self.inputs[name] = handle
        return handle

    def _build_scenario(
        self, defaults: Mapping[str, Any], preset: str, params: PlantParams, on_reset: Callable[[], None]
    ) -> None:
        gui = self.gui
        self.scenario = self._add_choice(
            "scenario", tuple(SCENARIOS.values()), SCENARIOS[defaults["scenario"]]
        )
        self.preset = self._add_choice("preset", PRESETS, preset, hint="Plant parameters.")
        self.model = self._add_choice(
            "model",
            MODELS,
            defaults["model"],
            hint="paper: the paper's model; full: complete Furuta dynamics.",
        )
        self._build_controls("Scenario", defaults)
        self.quantize = gui.add_checkbox(
            encoder_label(defaults.get("counts", 4096)), bool(defaults.get("quantize", False))
        )
        self.quantize.on_update(lambda e: self._changed("quantize", e))
        with gui.add_folder("Plant"):
            rod = bool(defaults.get("uniform_rod", True))
            self.uniform_rod = gui.add_checkbox(
                "uniform rod (lp = L/2, Jp = m L²/12)",
                rod,
                hint="Off: the centre of mass lp and the inertia Jp below are the pendulum's own.",
            )
            self.uniform_rod.on_update(lambda e: self._on_rod(e))
            self._build_controls("Plant", defaults)
            self._show_rod(rod)
        self.show: dict[str, Any] = {}
        with gui.add_folder("Compare"):
            for key, name in CONTROLLERS.items():
                box = gui.add_checkbox(f"show {name}", True)
                box.on_update(lambda e, k=key: self._changed(f"show_{k}", e))
                self.show[key] = box
        self.plant_md = gui.add_markdown(plant_markdown(preset, params))
        reset = gui.add_button("Reset to the preset's defaults", icon=viser.Icon.REFRESH)
        reset.on_click(lambda _: on_reset())

    def _add_choice(self, name: str, options: tuple[str, ...], initial: str, hint: str | None = None) -> Any:
        handle = self.gui.add_dropdown(name, options, initial_value=initial, hint=hint)
        self._options[name], self._choices[name] = tuple(options), initial
        handle.on_update(lambda e: self._on_choice(name, handle, e))
        return handle

    # ------------------------------------------------------------------ values
    def values(self) -> dict[str, Any]:
        """The current value of every input (displayed units; a weight's last accepted value)."""
        with self._lock:
            values: dict[str, Any] = {}
            for name, handle in self.inputs.items():
                values[name] = self.weights[name].value if name in self.weights else handle.value
            values["model"] = self._choices["model"]
            values["estimator"] = self._choices["estimator"]
            values["quantize"] = self.quantize.value
            values["discrete"] = self.discrete.value
            values["uniform_rod"] = self.uniform_rod.value
            values["scenario"] = next(k for k, v in SCENARIOS.items() if v == self._choices["scenario"])
            for key, box in self.show.items():
                values[f"show_{key}"] = box.value
        return values

    @property
    def preset_name(self) -> str:
        """The chosen preset: one of :data:`rip_dash.plant.params.PRESETS`, or of the session's own
        plants offered by :meth:`show_plant`."""
        with self._lock:
            return self._choices["preset"]

    def report_rejections_to(self, report: Callable[[str], None]) -> None:
        """Where a refused value's one-line message goes (a dropdown value that is not one of
        its options, a log slider position that is not a finite number in its range)."""
        self._reject = report

    def problem(self) -> str | None:
        """The message for the first weight box holding unacceptable text, or None."""
        with self._lock:
            problems = (self.weights[name].problem for name in self._problem_order)
            return next((message for message in problems if message is not None), None)

    def apply(self, values: Mapping[str, Any]) -> None:
        """Set inputs from Python (reset, a loaded file, a scenario); unknown keys are ignored.

        Each change calls ``on_change(name, False)``.
        """
        with self._lock:
            for name, value in values.items():
                if name in self.weights:
                    self._set_weight(name, float(value))
                    self._on_change(name, False)
                elif name in self.inputs:
                    handle = self.inputs[name]
                    if isinstance(handle, viser.GuiSliderHandle):  # widen to cover a loaded value
                        fit_slider(handle, handle.min, handle.max, float(value))
                    handle.value = float(value)
            if "model" in values:
                self.model.value = values["model"]
            if "estimator" in values:
                self.estimator.value = values["estimator"]
                self.estimator_folder.show(values["estimator"])
            if {"counts", "noise_std"} & values.keys():
                self._show_noise()
            if "quantize" in values:
                self.quantize.value = bool(values["quantize"])
            if "discrete" in values:
                self.discrete.value = bool(values["discrete"])
            if "uniform_rod" in values:
                self.uniform_rod.value = bool(values["uniform_rod"])
                self._show_rod(bool(values["uniform_rod"]))
            if "scenario" in values:
                self.scenario.value = SCENARIOS[values["scenario"]]
            if "preset" in values:
                self.preset.value = values["preset"]
            for key, box in self.show.items():
                if f"show_{key}" in values:
                    box.value = bool(values[f"show_{key}"])

    def set_range(self, name: str, lo: float, hi: float, step: float | None = None) -> None:
        """A new range (and step) for the slider of control ``name`` (widened to cover its value).

        For a weight or another log control, ``lo`` and ``hi`` are of its ``log10`` slider.
        """
        if name in self.weights:
            self.weights[name].set_range(lo, hi, step)
            return
        handle = self.inputs[name]
        if not isinstance(handle, viser.GuiSliderHandle):
            raise TypeError(f"{name} has no slider")
        with self._lock:
            if step is not None:
                handle.step = float(step)
            fit_slider(handle, lo, hi, float(handle.value))

    def set_ranges(self, ranges: Mapping[str, tuple[float, float, float]]) -> None:
        """``set_range`` for each ``{name: (lo, hi, step)}`` (:func:`.values.control_ranges`)."""
        for name, (lo, hi, step) in ranges.items():
            if name in self.inputs:
                self.set_range(name, lo, hi, step)

    def show_plant(self, preset: str, params: PlantParams, choices: tuple[str, ...] = PRESETS) -> None:
        """The plant line for a new preset, a fitted plant or a loaded file (and the uniform rod
        it implies), and the preset dropdown showing ``preset`` among ``choices``.

        ``choices`` are the built-in presets and then the session's own plants (fitted in
        the Rig tab, or loaded from a file), so that choosing one of those again brings it
        back; ``preset`` must be one of them. The dropdown's own callback does not act on
        these writes.
        """
        if preset not in choices:
            raise ValueError(f"{preset!r} is not one of the choices {choices}")
        with self._lock:
            self._params = params
            self.plant_md.content = plant_markdown(preset, params)
            self._show_rod(bool(self.uniform_rod.value))
            self._restoring = True  # our own writes: the dropdown's callback must not act
            try:
                self._choices["preset"], self._options["preset"] = preset, choices
                if tuple(self.preset.options) != choices:
                    self.preset.options = choices  # viser may move the value to choices[0] meanwhile
                self.preset.value = preset
            finally:
                self._restoring = False

    def close(self) -> None:
        """Cancel pending rewrites of the weight boxes (the tab has gone)."""
        for box in self.weights.values():
            box.close()

    # ------------------------------------------------------------------ callbacks
    def _changed(self, name: str, event: Any) -> None:
        if name == "counts":
            counts = self.inputs["counts"].value
            if isinstance(counts, int | float) and math.isfinite(counts) and counts == round(counts):
                self.quantize.label = encoder_label(counts)
        if name in ("counts", "noise_std"):
            self._show_noise()
        self._on_change(name, event.client is not None)

    def _show_noise(self) -> None:
        """The Kalman filter's measurement noise for the current encoders and noise σ (read-only)."""
        with self._lock:
            values = {n: self.inputs[n].value for n in ("counts", "noise_std") if n in self.inputs}
            self.estimator_folder.show_noise(values)

    def _on_rod(self, event: Any) -> None:
        with self._lock:
            self._show_rod(bool(self.uniform_rod.value))
        self._on_change("uniform_rod", event.client is not None)

    def _show_rod(self, rod: bool) -> None:
        """With the uniform rod, lp and Jp show its values and cannot be edited (under ``_lock``)."""
        if rod:
            self._set_value("lp", self._params.L / 2.0)
            self._set_value("Jp", self._params.m * self._params.L**2 / 12.0)
        for name in ("lp", "Jp"):
            if name in self.weights:
                self.weights[name].disabled = rod
            else:
                self.inputs[name].disabled = rod

    def _set_value(self, name: str, value: float) -> None:
        if name in self.weights:
            self._set_weight(name, value)
        else:
            handle = self.inputs[name]
            fit_slider(handle, handle.min, handle.max, value)
            handle.value = value

    def _on_choice(self, name: str, handle: Any, event: Any) -> None:
        """A dropdown changed: accept a value only if it is one of the options.

        Anything can arrive over the websocket (viser stores it before calling back): a
        value that is not an option is put back to the last accepted one, and the page
        says so in one line. :meth:`values` reads only accepted values, so even a cycle
        running meanwhile never sees the refused one.
        """
        with self._lock:
            if self._restoring:
                return
            value = handle.value
            if value not in self._options[name]:
                shown = value if len(value) <= _SHOWN_CHARS else value[:_SHOWN_CHARS] + "…"
                self._restoring = True
                try:
                    handle.value = self._choices[name]
                finally:
                    self._restoring = False
                message = f"{name}: {shown!r} is not one of its choices; kept {self._choices[name]!r}"
            else:
                message = None
                changed = value != self._choices[name]
                self._choices[name] = value
        if message is not None:
            self._reject(" ".join(message.split()))
            return
        if name == "estimator":
            self.estimator_folder.show(value)
        if changed or event.client is None:
            self._on_change(name, event.client is not None)

    def _set_weight(self, name: str, value: float) -> None:
        """Set a weight's value, its box's text and its slider; its problem is gone (under ``_lock``)."""
        self.weights[name].set(value)
        self._problem_order.pop(name, None)

    def _on_weight(self, name: str, by_user: bool) -> None:
        """A weight's value or problem changed in the page: keep the problems' order, pass it on."""
        with self._lock:
            if self.weights[name].problem is None:
                self._problem_order.pop(name, None)
            else:
                self._problem_order.setdefault(name, None)  # a new message keeps its place
        self._on_change(name, by_user)


def encoder_label(counts: float) -> str:
    """The encoders checkbox's label, naming the resolution."""
    return f"encoders ({int(counts)}/rev)"
