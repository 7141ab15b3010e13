"""The Lab tab's chooser: the shipped labs' dropdown, the upload slot and the message line.

:class:`LabChooser` turns a choice or an uploaded file into a
:class:`~rip_dash.ui.lab.run.LabSource` and hands it to its ``start`` callback; a file that is
not a lab gets its ``FILE:LINE`` problems in the message line and nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from rip_dash.lab.model import LabError, shipped_labs
from rip_dash.ui.lab.run import MAX_UPLOAD_BYTES, LabSource, load_source, parse_upload
from rip_dash.ui.lab.text import plain
from rip_dash.ui.rig.rig_texts import safe_name
from rip_dash.ui.web.upload import UploadSlot

__all__ = ["NONE_CHOSEN", "LabChooser"]

NONE_CHOSEN = "(choose a lab)"
_CHOOSER_ORDER = 1e12  # the chooser stays below the lab's widgets, whenever they are built
_MAX_ISSUES = 8  # lines of a bad file's problems shown


class LabChooser:
    """The chooser's widgets (build it inside the Lab tab).

    Parameters
    ----------
    gui : viser.GuiApi
        The session's GUI.
    start : callable
        ``start(source)``: run the chosen or uploaded lab.
    flush : callable
        Send buffered messages now.
    """

    def __init__(
        self, gui: viser.GuiApi, start: Callable[[LabSource], None], flush: Callable[[], None]
    ) -> None:
        self.gui, self._start, self._flush = gui, start, flush
        self.chooser = gui.add_dropdown(
            "lab",
            (NONE_CHOSEN, *shipped_labs()),
            initial_value=NONE_CHOSEN,
            hint="A guided lab: steps that set the inputs, questions checked at once.",
            order=_CHOOSER_ORDER + 1,
        )
        self.chooser.on_update(lambda e: self._on_choose(e))
        folder = gui.add_folder("Upload a lab file", order=_CHOOSER_ORDER + 2)
        self.upload = UploadSlot(folder, self._add_upload)
        self.message = gui.add_markdown("", order=_CHOOSER_ORDER + 3)

    def load_upload(self, name: str, content: bytes) -> bool:
        """Start an uploaded lab file; a clear message (``FILE:LINE: ...``) if it is not one,
        the session unchanged. True if it started."""
        name = safe_name(name)
        try:
            source = parse_upload(name, content)
        except LabError as exc:
            self.refuse(name, exc)
            return False
        self.message.content = f"✔ started **{plain(name)}**"
        self._start(source)
        return True

    def refuse(self, name: str, exc: LabError) -> None:
        """Show why ``name`` is not a lab (its first problems)."""
        lines = [plain(str(issue)) for issue in exc.issues[:_MAX_ISSUES]]
        more = len(exc.issues) - len(lines)
        if more > 0:
            lines.append(f"(and {more} more)")
        self.message.content = f"✖ could not open **{plain(name)}**:\n\n" + "\n\n".join(lines)
        self._flush()

    def close(self) -> None:
        """The tab has gone: stop renewing the upload slot."""
        self.upload.close()

    def _add_upload(self) -> Any:
        upload = self.gui.add_upload_button(
            "Upload a lab (.toml)",
            icon=viser.Icon.UPLOAD,
            mime_type=".toml,text/plain,application/toml",
            hint=f"A lab file (TOML, docs/labs.md), at most {MAX_UPLOAD_BYTES // 1_000_000} MB.",
        )
        upload.on_upload(lambda e: self._on_upload(e))
        return upload

    def _on_choose(self, event: Any) -> None:
        name = self.chooser.value
        if name == NONE_CHOSEN or event.client is None:
            return
        if name not in shipped_labs():  # anything can arrive over the websocket
            self.chooser.value = NONE_CHOSEN
            return
        try:
            source = load_source(name)
        except LabError as exc:
            self.refuse(name, exc)
            return
        self.message.content = ""
        self._start(source)

    def _on_upload(self, event: Any) -> None:
        target = getattr(event, "target", None)
        file = (target if target is not None else self.upload.button).value
        self.upload.renew_later()  # not at once: the page's upload notice must see 100 % first
        self.load_upload(file.name, file.content)
