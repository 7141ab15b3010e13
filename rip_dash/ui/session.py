"""One dashboard session: its widgets, its scene, its worker and its animation.

A :class:`Session` is built on a GUI and a scene API: a browser tab's own
``client.gui`` / ``client.scene`` (each tab is independent), or the server's
``server.gui`` / ``server.scene`` when every tab follows one shared session.

Threads
-------
* viser runs widget callbacks on its thread pool; they only record what
  changed and call :meth:`Session.request`.
* One worker thread per session recomputes. It always reads the *latest*
  widget values when it starts a cycle, so a burst of slider events collapses
  into at most one pending cycle (latest wins, nothing is queued).
* One animation thread directs the 3D rig. A playing run is one animated GLB
  clip that the browser plays by itself (:func:`rip_dash.ui.scene.playback_glb`);
  the thread sends a clip when playback starts, follows its time on the time
  slider and puts the still rig back when it ends, is paused or is scrubbed.
  Scene messages are therefore rare, and the browser never has to render a
  frame before it can show new gains and plots.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from rip_dash.export import EXPORT_FORMATS, default_filename, export_text, load_json
from rip_dash.params import PRESETS, PlantParams, load_preset
from rip_dash.simulate import SimResult
from rip_dash.ui import plots
from rip_dash.ui.scene import (
    MODE_COLORS,
    TRAIL_POINTS,
    TRAIL_SPAN,
    Rig,
    playback_duration,
    playback_glb,
    tip_positions,
)
from rip_dash.ui.state import (
    CONTROL_BY_NAME,
    CONTROLLERS,
    SCENARIOS,
    Control,
    Results,
    compute,
    default_values,
    gains_markdown,
    poles_markdown,
    specs_from_values,
    status_markdown,
    table_markdown,
    values_from_specs,
)

__all__ = ["Session"]

log = logging.getLogger("rip_dash.ui")

TICK = 0.05  # period of the animation thread [s]
SCRUB_PERIOD = 1.0  # how often the time slider follows the animation [s] (costly in the browser)
POSE_QUIET = 0.07  # no scene message this long [s] before results are sent
QUIET = 0.3  # results-driven scene updates wait until the changes pause this long [s]
LEAD = 0.25  # a clip rests this long [s] before it moves, while the browser loads it
HIDE_STILL_AFTER = 0.15  # the still rig hides this long [s] after its clip was sent
END_MARGIN = 0.2  # the still rig returns this long [s] after a clip stops moving
STILL_TOLERANCE = 2e-3  # still-rig changes below this [rad] are not sent
CLIP_HOLD = 30.0  # a clip rests on its last pose this long [s] (then it would loop)
GESTURE_GAP = 0.6  # a pause this long [s] starts a new "previous setting"
LOOP_HOLD = 1.0  # pause at the end of a run before looping [s]
REPLAY_AFTER = 1.5  # the rig replays the new run this long [s] after the last change
_EXPORT_LABELS = {"json": "JSON", "m": "MATLAB", "h": "C header", "py": "Python"}
_MODELS = ("paper", "full")


class Session:
    """Widgets, scene, worker and animation of one dashboard session.

    Parameters
    ----------
    gui : viser.GuiApi
        ``client.gui`` for a private session, ``server.gui`` for a shared one.
    scene : viser.SceneApi
        The matching scene API.
    preset : str
        Initial plant preset.
    flush : callable
        Sends buffered messages now (``client.flush`` or ``server.flush``).
    atomic : callable
        Context manager grouping messages (``client.atomic`` or ``server.atomic``).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        *,
        preset: str = "paper",
        flush: Callable[[], None] = lambda: None,
        atomic: Callable[[], AbstractContextManager[Any]] = nullcontext,
    ) -> None:
        self.gui = gui
        self.scene = scene
        self._flush = flush
        self._atomic = atomic
        self.preset = preset
        self.base_params: PlantParams = load_preset(preset)
        self.results: Results | None = None
        self.error: str | None = None
        self.cycles = 0  # completed worker cycles
        self._good_runs: dict[str, SimResult] = {}
        self._shown: dict[str, SimResult] = {}
        self._previous: dict[str, SimResult] = {}
        self._last_cycle = 0.0
        self._tap: tuple[float, float] | None = None
        self._loading = False
        # worker state
        self._cond = threading.Condition()
        self._dirty = False
        self._busy = False
        self._stopped = False
        self._values_lock = threading.RLock()
        # animation state
        self._anim_lock = threading.Lock()
        self._run: SimResult | None = None  # the run the rig shows
        self._tips = np.zeros((0, 3))  # its tip positions [m]
        self._run_at = 0.0  # when it became the rig's run (perf_counter) [s]
        self._clip: _Clip | None = None
        self._clip_run_at = -1.0  # _run_at of the run the last clip played
        self._t = 0.0  # the still rig's time [s]
        self._playing = True
        self._start_pending = True  # play from _t once the results are current
        self._replay_at: float | None = None  # loop: next clip from 0 at this time
        self._still_dirty = False  # the still rig must move (seek, new settings): at once
        self._still_stale = False  # it shows an older run: when the changes pause
        self._still_shown: tuple[float, float, int, str, np.ndarray] | None = None  # last still pose sent
        self.clips = 0  # clips sent
        self._sent_scales: dict[str, Any] = {}
        self._sent: dict[tuple[str, str], Any] = {}
        self._last_request = 0.0  # perf_counter of the latest request() [s]
        self._last_pose_sent = 0.0
        self._label = ""

        self.inputs: dict[str, Any] = {}
        self.log_sliders: dict[str, Any] = {}
        self._build_gui()
        self.rig = Rig(scene, self.base_params.r, self.base_params.L)

        self._worker = threading.Thread(target=self._worker_loop, name="rip-dash-worker", daemon=True)
        self._animator = threading.Thread(target=self._animate_loop, name="rip-dash-anim", daemon=True)
        self._worker.start()
        self._animator.start()
        self.request()

    # ------------------------------------------------------------------ building
    def _build_gui(self) -> None:
        gui = self.gui
        defaults = default_values(self.base_params)
        main = gui.main_panel
        main.dock_left()
        main.set_width(390)
        gui.add_markdown(
            "### Rotary inverted pendulum\nTune FSF, LQR and PID live; every change re-simulates."
        )
        self.status_md = gui.add_markdown("computing…")
        with gui.add_folder("Playback"):
            self._build_playback(defaults)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Design", viser.Icon.ADJUSTMENTS):
            for folder in ("FSF", "LQR", "PID"):
                with gui.add_folder(folder):
                    self._build_controls(folder, defaults)
        with tabs.add_tab("Swing-up", viser.Icon.ROTATE):
            self._build_controls("Swing-up & catch", defaults)
        with tabs.add_tab("Scenario", viser.Icon.PLAYER_PLAY):
            self._build_scenario(defaults)
        with tabs.add_tab("Export", viser.Icon.DOWNLOAD):
            self._build_export()

        panel = gui.add_panel()
        with panel.add_tab("Responses", viser.Icon.CHART_LINE):
            self._build_responses(defaults)
        with panel.add_tab("Poles & analysis", viser.Icon.CHART_DOTS):
            self._build_analysis()
        with panel.add_tab("Table 1", viser.Icon.TABLE):
            self.table_md = gui.add_markdown("")
        panel.dock_right()
        panel.set_width(540)
        self.panel = panel

    def _build_playback(self, defaults: dict[str, Any]) -> None:
        gui = self.gui
        row = gui.add_button_group("playback", ("Pause", "Restart", "Tap pendulum", "Clear tap"))
        row.on_click(self._on_playback_button)
        self.play_buttons = row
        self.time_slider = gui.add_slider("t [s]", 0.0, float(defaults["duration"]), 0.01, 0.0)
        self.time_slider.on_update(self._on_scrub)
        self.speed = gui.add_slider("speed ×", 0.1, 2.0, 0.05, 1.0, hint="Playback speed (1 = real time).")
        self.speed.on_update(lambda _: self._on_clip_setting())
        self.animate_choice = gui.add_dropdown(
            "animate", tuple(CONTROLLERS.values()), initial_value="LQR", hint="Which run the 3D rig plays."
        )
        self.animate_choice.on_update(lambda _: self._on_animate_choice())
        self.trail_on = gui.add_checkbox("tip trail", True)
        self.trail_on.on_update(lambda _: self._on_clip_setting())
        self.loop = gui.add_checkbox(
            "loop",
            False,
            hint="Replay the run forever. Off: it plays once, and again after you change something.",
        )
        swatches = " &nbsp; ".join(  # swing-up, balance, off: the rig's own colours
            f'<span style="color:#{bytes(MODE_COLORS[m]).hex()}">■ {Rig.mode_text(m)}</span>'
            for m in (1, 2, 0)
        )
        gui.add_html(f'<div style="font-size:0.8em;padding:0 0.75em 0.5em">Pendulum colour: {swatches}</div>')

    def _add_control(self, ctl: Control, value: float) -> None:
        gui = self.gui
        if ctl.kind == "log":
            number = gui.add_number(ctl.label, float(value), step=0.0001, hint=ctl.hint)
            log_value = math.log10(value) if value > 0 else ctl.lo
            slider = gui.add_slider(
                f"   log₁₀ {ctl.name}",
                ctl.lo,
                ctl.hi,
                ctl.step,
                _clamp(log_value, ctl.lo, ctl.hi),
                hint=ctl.hint,
            )
            number.on_update(lambda e, n=ctl.name: self._on_log_number(e, n))
            slider.on_update(lambda e, n=ctl.name: self._on_log_slider(e, n))
            self.inputs[ctl.name] = number
            self.log_sliders[ctl.name] = slider
            return
        if ctl.kind == "number":
            handle = gui.add_number(ctl.label, float(value), step=ctl.step, hint=ctl.hint)
        else:
            # the engine's defaults may move: a slider always covers its value
            lo, hi = min(ctl.lo, float(value)), max(ctl.hi, float(value))
            handle = gui.add_slider(ctl.label, lo, hi, ctl.step, float(value), hint=ctl.hint)
        handle.on_update(lambda _: self.request())
        self.inputs[ctl.name] = handle

    def _build_controls(self, folder: str, defaults: dict[str, Any]) -> None:
        for ctl in CONTROL_BY_NAME.values():
            if ctl.folder == folder:
                self._add_control(ctl, defaults.get(ctl.name, ctl.lo))

    def _build_scenario(self, defaults: dict[str, Any]) -> None:
        gui = self.gui
        self.scenario = gui.add_dropdown(
            "scenario", tuple(SCENARIOS.values()), initial_value=SCENARIOS[defaults["scenario"]]
        )
        self.scenario.on_update(self._on_scenario)
        self.preset_choice = gui.add_dropdown(
            "preset", PRESETS, initial_value=self.preset, hint="Plant parameters."
        )
        self.preset_choice.on_update(self._on_preset)
        self.model_choice = gui.add_dropdown(
            "model",
            _MODELS,
            initial_value=defaults["model"],
            hint="paper: the paper's model; full: complete Furuta dynamics.",
        )
        self.model_choice.on_update(lambda _: self.request())
        self._build_controls("Scenario", defaults)
        self.quantize = gui.add_checkbox("encoders (4096/rev)", bool(defaults.get("quantize", False)))
        self.quantize.on_update(lambda _: self.request())
        with gui.add_folder("Compare"):
            self.show: dict[str, Any] = {}
            for key, name in CONTROLLERS.items():
                box = gui.add_checkbox(f"show {name}", True)
                box.on_update(lambda _: self.request())
                self.show[key] = box
        self.plant_md = gui.add_markdown(self._plant_text())
        reset = gui.add_button("Reset to the preset's defaults", icon=viser.Icon.REFRESH)
        reset.on_click(lambda _: self.apply_values(default_values(self.base_params)))

    def _build_export(self) -> None:
        gui = self.gui
        gui.add_markdown("Download the current gains and the inputs that made them.")
        group = gui.add_button_group("download", tuple(_EXPORT_LABELS[f] for f in EXPORT_FORMATS))
        group.on_click(self._on_export)
        self.export_group = group
        upload = gui.add_upload_button(
            "Load a saved JSON", icon=viser.Icon.UPLOAD, mime_type="application/json"
        )
        upload.on_upload(self._on_upload)
        self.upload = upload
        self.export_md = gui.add_markdown("")

    def _build_responses(self, defaults: dict[str, Any]) -> None:
        gui = self.gui
        self.gains_md = gui.add_markdown("")
        t = plots.time_grid(float(defaults["duration"]))
        empty = plots.time_series_data(t, {}, {}, "alpha")
        self.response_plots: dict[str, Any] = {}
        for key, (title, _) in plots.SIGNALS.items():
            self.response_plots[key] = gui.add_uplot(
                empty,
                plots.time_series(key),
                title=title,
                axes=plots.time_axes(key),
                scales={"x": {"time": False}},
                aspect=2.2,
                legend={"live": False},
            )
        gui.add_markdown("Dashed, faded: the setting before your last change.")

    def _build_analysis(self) -> None:
        gui = self.gui
        self.poles_md = gui.add_markdown("")
        self.splane = gui.add_uplot(
            (np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
            plots.s_plane_series(),
            title="FSF & LQR closed-loop poles (s-plane)",
            axes=({"label": "Re s [1/s]"}, {"label": "Im s", "size": 50}),
            scales={
                "x": {"time": False, "auto": False, "range": (-40.0, 5.0)},
                "y": {"auto": False, "range": (-40.0, 40.0)},
            },
            aspect=1.3,
        )
        self.locus = gui.add_uplot(
            tuple(np.zeros(2) for _ in range(6)),
            plots.locus_series(),
            title="PID inner loop: root locus (z-plane)",
            axes=({"label": "Re z"}, {"label": "Im z", "size": 50}),
            scales={
                "x": {"time": False, "auto": False, "range": (-1.3, 1.3)},
                "y": {"auto": False, "range": (-1.3, 1.3)},
            },
            aspect=1.0,
        )
        self.margins_md = gui.add_markdown("")
        log_x = {"x": {"time": False, "distr": 3}}
        self.bode_mag = gui.add_uplot(
            tuple(np.ones(2) for _ in range(4)),
            plots.bode_series("mag"),
            title="PID outer loop: Bode magnitude",
            axes=({"label": "ω [rad/s]"}, {"label": "dB", "size": 50}),
            scales=log_x,
            aspect=2.2,
        )
        self.bode_phase = gui.add_uplot(
            tuple(np.ones(2) for _ in range(4)),
            plots.bode_series("phase"),
            title="PID outer loop: Bode phase",
            axes=({"label": "ω [rad/s]"}, {"label": "deg", "size": 50}),
            scales=log_x,
            aspect=2.2,
        )

    def _plant_text(self) -> str:
        p = self.base_params
        return (
            f"**Plant** ({self.preset}): r = {p.r:.4f} m, L = {p.L:.4f} m, m = {p.m:.4f} kg, "
            f"Jeq = {p.Jeq:.3e} kg m², η = {p.eta:.4f}, Beq = {p.Beq:.4f}"
        )

    # ------------------------------------------------------------------ values
    def read_values(self) -> dict[str, Any]:
        """The current value of every control (displayed units)."""
        with self._values_lock:
            values: dict[str, Any] = {name: h.value for name, h in self.inputs.items()}
            values["model"] = self.model_choice.value
            values["quantize"] = self.quantize.value
            values["scenario"] = next(k for k, v in SCENARIOS.items() if v == self.scenario.value)
            for key, box in self.show.items():
                values[f"show_{key}"] = box.value
        return values

    def apply_values(self, values: dict[str, Any]) -> None:
        """Set controls programmatically (reset, loading a file), then recompute once."""
        with self._values_lock:
            for name, value in values.items():
                if name in self.inputs:
                    handle = self.inputs[name]
                    if name not in self.log_sliders and isinstance(handle, viser.GuiSliderHandle):
                        handle.min = min(handle.min, float(value))
                        handle.max = max(handle.max, float(value))
                    handle.value = float(value)
                    if name in self.log_sliders:
                        ctl = CONTROL_BY_NAME[name]
                        lv = math.log10(value) if value > 0 else ctl.lo
                        self.log_sliders[name].value = _clamp(lv, ctl.lo, ctl.hi)
            if "model" in values:
                self.model_choice.value = values["model"]
            if "quantize" in values:
                self.quantize.value = bool(values["quantize"])
            if "scenario" in values:
                self.scenario.value = SCENARIOS[values["scenario"]]
            for key, box in self.show.items():
                if f"show_{key}" in values:
                    box.value = bool(values[f"show_{key}"])
        self.request()

    # ------------------------------------------------------------------ callbacks
    def _on_log_number(self, event: Any, name: str) -> None:
        if event.client is not None:
            ctl = CONTROL_BY_NAME[name]
            v = self.inputs[name].value
            self.log_sliders[name].value = _clamp(math.log10(v) if v > 0 else ctl.lo, ctl.lo, ctl.hi)
        self.request()

    def _on_log_slider(self, event: Any, name: str) -> None:
        if event.client is None:
            return
        self.inputs[name].value = float(f"{10.0 ** self.log_sliders[name].value:.4g}")
        self.request()

    def _on_scenario(self, event: Any) -> None:
        if event.client is None:
            self.request()
            return
        swing = self.scenario.value == SCENARIOS["swingup"]
        changes = (
            {"alpha0": 180.0, "alphadot0": 0.0, "theta0": 0.0, "thetadot0": 0.0} if swing else {"alpha0": 5.0}
        )
        changes["duration"] = (
            max(10.0, self.inputs["duration"].value) if swing else self.inputs["duration"].value
        )
        self._tap = None
        self.apply_values(changes)
        self._seek(0.0, play=True)

    def _on_preset(self, event: Any) -> None:
        if self._loading:
            return
        try:
            self.base_params = load_preset(self.preset_choice.value)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        self.preset = self.preset_choice.value
        self.plant_md.content = self._plant_text()
        self.rig.set_lengths(self.base_params.r, self.base_params.L)
        self.apply_values({"Vmax": self.base_params.Vmax})

    def _on_playback_button(self, event: Any) -> None:
        choice = self.play_buttons.value
        if choice in ("Pause", "Play"):
            t = self.playback_time
            run = self._run
            at_end = run is not None and run.t.size and t >= float(run.t[-1])
            self._seek(0.0 if at_end and not self._playing else t, play=not self._playing)
        elif choice.endswith("Restart"):
            self._seek(0.0, play=True)
        elif choice.endswith("Clear tap"):
            self._tap = None
            self.request()
        elif choice == "Tap pendulum":
            self.tap()

    def tap(self) -> None:
        """Tap the pendulum now (a step in α̇) and replay from just before the tap."""
        duration = float(self.inputs["duration"].value)
        t = self.playback_time
        t_now = t if t < duration - 1.5 else min(1.0, duration / 2)
        size = float(self.inputs["tap"].value) if "tap" in self.inputs else 3.0
        self._tap = (round(t_now, 3), size)
        self.request()
        self._seek(max(0.0, t_now - 0.3), play=True)

    def _on_scrub(self, event: Any) -> None:
        if event.client is None:
            return
        self._seek(float(self.time_slider.value), play=False)

    def _on_export(self, event: Any) -> None:
        label = self.export_group.value
        fmt = next(f for f, v in _EXPORT_LABELS.items() if v == label)
        self.wait_idle(1.0)
        res = self.results
        if res is None:
            self.export_md.content = "✖ nothing to export yet"
            return
        try:
            text = export_text(fmt, res.designs, sim=res.sim, preset=self.preset)
        except ValueError as exc:
            self.export_md.content = f"✖ export failed: {exc}"
            return
        name = default_filename(fmt)
        if event.client is not None:
            event.client.send_file_download(name, text.encode("utf-8"), save_immediately=True)
        self.export_md.content = f"✔ downloaded **{name}** ({len(text)} bytes)"
        self._flush()

    def _on_upload(self, event: Any) -> None:
        file = self.upload.value
        try:
            state = load_json(file.content.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            self.export_md.content = f"✖ could not load **{file.name}**: {exc}"
            self._flush()
            return
        self.load_state(state.preset, state.params, state.design, state.sim)
        self.export_md.content = f"✔ loaded **{file.name}** (preset {state.preset})"
        self._flush()

    def load_state(self, preset: str, params: PlantParams, design: Any, sim: Any) -> None:
        """Make the dashboard show a saved state (plant, design and simulation inputs)."""
        self._loading = True
        try:
            self.base_params = params
            self.preset = preset
            if preset in PRESETS:
                self.preset_choice.value = preset
            self.plant_md.content = self._plant_text()
            self.rig.set_lengths(params.r, params.L)
            self._tap = None
            values = values_from_specs(params, design, sim)
            self.apply_values(values)
        finally:
            self._loading = False
        self._seek(0.0, play=True)

    # ------------------------------------------------------------------ worker
    def request(self) -> None:
        """Ask for a recompute with the latest values (coalesced, never queued)."""
        self._last_request = time.perf_counter()  # scene updates wait for a pause (QUIET)
        with self._cond:
            self._dirty = True
            self._cond.notify()

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until no recompute is pending or running (for tests and export)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._dirty or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def stop(self) -> None:
        """End the worker and animation threads (a tick in progress finishes first)."""
        with self._anim_lock, self._cond:
            self._stopped = True
            self._cond.notify_all()

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self._stopped

    def _worker_loop(self) -> None:
        while True:
            with self._cond:
                while not self._dirty and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                self._dirty = False
                self._busy = True
            try:
                self._cycle()
            except Exception:  # never let the worker die
                log.exception("recompute failed")
                self._show_error("internal error while recomputing (see the server log)")
            finally:
                with self._cond:
                    self._busy = False
                    self.cycles += 1
                    self._cond.notify_all()

    def _cycle(self) -> None:
        values = self.read_values()
        try:
            params, design, sim = specs_from_values(values, self.base_params)
            results = compute(params, design, sim, tap=self._tap)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        self.error = None
        # The browser applies messages in its render loop while scene updates are queued
        # and at once otherwise: let the last animation frame drain before the results go.
        quiet = POSE_QUIET - (time.perf_counter() - self._last_pose_sent)
        if quiet > 0:
            time.sleep(quiet)
        self._publish(results, values)

    def _show_error(self, message: str) -> None:
        self.error = message
        self._put(self.status_md, "content", status_markdown(message, None))
        self._flush()

    def _publish(self, results: Results, values: dict[str, Any]) -> None:
        now = time.monotonic()
        shown: dict[str, SimResult] = {}
        kept: list[str] = []
        for key, run in results.runs.items():
            if run.status == "ok":
                self._good_runs[key] = run
                shown[key] = run
            elif key in self._good_runs:
                shown[key] = self._good_runs[key]
                kept.append(CONTROLLERS[key])
            else:
                shown[key] = run
        if now - self._last_cycle > GESTURE_GAP and self._shown:
            self._previous = dict(self._shown)
        self._last_cycle = now
        self._shown = shown
        self.results = results

        note = ""
        if kept:
            note = f"Showing the last good run for {', '.join(kept)}."
        if self._tap is not None:
            note += f"  \ntap of {self._tap[1]:g} rad/s at t = {self._tap[0]:.2f} s"
        visible = {k: r for k, r in shown.items() if values.get(f"show_{k}", True)}
        previous = {k: r for k, r in self._previous.items() if values.get(f"show_{k}", True)}
        t = plots.time_grid(results.sim.duration, results.sim.dt)
        self._put(self.status_md, "content", status_markdown(None, results, note.strip()))
        self._put(self.gains_md, "content", gains_markdown(results.designs))
        for key, handle in self.response_plots.items():
            data = plots.time_series_data(t, visible, previous, key)
            self._set_y_range(handle, plots.nice_range(data[1:]))
            self._put(handle, "data", data)
        self._put(self.time_slider, "max", float(results.sim.duration))
        self._flush()
        self._set_animation_from_results()  # scene messages follow the results, never precede them
        # slower, less urgent views after the flush
        self._put(self.table_md, "content", table_markdown(results.tables))
        self._publish_analysis(results)
        self._flush()

    def _put(self, handle: Any, attr: str, value: Any) -> None:
        """Assign a widget property only when it changed (every assignment is sent)."""
        key = (handle._impl.uuid, attr)
        old = self._sent.get(key)
        if self._stopped or (old is not None and _same(old, value)):  # the tab has gone, or no change
            return
        self._sent[key] = value
        setattr(handle, attr, value)

    def _set_y_range(
        self, handle: Any, y_range: tuple[float, float], x: dict[str, Any] | None = None
    ) -> None:
        """Fix a chart's y range (uPlot cannot auto-range data holding NaN); only resend on change."""
        scales = {"x": x or {"time": False}, "y": {"auto": False, "range": y_range}}
        if self._sent_scales.get(handle._impl.uuid) != scales:
            self._sent_scales[handle._impl.uuid] = scales
            handle.scales = scales

    def _publish_analysis(self, results: Results) -> None:
        d = results.designs
        self._put(self.poles_md, "content", poles_markdown(d))
        data, (lo, hi) = plots.s_plane_data(d)
        lo, hi = plots.nice_range([np.array([lo, hi])], pad=0.0)
        self._set_y_range(
            self.splane, (lo, hi), x={"time": False, "auto": False, "range": (lo, max(0.15 * hi, 1.0))}
        )
        self._put(self.splane, "data", data)
        self._put(self.locus, "data", plots.locus_data(d))
        mag, phase = plots.bode_data(d)
        self._put(self.bode_mag, "data", mag)
        self._put(self.bode_phase, "data", phase)
        pid = d.pid
        margins = (
            f"**Outer loop margins**: GM = {_num(pid.gain_margin_db, 2)} dB "
            f"at ω = {_num(pid.w_phase_cross, 2)} rad/s, "
            f"PM = {_num(pid.phase_margin_deg, 2)}° at ω = {_num(pid.w_gain_cross, 2)} rad/s"
        )
        self._put(self.margins_md, "content", margins)

    # ------------------------------------------------------------------ animation
    @property
    def playback_time(self) -> float:
        """Simulated time the rig shows now [s]."""
        with self._anim_lock:
            clip = self._clip
            return clip.time(time.perf_counter()) if clip is not None else self._t

    @property
    def _plant(self) -> PlantParams:
        """The plant of the shown results (the rig's r and L), or the preset's before any."""
        return self.results.params if self.results is not None else self.base_params

    @property
    def clip(self) -> _Clip | None:
        """The clip the browser is playing, or None while the rig stands still."""
        return self._clip

    def _set_animation_from_results(self) -> None:
        """Take the run of the controller chosen in ``animate`` (after new results or a new choice)."""
        name = self.animate_choice.value
        key = next((k for k, v in CONTROLLERS.items() if v == name), "lqr")
        run = self._shown.get(key)
        if run is None:
            return
        p = self._plant
        tips = tip_positions(run.x[:, 0], run.x[:, 1], p.r, p.L)
        with self._anim_lock:
            if self._run is not None and run is self._run:
                return
            self._run, self._tips = run, tips
            self._run_at = time.perf_counter()
            self._still_stale = True

    def _on_animate_choice(self) -> None:
        self._set_animation_from_results()
        self._on_clip_setting()  # the new controller's run, from where the old one was, at once

    def _on_clip_setting(self) -> None:
        """Speed, trail or animated run changed: a playing clip restarts from where it is."""
        if self._clip is not None:
            self._seek(self.playback_time, play=True)
        else:
            with self._anim_lock:
                self._still_dirty = True

    def _seek(self, t: float, play: bool) -> None:
        """Show time ``t`` [s]; ``play`` starts a clip from there once the results are current."""
        with self._anim_lock:
            self._t = max(0.0, t)
            if self._clip is not None:
                self._stop_clip()
            self._still_dirty = True
            self._start_pending = play
            self._replay_at = None
            changed = play != self._playing
            self._playing = play
        if changed:
            self.play_buttons.options = ("Pause" if play else "Play", *self.play_buttons.options[1:])
        self._flush()

    def _animate_loop(self) -> None:
        next_scrub = 0.0
        while not self._stopped:
            start = time.perf_counter()
            try:
                next_scrub = self._tick(start, next_scrub)
            except Exception:  # a closed connection must not kill the thread noisily
                if self._stopped:
                    return
                log.debug("animation tick failed", exc_info=True)
            time.sleep(max(0.0, TICK - (time.perf_counter() - start)))

    def _tick(self, now: float, next_scrub: float) -> float:
        """Start, follow and end clips; pose the still rig. Returns when to move the time slider next.

        Scene messages delay the next results in the browser (it applies queued
        messages only when it renders a frame), so the ones that follow from
        results wait until the changes pause (:data:`QUIET`); a clip that ends
        during a burst of changes keeps resting on its last pose meanwhile.
        """
        with self._anim_lock:
            run, clip = self._run, self._clip
            if run is None or self._stopped:  # nothing to show yet, or the tab has gone
                return next_scrub
            idle = not (self._dirty or self._busy)
            quiet = idle and now - self._last_request >= QUIET
            paused = idle and now - self._last_request >= REPLAY_AFTER  # the user stopped changing things
            newer = paused and self._run_at > self._clip_run_at
            if clip is not None:
                moved = now - (clip.started + clip.lead + clip.duration)
                if not clip.still_hidden and now >= clip.started + HIDE_STILL_AFTER:
                    with self._atomic():
                        self.rig.show_still(False)
                    clip.still_hidden = True
                    self._last_pose_sent = now
                if newer:  # the user stopped changing things: replay the new run
                    self._start_clip(0.0, now)
                elif moved >= END_MARGIN and (quiet or moved >= CLIP_HOLD - 1.0):
                    self._t = float(clip.run.t[-1])
                    self._stop_clip()
                    self._replay_at = now + LOOP_HOLD
                elif now >= next_scrub:
                    next_scrub = now + SCRUB_PERIOD
                    self.time_slider.value = round(clip.time(now), 2)
            elif self._playing and idle:
                end = float(run.t[-1]) if run.t.size else 0.0
                looping = self.loop.value and self._replay_at is not None and now >= self._replay_at
                if self._start_pending:  # Play, Restart, a tap, a new scenario: at once
                    self._start_clip(self._t if self._t < end else 0.0, now)
                elif newer or (looping and paused):
                    self._start_clip(0.0, now)
            if self._clip is None and (self._still_dirty or (self._still_stale and paused)):
                self._pose_still()
        self._flush()
        return next_scrub

    def _start_clip(self, t0: float, now: float) -> None:
        """Send a clip of the current run from ``t0`` (under ``_anim_lock``)."""
        run = self._run
        assert run is not None
        speed = float(self.speed.value)
        p = self._plant
        glb = playback_glb(
            run, p.r, p.L, t0=t0, speed=speed, trail=bool(self.trail_on.value), lead=LEAD, hold=CLIP_HOLD
        )
        self._t = t0
        with self._atomic():
            if self._clip is not None:
                self.rig.stop()
            self._pose_still()  # the still rig stands where the clip starts until the clip has loaded
            self.rig.show_still(True)
            self._set_label(CONTROLLERS.get(run.spec.controller, run.spec.controller))
            self.rig.play(glb)
        self._clip = _Clip(run, t0, speed, now, LEAD, playback_duration(run, t0, speed))
        self._clip_run_at = self._run_at
        self._start_pending = False
        self._replay_at = None
        self.clips += 1
        self.time_slider.value = round(t0, 2)
        self._last_pose_sent = time.perf_counter()

    def _stop_clip(self) -> None:
        """Replace the clip by the still rig at ``_t`` in one batch (under ``_anim_lock``)."""
        with self._atomic():
            self._pose_still()
            self.rig.show_still(True)
            self.rig.stop()
        self._clip = None
        self.time_slider.value = round(self._t, 2)
        self._last_pose_sent = time.perf_counter()

    def _pose_still(self) -> None:
        """Pose the still rig at ``_t`` of the current run (under ``_anim_lock``).

        Sends nothing when the rig would not visibly move (within
        :data:`STILL_TOLERANCE`): a run's end pose hardly changes from one
        setting to the next, and every scene message costs the browser a frame.
        """
        run, tips = self._run, self._tips
        self._still_dirty = self._still_stale = False
        if run is None or not run.t.size:
            return
        k = min(max(round(self._t / run.spec.dt), 0), run.t.size - 1)
        mode = int(run.mode[k])
        theta, alpha = float(run.x[k, 0]), float(run.x[k, 1])
        trail = np.zeros((0, 3))
        if self.trail_on.value:
            lo = max(0, k - int(TRAIL_SPAN / run.spec.dt))
            trail = tips[np.unique(np.linspace(lo, k, TRAIL_POINTS).astype(int))]
        name = CONTROLLERS.get(run.spec.controller, run.spec.controller)
        label = f"{name} · {Rig.mode_text(mode)}"
        shown = self._still_shown
        if (
            shown is not None
            and shown[2] == mode
            and shown[3] == label
            and abs(shown[0] - theta) < STILL_TOLERANCE
            and abs(shown[1] - alpha) < STILL_TOLERANCE
            and shown[4].shape == trail.shape
            and (not trail.size or np.abs(shown[4] - trail).max() < STILL_TOLERANCE * self.base_params.L)
        ):
            return
        with self._atomic():
            self.rig.set_pose(theta, alpha, mode)
            self._set_label(label)
            self.rig.set_trail(trail)
        self._still_shown = (theta, alpha, mode, label, trail)
        self._last_pose_sent = time.perf_counter()

    def _set_label(self, label: str) -> None:
        if label != self._label:  # text layout is costly in the browser: only on change
            self._label = label
            self.rig.set_label(label)


@dataclass
class _Clip:
    """A playback clip sent to the browser at ``started`` (``time.perf_counter()``)."""

    run: SimResult = field(repr=False)
    t0: float  # simulated time the clip starts at [s]
    speed: float  # simulated seconds per second
    started: float  # when it was sent [s]
    lead: float  # rest before it moves [s]
    duration: float  # wall time it moves [s]
    still_hidden: bool = False

    def time(self, now: float) -> float:
        """Simulated time the clip shows at ``now`` [s] (estimated: the browser starts it on load)."""
        moving = min(max(now - self.started - self.lead, 0.0), self.duration)
        return self.t0 + moving * self.speed


def _same(a: Any, b: Any) -> bool:
    """Equality of widget values, including tuples of arrays (NaN equal to NaN)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b, equal_nan=True))
    return a == b


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _num(x: float, digits: int) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "—"
