"""The Rig tab: a recording of the user's rig against the model, and a fit of its parameters.

Upload a recording (a CSV with ``t, theta, alpha, u``: :mod:`rip_dash.recording`) and the
tab replays it open loop through the current plant, driven by the recorded voltage from the
recorded state (:func:`rip_dash.identify.compare`), and overlays the measured and simulated
alpha and theta with the RMSE of each: sim against hardware at a glance. The overlay follows
the plant: a new preset or a moved plant slider replays it again (:meth:`RigView.show`).

Fit runs :func:`rip_dash.identify.identify` on the ticked parameters, starting from the current
plant, on its own thread with a progress bar and a status line (the run is kept by
:class:`rip_dash.ui.rig.fit_panel.FitPanel`, which this view composes); Cancel, a new upload or a
closed tab stop it. Its result adds the fitted plant's replay to the overlay, and a table of
the fitted values, their 95 % intervals and the RMSE before and after. "Use these parameters"
makes the fitted plant the session's, as choosing a preset does (every controller redesigned on
it: :meth:`rip_dash.ui.panel.actions.Actions.use_plant`); "Export rig" downloads it as a preset file,
the one ``rip-dash identify -o`` writes.

A recording may be up to :data:`MAX_RECORDING_BYTES` (16 MB: a minute at 1 kHz is about 5.5 MB
as ``simulate --csv`` writes it); larger files are refused before they are decoded. As for the
Export tab's upload, the button is replaced by an empty one shortly after the file has arrived
(:class:`~rip_dash.ui.web.upload.UploadSlot`), so the uploaded bytes are dropped once parsed;
only the parsed arrays are kept.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from rip_dash.errors import RipDashError
from rip_dash.identify import FITTABLE, Comparison, Identification, check_fit_names, compare
from rip_dash.plant.params import PARAM_INFO, PlantParams
from rip_dash.recording import Recording, parse_recording
from rip_dash.ui.results.results_view import SentCache
from rip_dash.ui.results.state import Results
from rip_dash.ui.rig import rig_plots
from rip_dash.ui.rig import rig_texts as tx
from rip_dash.ui.rig.fit_job import FitJob, FitRun
from rip_dash.ui.rig.fit_panel import FitPanel
from rip_dash.ui.web.upload import UploadSlot

__all__ = ["DEFAULT_FIT", "MAX_RECORDING_BYTES", "SHOWN_FIT", "RigView"]

log = logging.getLogger("rip_dash.ui")

MAX_RECORDING_BYTES = 16 * 1024 * 1024
"""Largest recording the Rig tab's upload accepts [bytes] (16 MB)."""

#: Parameters ticked to fit at the start (the issue's four).
DEFAULT_FIT: tuple[str, ...] = ("Jeq", "eta", "Beq", "Bp")
#: Parameters offered at the top; the other fittable ones are in a folder "more".
SHOWN_FIT: tuple[str, ...] = ("Jeq", "eta", "Beq", "Bp", "Tc")

_INTRO = (
    "Your rig against the model: a CSV with columns **t, theta, alpha, u** (s, rad, rad, V; α = 0 "
    "upright; other columns ignored, so a `rip-dash simulate --csv` file will do)."
)
_INTERNAL = "internal error (see the server log)"
_EMPTY = np.zeros(2)


class RigView:
    """The Rig tab's widgets and what they do (build it inside the tab).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build.
    cache : SentCache
        The page's writer (closed when the tab goes: nothing is sent after).
    plant : callable
        ``plant() -> (params, model)``: the session's current plant and model.
    rig : callable
        ``rig() -> (label, counts)``: what the plant is called (a preset name) and its
        encoder counts per revolution (written into an exported rig).
    use : callable
        ``use(label, params)``: make ``params`` the session's plant.
    flush : callable
        Send buffered messages now.

    Attributes
    ----------
    fit_panel : FitPanel
        The fit run: its Fit and Cancel buttons, progress bar, status line and thread, under
        this view's lock. ``fit_button``, ``cancel_button``, ``progress`` and ``status`` are its
        widgets; this view wires the buttons' clicks and shows a fit's result.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        cache: SentCache,
        *,
        plant: Callable[[], tuple[PlantParams, str]],
        rig: Callable[[], tuple[str, int]],
        use: Callable[[str, PlantParams], None],
        flush: Callable[[], None] = lambda: None,
    ) -> None:
        self.gui, self._cache, self._flush = gui, cache, flush
        self._plant, self._rig, self._use = plant, rig, use
        self._lock = threading.RLock()
        self._closed = False
        self._recording: Recording | None = None
        self._current: Comparison | None = None  # the current plant's replay
        self._current_key: tuple[PlantParams, str] | None = None
        self._started: tuple[Comparison, str, int] | None = None  # the last fit's replay, label, counts
        self._result: Identification | None = None
        self._fitted: Comparison | None = None
        self._fit_label, self._fit_counts = "", 0

        gui.add_markdown(_INTRO)
        self._upload = UploadSlot(gui.add_folder("Recording"), self._add_upload)
        self.message = gui.add_markdown("")  #: one line: the upload loaded, or why not
        self.summary = gui.add_markdown("")  #: the current plant against the recording, with the RMSE
        self.plots: dict[str, Any] = {}
        for key, (title, ylabel) in rig_plots.OVERLAY_SIGNALS.items():
            self.plots[key] = gui.add_uplot(
                (_EMPTY, _EMPTY, _EMPTY, _EMPTY),
                rig_plots.overlay_series(),
                title=title,
                axes=({"label": "t [s]"}, {"label": ylabel, "size": 50}),
                scales={"x": {"time": False}},
                aspect=2.6,
                legend={"live": False},
            )
        # no button icons: viser reads its icon zip afresh for every icon (bench_load: a fifth
        # of a classroom's server CPU went to reading it for the Rig tab's five buttons)
        self.fit_boxes: dict[str, Any] = {}
        with gui.add_folder("Parameters to fit"):
            for name in SHOWN_FIT:
                self._add_box(name)
            with gui.add_folder("more", expand_by_default=False):
                for name in FITTABLE:
                    if name not in SHOWN_FIT:
                        self._add_box(name)
        # the fit run (Fit and Cancel, progress bar, status line) under this view's lock: one state
        self.fit_panel = FitPanel(gui, cache, on_done=self._show_fit, lock=self._lock, flush=flush)
        self.fit_button, self.cancel_button = self.fit_panel.fit_button, self.fit_panel.cancel_button
        self.progress, self.status = self.fit_panel.progress, self.fit_panel.status
        self.fit_button.on_click(lambda _: self._guarded(self.fit))
        self.cancel_button.on_click(lambda _: self._guarded(self.cancel))
        self.fit_md = gui.add_markdown("")  #: the fitted values, their intervals, the RMSE before and after
        self.use_button = gui.add_button("Use these parameters", disabled=True)
        self.use_button.on_click(lambda _: self._guarded(self.use))
        self.export_button = gui.add_button("Export rig", disabled=True)
        self.export_button.on_click(lambda e: self._guarded(self.export, e))

    # ------------------------------------------------------------------ building
    def _add_upload(self) -> Any:
        upload = self.gui.add_upload_button(
            "Upload a recording (CSV)",
            mime_type="text/csv,.csv,text/plain",
            hint=f"t, theta, alpha, u [s, rad, rad, V]; at most {MAX_RECORDING_BYTES // (1024 * 1024)} MB.",
        )
        upload.on_upload(lambda e: self._guarded(self._on_upload, e))
        return upload

    def _add_box(self, name: str) -> None:
        unit, what = tx.unit(name), PARAM_INFO[name][1]
        label = f"{name} [{unit}]" if unit else name
        self.fit_boxes[name] = self.gui.add_checkbox(label, name in DEFAULT_FIT, hint=what)

    def renew_upload(self) -> None:
        """Replace the upload button by an empty one soon (dropping the uploaded bytes viser holds)."""
        self._upload.renew_later()

    @property
    def upload(self) -> Any:
        """The upload button on the page now."""
        return self._upload.button

    # ------------------------------------------------------------------ public seams
    @property
    def recording(self) -> Recording | None:
        """The recording shown, or None."""
        return self._recording

    @property
    def current(self) -> Comparison | None:
        """The current plant's replay of the recording, or None."""
        return self._current

    @property
    def result(self) -> Identification | None:
        """The last fit of the recording shown, or None."""
        return self._result

    @property
    def fitted(self) -> Comparison | None:
        """The fitted plant's replay of the recording, or None."""
        return self._fitted

    @property
    def running(self) -> FitRun | None:
        """The fit in flight, or None."""
        return self.fit_panel.running

    @property
    def job(self) -> FitJob:
        """The fit's thread (:attr:`FitPanel.job <rip_dash.ui.rig.fit_panel.FitPanel.job>`)."""
        return self.fit_panel.job

    def fit_names(self) -> list[str]:
        """The ticked parameters, in the order of the boxes."""
        return [name for name, box in self.fit_boxes.items() if box.value is True]

    def load_recording(self, name: str, content: bytes) -> bool:
        """Show the recording ``content`` (a CSV file's bytes) against the current plant; True if shown.

        A fit in flight is cancelled. A bad file (too big, not UTF-8, not a valid recording,
        :mod:`rip_dash.recording`) gives a one-line message and keeps the recording shown before.
        """
        name = tx.safe_name(name)
        with self._lock:
            self.fit_panel.cancel("a new recording was uploaded")
            if len(content) > MAX_RECORDING_BYTES:
                return self._refuse(
                    f"could not load **{tx.escape(name)}**: {len(content) / (1024 * 1024):.1f} MB is over "
                    f"the {MAX_RECORDING_BYTES // (1024 * 1024)} MB limit of a recording"
                )
            try:
                rec = parse_recording(content, name)
                params, model = self._plant()
                cmp = compare(params, rec, model=model)
            except RipDashError as exc:
                return self._refuse(f"could not load **{tx.escape(name)}**: {tx.escape(str(exc))}")
            self._recording, self._current, self._current_key = rec, cmp, (params, model)
            self._result = self._fitted = None
            put = self._cache.put
            put(self.message, "content", f"✔ loaded **{tx.escape(name)}**")
            put(self.summary, "content", tx.comparison_markdown(self._rig()[0], rec, cmp))
            self.fit_panel.ready("Tick the parameters to fit, then Fit.")
            put(self.fit_md, "content", "")
            put(self.use_button, "disabled", True)
            put(self.export_button, "disabled", True)
            self._draw()
        self._flush()
        return True

    def fit(self) -> FitRun | None:
        """Start fitting the ticked parameters, from the current plant; the run, or None (a message)."""
        with self._lock:
            rec = self._recording
            if rec is None:
                self.fit_panel.say("✖ upload a recording first")
                self._flush()
                return None
            try:
                names = check_fit_names(self.fit_names())
                params, model = self._plant()
                before = self._current
                if before is None or self._current_key != (params, model):
                    before = compare(params, rec, model=model)
            except RipDashError as exc:
                self.fit_panel.say(f"✖ {tx.escape(str(exc))}")
                self._flush()
                return None
            label, counts = self._rig()
            run = self.fit_panel.start(rec, names, params, model=model, label=label)
            if run is None:  # stopped
                return None
            self._started = (before, label, counts)
        self._flush()
        return run

    def cancel(self) -> bool:
        """Cancel the fit in flight; True if there was one."""
        with self._lock:
            cancelled = self.fit_panel.cancel("cancelled")
        self._flush()
        return cancelled

    def wait(self, timeout: float = 60.0) -> bool:
        """Wait up to ``timeout`` [s] for the fit started last to end, its result shown; True if it has."""
        return self.fit_panel.wait(timeout)

    def use(self) -> bool:
        """Make the fitted plant the session's (every controller redesigned on it); True if done."""
        res = self._result
        if res is None:
            return False
        name = tx.rig_name(res.recording)
        self._use(name, res.params)
        done = f"✔ the session's plant is now **{name}**: every controller redesigned on it"
        self.fit_panel.say(done)
        self._flush()
        return True

    def export(self, event: Any = None) -> str | None:
        """Download the fitted rig as a preset file (``rip-dash identify -o``); returns its text."""
        with self._lock:
            res, label, counts = self._result, self._fit_label, self._fit_counts
        if res is None:
            return None
        name = tx.rig_name(res.recording)
        text = res.to_preset_json(name, base_label=label, encoder_counts=counts)
        client = getattr(event, "client", None)
        if client is not None:
            client.send_file_download(f"{name}.json", text.encode("utf-8"), save_immediately=True)
        self.fit_panel.say(f"✔ downloaded **{name}.json** ({len(text)} bytes)")
        self._flush()
        return text

    def show(self, results: Results) -> None:
        """A new result: replay the recording again if the plant or the model changed."""
        with self._lock:
            rec = self._recording
            key = (results.params, results.sim.model)
            if rec is None or key == self._current_key or self._closed:
                return
            try:
                cmp = compare(key[0], rec, model=key[1])
            except RipDashError as exc:
                message = f"✖ cannot replay the recording: {tx.escape(str(exc))}"
                self._cache.put(self.summary, "content", message)
                return
            except Exception:  # the recompute worker's results stay on screen whatever happens here
                log.exception("replay of the recording failed")
                self._cache.put(self.summary, "content", f"✖ cannot replay the recording: {_INTERNAL}")
                return
            self._current, self._current_key = cmp, key
            self._cache.put(self.summary, "content", tx.comparison_markdown(self._rig()[0], rec, cmp))
            self._draw()

    def stop(self) -> None:
        """The tab has gone: stop the fit in flight; nothing more is done."""
        with self._lock:
            self._closed = True
        self._upload.close()
        self.fit_panel.stop()  # without the lock: the fit's thread may be waiting for it

    # ------------------------------------------------------------------ internals
    def _guarded(self, action: Callable[..., Any], *args: Any) -> None:
        """Run a widget's action on viser's thread; a bug is a line in the page, never a dead tab."""
        if self._closed:
            return
        try:
            action(*args)
        except Exception:
            log.exception("Rig tab action failed")
            self._cache.put(self.message, "content", f"✖ {_INTERNAL}")
            self._flush()

    def _on_upload(self, event: Any) -> None:
        target = getattr(event, "target", None)
        file = (target if target is not None else self.upload).value
        self.renew_upload()
        name, content = file.name, file.content
        del file
        self.load_recording(name, content if isinstance(content, bytes) else b"")

    def _refuse(self, message: str) -> bool:
        self._cache.put(self.message, "content", f"✖ {message}")
        self._flush()
        return False

    def _draw(self) -> None:
        """Both overlay plots from the recording and the replays (under the lock)."""
        rec = self._recording
        if rec is None:
            return
        current = None if self._current is None else self._current.X
        fitted = None if self._fitted is None else self._fitted.X
        for key, handle in self.plots.items():
            data = rig_plots.overlay_data(rec, current, fitted, key)
            self._cache.put(handle, "scales", rig_plots.overlay_scales(data))
            self._cache.put(handle, "data", data)

    def _show_fit(self, run: FitRun, res: Identification) -> None:
        """The fit in flight has ended (:class:`FitPanel`'s ``on_done``, under the lock): its replay,
        table, Use and Export."""
        if self._recording is None or self._started is None:  # not expected: a fit needs both
            return
        before, label, counts = self._started
        try:
            fitted = res.compare(self._recording)
        except RipDashError as exc:  # not expected: the fit's own recording
            log.error("replay of a fit failed: %s", exc)
            fitted = None
        self._result, self._fitted = res, fitted
        self._fit_label, self._fit_counts = label, counts
        put = self._cache.put
        put(self.fit_md, "content", tx.fit_markdown(res, before, label))
        put(self.use_button, "disabled", False)
        put(self.export_button, "disabled", False)
        self._draw()
