"""The widgets of a running lab: :class:`StepView`.

While a lab runs, a header (title, step, score), the student's name box and Back/Next stay; the
current step's widgets are rebuilt per step: its title and text, a download button for an
identify step's recording, and per question its text, an answer box, a Check button and the
feedback line. The view shows; :class:`~rip_dash.ui.lab.lab_panel.LabPanel` decides.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import viser

from rip_dash.ui.lab.run import LabRun
from rip_dash.ui.lab.text import answer_label, lab_markdown, plain

__all__ = ["StepActions", "StepView"]


@dataclass(frozen=True)
class StepActions:
    """What the view's widgets call: ``name(text)``, ``back()``, ``next()``,
    ``checker(qid, box)`` (a Check button's callback) and ``download(client)``."""

    name: Callable[[str], Any]
    back: Callable[[], Any]
    next: Callable[[], Any]
    checker: Callable[[str, Any], Callable[[Any], Any]]
    download: Callable[[Any], Any]


class StepView:
    """The lab's widgets (call its methods inside the Lab tab, under the panel's lock)."""

    def __init__(self, gui: viser.GuiApi, actions: StepActions, *, shared: bool) -> None:
        self.gui, self.actions, self.shared = gui, actions, shared
        self.boxes: dict[str, Any] = {}  #: question id -> its answer box (this step's)
        self.feedback: dict[str, Any] = {}  #: question id -> its feedback line (this step's)
        self.recording: Path | None = None  #: the current step's recording (an identify step)
        self.text: Any = None  #: the step's title and text (a markdown handle)
        self.header: Any = None
        self.name_box: Any = None
        self.steps: Any = None
        self._lab_widgets: list[Any] = []
        self._step_widgets: list[Any] = []

    def build_lab(self, run: LabRun) -> None:
        """The widgets that stay while ``run`` runs (any earlier lab's removed)."""
        for handle in self._lab_widgets:
            handle.remove()
        gui = self.gui
        self.header = gui.add_markdown("")
        self.name_box = gui.add_text("your name", run.name or "", visible=not self.shared)
        self.name_box.on_update(lambda e: e.client is not None and self.actions.name(self.name_box.value))
        self.steps = gui.add_button_group("step", ("Back", "Next"))
        self.steps.on_click(lambda e: self._step(self.steps.value))
        self._lab_widgets = [self.header, self.name_box, self.steps]

    def _step(self, which: str) -> Any:
        return self.actions.back() if which == "Back" else self.actions.next()

    def show_header(self, run: LabRun) -> None:
        """Title, step k of n, score."""
        score, of = run.score()
        self.header.content = (
            f"**{plain(run.lab.title)}** · step {run.step + 1} of {len(run.lab.steps)} · "
            f"{score} of {of} right"
        )

    def show_step(self, run: LabRun) -> None:
        """The current step's widgets, the last answers given in its boxes."""
        step = run.current
        for handle in self._step_widgets:
            handle.remove()
        self.boxes, self.feedback = {}, {}
        gui = self.gui
        self.text = gui.add_markdown(f"### {plain(step.title)}\n\n{lab_markdown(step.text)}")
        widgets = [self.text]
        self.recording = None
        if step.identify is not None:  # the rig's recording, for the student's own fit in the Rig tab
            widgets.append(self._recording_button(Path(step.identify["recording"])))
        for j, q in enumerate(step.questions):
            widgets.append(gui.add_markdown(f"**Question {j + 1}.** {lab_markdown(q.ask)}"))
            last = run.questions.get(q.id)
            if q.kind == "choice":
                options = ("", *q.options)
                initial = last.given if last is not None and last.given in options else ""
                box = gui.add_dropdown(answer_label(j), options, initial_value=initial)
            else:
                box = gui.add_text(answer_label(j), last.given if last is not None else "")
            check = gui.add_button(f"Check {answer_label(j).lower()}")
            check.on_click(self.actions.checker(q.id, box))
            shown = run.feedback(q.id)
            line = gui.add_markdown(shown.markdown(run.lab.reveal) if shown is not None else "")
            self.boxes[q.id], self.feedback[q.id] = box, line
            widgets += [box, check, line]
        self._step_widgets = widgets
        self.show_header(run)

    def _recording_button(self, path: Path) -> Any:
        """A button that downloads a step's recording (a file next to the lab, checked by the lab)."""
        button = self.gui.add_button(
            f"Download {path.name}",
            icon=viser.Icon.DOWNLOAD,
            hint="The rig's recording: upload it in the Rig tab and fit it.",
        )
        self.recording = path
        button.on_click(lambda e: e.client is not None and self.actions.download(e.client))
        return button
