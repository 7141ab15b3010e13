"""The dashboard's files: the Export tab, downloads in each format, the HTML report, uploads.

:class:`ExportPanel` builds the Export tab's widgets; its clicks go to the session's
dispatch by :class:`~rip_dash.ui.panel.dispatch.ActionId`. :class:`Files` handles them: it
exports the current results (JSON, MATLAB, C header, Python), builds the HTML report on
a thread of its own, and reads an uploaded or given JSON file into a saved state, which
it hands to ``load_state`` (:meth:`rip_dash.ui.panel.actions.Actions.load_state`) to show.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from typing import Any, Protocol

import viser

from rip_dash.design import DesignSpec, default_design
from rip_dash.errors import RipDashError
from rip_dash.export import EXPORT_FORMATS, default_filename, export_text, load_json
from rip_dash.plant.params import PlantParams
from rip_dash.results.stored import StoredDesign
from rip_dash.ui.panel.dispatch import ActionId
from rip_dash.ui.results.state import Results
from rip_dash.ui.web.upload import UploadSlot

__all__ = [
    "EXPORT_LABELS",
    "EXPORT_WAIT",
    "MAX_UPLOAD_BYTES",
    "REPORT_LABEL",
    "ExportPanel",
    "Files",
    "StoredLink",
]

log = logging.getLogger("rip_dash.ui")

EXPORT_WAIT = 1.0  # an export waits at most this long [s] for a recompute in progress
MAX_UPLOAD_BYTES = 1024 * 1024
"""Largest file the upload button accepts [bytes] (1 MB): an export is a few kB. Larger files are
refused before they are decoded, and no uploaded content is kept once it has been read."""

#: Download buttons: export format -> label.
EXPORT_LABELS: dict[str, str] = {"json": "JSON", "m": "MATLAB", "h": "C header", "py": "Python"}
REPORT_LABEL = "HTML report"  # the download button of rip_dash.report.build's page


class ExportPanel:
    """The Export tab's widgets (build it inside the tab); clicks go to ``dispatch(id, event)``.

    viser keeps an uploaded file's bytes as the upload button's value until the tab closes,
    and offers no public way to empty it; the button is replaced by a new, empty one in the
    same place (its own folder) shortly after each upload (:class:`~rip_dash.ui.web.upload.UploadSlot`:
    at once, the page's "Uploading" notification would never end), so no upload stays in memory.

    Parameters
    ----------
    gui : viser.GuiApi
        The session's GUI API, inside the Export tab.
    dispatch : callable
        ``dispatch(id, event)``: runs the action of a click or an upload by its
        :class:`~rip_dash.ui.panel.dispatch.ActionId` value.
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
        self._upload = UploadSlot(gui.add_folder("Load a saved file"), self._add_upload)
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

    @property
    def upload(self) -> Any:
        """The upload button on the page now."""
        return self._upload.button

    def renew_upload(self) -> None:
        """Replace the upload button by an empty one soon (dropping the uploaded bytes viser holds)."""
        self._upload.renew_later()

    def close(self) -> None:
        """The tab has gone: renew the upload button no more."""
        self._upload.close()


class StoredLink(Protocol):
    """The session's stored designs (:class:`rip_dash.ui.compare.ComparePanel`), as files see them."""

    @property
    def designs(self) -> tuple[StoredDesign, ...]:
        """The stored designs, in stored order."""

    def replace_all(self, designs: Sequence[StoredDesign]) -> None:
        """The stored designs become ``designs``."""


class Files:
    """Downloads, the HTML report and uploads of one session; :meth:`handlers` are its actions.

    Parameters
    ----------
    export : ExportPanel
        Where downloads and uploads report.
    preset : callable
        The name of the plant in use (a preset's, or a fitted or loaded plant's), for exports.
    wait_idle : callable
        ``wait_idle(timeout)``: wait for a recompute in progress.
    results : callable
        The latest results, or None.
    load_state : callable
        ``load_state(preset, params, design, sim)``: show a loaded file's state.
    report_sweeps : callable, optional
        The sizes of the HTML report's sweeps, the keyword arguments of
        :class:`rip_dash.report.build.SweepOptions` (the analysis tabs': the report shows what
        they would run); may raise a :class:`~rip_dash.errors.RipDashError`, which the page
        shows. None: the report's own defaults.
    flush : callable
        Send buffered messages now.
    stored : StoredLink, optional
        The session's stored designs: exported in the JSON and the report, replaced by a loaded
        file's ``stored`` list (a file without one leaves them as they are). Also the attribute
        :attr:`stored`, which the session sets once its parts are built.
    """

    def __init__(
        self,
        export: ExportPanel,
        *,
        preset: Callable[[], str],
        wait_idle: Callable[[float], bool],
        results: Callable[[], Results | None],
        load_state: Callable[[str, PlantParams, DesignSpec, Any], None],
        report_sweeps: Callable[[], Mapping[str, Any]] | None = None,
        flush: Callable[[], None] = lambda: None,
        stored: StoredLink | None = None,
    ) -> None:
        self.export, self._preset = export, preset
        self.stored: StoredLink | None = stored  #: the session's stored designs, or None
        self._wait_idle, self._results, self._load_state = wait_idle, results, load_state
        self._report_sweeps = report_sweeps
        self._flush = flush
        self._report: Future[str | None] | None = None  # the HTML report being built

    def handlers(self) -> dict[ActionId, Callable[[Any], Any]]:
        """The actions this part handles (every download, the report, the upload), by id."""
        downloads = {ActionId(f"export_{f}"): lambda e, f=f: self.download(f, e) for f in EXPORT_FORMATS}
        return downloads | {ActionId.EXPORT_REPORT: self.report, ActionId.UPLOAD: self.upload}

    def download(self, fmt: str, event: Any = None) -> str | None:
        """Export the current results as ``fmt``; sends the file to the clicking tab. Returns the text."""
        self._wait_idle(EXPORT_WAIT)
        res = self._results()
        if res is None:
            self.export.message.content = "✖ nothing to export yet"
            return None
        try:
            text = export_text(fmt, res.designs, sim=res.sim, preset=self._preset(), stored=self._designs())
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
        from rip_dash.report.build import (  # plotly: on the first report
            REPORT_FILENAME,
            SweepOptions,
            build_report,
        )

        self._wait_idle(EXPORT_WAIT)
        res = self._results()
        if res is None:
            self.export.message.content = "✖ nothing to report yet"
            self._flush()
            return None
        try:
            sizes = self._report_sweeps() if self._report_sweeps is not None else {}
            sweeps = SweepOptions(**sizes)
            text = build_report(
                res.params,
                res.designs.spec,
                res.sim,
                sweeps=sweeps,
                preset=self._preset(),
                skip_failed_sweeps=True,
                stored=self._designs(),
            )
        except RipDashError as exc:
            self.export.message.content = f"✖ the HTML report failed: {exc}"
            self._flush()
            return None
        data = text.encode("utf-8")
        if client is not None:
            client.send_file_download(REPORT_FILENAME, data, save_immediately=True)
        ga, gb = sweeps.grids()
        whose = "default" if self._report_sweeps is None else "the Robustness and Region of attraction tabs'"
        self.export.message.content = (
            f"✔ downloaded **{REPORT_FILENAME}** ({len(data) / 1e6:.1f} MB); sweeps of {whose} sizes: "
            f"{sweeps.samples:,} plants within ±{sweeps.tolerance:g} %, {ga.n} × {gb.n} starts"
        )
        self._flush()
        return text

    def _designs(self) -> tuple[StoredDesign, ...]:
        return () if self.stored is None else self.stored.designs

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
        self._load_state(state.preset, state.params, design, sim)
        if self.stored is not None and data.get("stored") is not None:
            self.stored.replace_all(state.stored)
        self.export.message.content = f"✔ loaded **{name}** (preset {self._preset()})"
        self._flush()
        return True
