"""The dashboard's stored designs: Store design, Paper's Q1–Q4, Recall, Rename, Delete, the table.

:class:`ComparePanel` is built in the Responses tab under the plots. Its buttons change the
session's :class:`~rip_dash.ui.compare.shelf.Shelf` and ask for a recompute; the recompute
worker then calls :meth:`ComparePanel.refresh` (which evaluates the stored designs only when they
or the plant and scenario changed) and draws :meth:`ComparePanel.overlays` over the responses,
each design in its own line style with its name in the legend. Bad input (an empty, duplicate or
too long name, a ninth design) is a message under the buttons. The numbers come from
:func:`rip_dash.results.stored.compare`; the table's text from
:func:`rip_dash.results.stored.comparison_cells`.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Sequence
from typing import Any

import viser

from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.results.stored import MAX_NAME, MAX_STORED, StoredDesign, comparison_cells, paper_designs
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.compare.shelf import Overlay, Shelf
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.results import state

__all__ = ["BUTTONS", "EDIT_BUTTONS", "NONE", "ComparePanel", "md", "table_markdown"]

BUTTONS = ("Store design", "Paper's Q1–Q4")
EDIT_BUTTONS = ("Recall", "Rename", "Delete")
NONE = "(none stored)"

#: The current inputs to store: ``() -> (preset, params, design, sim)``; raises RipDashError.
Current = Callable[[], tuple[str, PlantParams, Any, SimSpec]]


def md(text: str) -> str:
    """``text`` with markdown's punctuation and ``<`` ``>`` escaped (a name is shown as typed)."""
    return re.sub(r"([\\`*_{}\[\]()<>#+\-.!|~])", r"\\\1", text)


def table_markdown(shelf: Shelf) -> str:
    """The comparison as markdown tables: gains and poles, then the Table 1 metrics (in two)."""
    if not shelf.rows:
        return "" if not shelf.problems else "\n".join(f"⚠ {p}" for p in shelf.problems)
    header, cells = comparison_cells(shelf.rows)

    def table(cols: Sequence[int]) -> list[str]:
        rows = [
            [
                md(row[i]) if row is not header and i == 0 else (row[i] or " ").replace("|", "\\|")
                for i in cols
            ]
            for row in [header, *cells]
        ]
        lines = ["| " + " | ".join(r) + " |" for r in rows]
        return [lines[0], "|" + "---|" * len(cols), *lines[1:]]

    names = ", ".join(f"**{md(r.name)}**" for r in shelf.rows)
    lines = [
        f"**Stored designs compared** ({names}) on the current plant and scenario",
        "",
        *table((0, 1, 2, 3)),
        "",
        *table((0, 1, 4, 5, 6)),  # split so that each fits a projector's 300 px panel
        "",
        *table((0, 1, *range(7, len(header)))),
    ]
    lines += [f"⚠ {p}" for p in shelf.problems]
    return "\n".join(lines)


class ComparePanel:
    """The stored designs' widgets and their seams (the session's, tests').

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build (inside the Responses tab).
    cache : SentCache
        The results view's (every write sends only what changed).
    current : callable
        ``() -> (preset, params, design, sim)``: the current inputs (may raise RipDashError).
    recall : callable
        ``recall(stored)``: make a stored design the current inputs (as loading a JSON does).
    request : callable
        Ask for a recompute.
    compute : callable, optional
        The engine seam (:func:`rip_dash.ui.results.state.compute`).
    flush : callable
        Send buffered messages now.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        cache: Any,
        *,
        current: Current,
        recall: Callable[[StoredDesign], None],
        request: Callable[[], None],
        compute: Callable[..., Any] | None = None,
        flush: Callable[[], None] = lambda: None,
    ) -> None:
        self._cache, self._current, self._recall = cache, current, recall
        self._request, self._flush = request, flush
        self._lock = threading.Lock()
        self.shelf = Shelf(compute if compute is not None else state.compute)  # looked up now: patchable
        with gui.add_folder("Stored designs"):
            self.name = gui.add_text(
                "Name",
                initial_value="",
                hint=f"A name for Store design or Rename (at most {MAX_NAME} characters).",
            )
            self.buttons = gui.add_button_group("Store", BUTTONS)
            self.buttons.on_click(lambda _: self._clicked(self.buttons.value))
            self.chosen = gui.add_dropdown("Stored", (NONE,), initial_value=NONE)
            self.edit = gui.add_button_group("Edit", EDIT_BUTTONS)
            self.edit.on_click(lambda _: self._clicked(self.edit.value))
            self.controller = gui.add_dropdown(
                "Overlay", tuple(CONTROLLERS.values()), initial_value=CONTROLLERS["lqr"]
            )
            self.controller.on_update(lambda _: self._request())
            self.message = gui.add_markdown(
                f"Store up to {MAX_STORED} designs; each is drawn over the responses (its name in the "
                "legend) and compared below, on the current plant and scenario."
            )
            self.table = gui.add_markdown("")
        self._shown_names: tuple[str, ...] = ()

    # ------------------------------------------------------------------ actions (public seams)
    def store(self, name: str) -> bool:
        """Store the current inputs as ``name``; False (and a message) if that cannot be."""
        try:
            preset, params, design, sim = self._current()
            self.shelf.add([StoredDesign(name, design, sim, params, preset)])
        except RipDashError as exc:
            return self._say(f"✖ {md(str(exc))}")
        self.name.value = ""
        text = " ".join(name.split())
        return self._changed(f"✔ stored **{md(text)}**", select=text)

    def store_paper(self) -> bool:
        """Store the paper's Q1–Q4 (R = 1) on the current inputs' other settings."""
        try:
            preset, params, design, sim = self._current()
            self.shelf.add(paper_designs(params, design, sim, preset))
        except RipDashError as exc:
            return self._say(f"✖ {md(str(exc))}")
        return self._changed("✔ stored the paper's **Q1–Q4** (R = 1)", select="Q1")

    def recall(self, name: str) -> bool:
        """Make the stored design ``name`` the current inputs."""
        try:
            stored = self.shelf.get(name)
            self._recall(stored)
        except RipDashError as exc:
            return self._say(f"✖ {md(str(exc))}")
        return self._say(f"✔ recalled **{md(stored.name)}**")

    def rename(self, old: str, new: str) -> bool:
        """Rename the stored design ``old`` to ``new``."""
        try:
            name = self.shelf.rename(old, new)
        except RipDashError as exc:
            return self._say(f"✖ {md(str(exc))}")
        self.name.value = ""
        return self._changed(f"✔ renamed **{md(old)}** to **{md(name)}**", select=name)

    def delete(self, name: str) -> bool:
        """Forget the stored design ``name``."""
        try:
            self.shelf.get(name)
        except RipDashError as exc:
            return self._say(f"✖ {md(str(exc))}")
        self.shelf.delete(name)
        return self._changed(f"✔ deleted **{md(name)}**")

    def replace_all(self, designs: Sequence[StoredDesign]) -> None:
        """The stored designs become ``designs`` (a loaded file's)."""
        self.shelf.replace_all(designs)
        self._changed(f"✔ {len(designs)} stored design(s) loaded")

    @property
    def designs(self) -> tuple[StoredDesign, ...]:
        """The stored designs, in stored order."""
        return self.shelf.designs

    # ------------------------------------------------------------------ the pipeline's (worker thread)
    def refresh(self, params: PlantParams, sim: SimSpec) -> None:
        """Evaluate the stored designs if they or the plant and scenario changed; update the table."""
        with self._lock:
            if self.shelf.refresh(params, sim):
                self._cache.put(self.table, "content", table_markdown(self.shelf))

    def overlays(self) -> list[Overlay]:
        """The chosen controller's run of each stored design, in its line style."""
        key = next((k for k, v in CONTROLLERS.items() if v == self.controller.value), "lqr")
        return self.shelf.overlays(key)

    # ------------------------------------------------------------------ internals
    def _clicked(self, label: str) -> None:
        chosen = self.chosen.value
        if label == BUTTONS[0]:
            self.store(self.name.value)
        elif label == BUTTONS[1]:
            self.store_paper()
        elif chosen == NONE:
            self._say("✖ store a design first")
        elif label == "Recall":
            self.recall(chosen)
        elif label == "Rename":
            self.rename(chosen, self.name.value)
        elif label == "Delete":
            self.delete(chosen)

    def _say(self, text: str) -> bool:
        self._cache.put(self.message, "content", text)
        self._flush()
        return text.startswith("✔")

    def _changed(self, text: str, select: str | None = None) -> bool:
        names = self.shelf.names
        if names != self._shown_names:
            self.chosen.options = names or (NONE,)
            self._shown_names = names
        self.chosen.value = select if select in names else (names[0] if names else NONE)
        self._request()
        return self._say(text)
