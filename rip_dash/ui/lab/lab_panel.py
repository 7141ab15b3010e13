"""The Lab tab of the dashboard: choose or upload a lab, walk its steps, answer its questions.

:class:`LabPanel` lives in the left panel's "Lab" tab. With no lab it holds only the chooser
(a dropdown of the shipped labs and an upload button): the step's widgets are built when a
lab starts, and rebuilt per step (a title, the step's text, and per question its text, an
answer box, a Check button and the feedback line).

Each step applies its ``set`` through the session's ``load_state`` (the path a loaded JSON
export takes), disables its ``lock``ed inputs (enabled again on the next step) and opens its
``show`` tab (:mod:`rip_dash.ui.lab.inputs`). Grading and the reveal rule are
:class:`~rip_dash.ui.lab.run.LabRun`'s.

Progress: a private session learns its browser's random student key from localStorage
(:meth:`LabPanel.attach`, on a thread of its own, as :mod:`rip_dash.ui.web.restart` does)
and keeps its name, step and answers in the class database
(:class:`rip_dash.lab.classdb.ClassDB`: ``join``, ``set_step``, ``answer``; ``progress`` to
resume a reloaded tab). A shared session (``--shared``) stores nothing: every viewer sees
it, so Next moves them all. Either listens for the teacher's "move everyone"
(:class:`~rip_dash.ui.lab.store.MovePoller`, one thread per process).
"""

from __future__ import annotations

import logging
import secrets
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import viser

from rip_dash.errors import RipDashError
from rip_dash.lab.model import LabError, shipped_labs
from rip_dash.ui.lab.inputs import lock_inputs, open_tab_html, shown_already, step_state, tab_path
from rip_dash.ui.lab.run import MAX_UPLOAD_BYTES, Feedback, LabRun, LabSource, load_source, parse_upload
from rip_dash.ui.lab.store import Store, poller
from rip_dash.ui.rig.rig_texts import escape, safe_name
from rip_dash.ui.web.tabs import TabSpec
from rip_dash.ui.web.upload import UploadSlot

__all__ = ["LAB_TAB", "NONE_CHOSEN", "STUDENT_KEY", "LabLink", "LabOptions", "LabPanel", "answer_label"]

log = logging.getLogger("rip_dash.ui")

LAB_TAB = "Lab"
"""The label of the left panel's tab holding the Lab panel (:func:`rip_dash.ui.page.build_page`)."""
STUDENT_KEY = "rip-dash-student"
"""The browser's localStorage key holding its random student key (shared by its tabs)."""
NONE_CHOSEN = "(choose a lab)"
_CHOOSER_ORDER = 1e12  # the chooser stays below the lab's widgets, whenever they are built
_MAX_ISSUES = 8  # lines of a bad file's problems shown


def _log_failure(future: Future[Any]) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.error("lab: checking an answer failed", exc_info=future.exception())


def answer_label(j: int) -> str:
    """The label of the ``j``-th (0-based) question's answer box in a step: ``"Q1"``."""
    return f"Q{j + 1}"


def _plain(text: str) -> str:
    """Text shown as itself: markdown's characters escaped, ``<`` as an entity."""
    return escape(text.replace("<", "&lt;"))


def _text(markdown: str) -> str:
    """A lab's own markdown, with no raw HTML (viser renders HTML unsanitised)."""
    return markdown.replace("<", "&lt;")


@dataclass(frozen=True)
class LabOptions:
    """How a session's Lab panel starts.

    Attributes
    ----------
    start : LabSource, optional
        The lab of ``rip-dash serve --lab`` (the page opens the Lab tab at once).
    store : callable
        Gives the class database (opened once per process), or None for no progress kept.
    shared : bool
        The session is shared by every viewer: nothing is stored per student.
    """

    start: LabSource | None = None
    store: Callable[[], Store | None] = field(default=lambda: None)
    shared: bool = False


@dataclass(frozen=True)
class LabLink:
    """What the Lab panel uses of its session.

    Attributes
    ----------
    panel : ControlPanel
        The inputs (locked by name).
    load_state : callable
        ``load_state(preset, params, design, sim)``: show a step's inputs (as a loaded file).
    layout : sequence of TabSpec
        The results panel's tabs (:data:`rip_dash.ui.page.RESULTS_LAYOUT`).
    flush : callable
        Send buffered messages now.
    plant : callable
        The session's plant (``Setup.params``): a step whose inputs are shown already is not
        applied again.
    """

    panel: Any
    load_state: Callable[[str, Any, Any, Any], None]
    layout: Sequence[TabSpec]
    flush: Callable[[], None] = lambda: None
    plant: Callable[[], Any] = lambda: None


class LabPanel:
    """The Lab tab's widgets and one session's lab (build it inside the tab).

    Parameters
    ----------
    gui : viser.GuiApi
        The session's GUI (at its root: the script that opens tabs must stay mounted).
    tab : viser.GuiTabHandle
        The Lab tab, where every other widget goes (callbacks build in it too).
    link : LabLink
        The session's inputs, ``load_state`` and results tabs.
    options : LabOptions
        The starting lab, the store, shared or not.
    """

    def __init__(self, gui: viser.GuiApi, tab: Any, link: LabLink, options: LabOptions | None = None) -> None:
        self.gui, self.tab, self.link = gui, tab, link
        self.options = options or LabOptions()
        self._lock = threading.RLock()
        self.run: LabRun | None = None  #: the lab in progress
        self.student: str | None = None  #: the browser's random key, once it answered
        self.locked: tuple[str, ...] = ()  #: the current step's locked widget names
        self.boxes: dict[str, Any] = {}  #: question id -> its answer box (this step's)
        self.feedback: dict[str, Any] = {}  #: question id -> its feedback line (this step's)
        self._step_widgets: list[Any] = []
        self._lab_widgets: list[Any] = []
        self._unlisten: Callable[[], None] | None = None
        self._nonce = uuid.uuid4().hex[:8]
        self._opened = 0
        self._stopped = False
        self._client: Any = None  # the browser tab (attach), for its localStorage
        self.recording: Path | None = None  #: the current step's recording (an identify step), downloadable
        self._timeout = 10.0
        self._asked = False  # the student key was asked for
        self._depth = 0  # nested _building() calls of the thread holding the lock
        self._checks = ThreadPoolExecutor(1, thread_name_prefix="rip-dash-lab-check")  # in click order
        self.bridge = gui.add_html("")  # the script that opens the step's tab (inputs.open_tab_html)
        with self._building():
            self._build_chooser()
        if self.options.start is not None:
            self.start(self.options.start)

    @contextmanager
    def _building(self) -> Iterator[None]:
        """Hold the lock and build in the Lab tab (viser's container is per thread; a tab
        handle may be entered by one thread at a time, once)."""
        with self._lock:
            self._depth += 1
            try:
                if self._depth == 1:
                    with self.tab:
                        yield
                else:
                    yield
            finally:
                self._depth -= 1

    def _build_chooser(self) -> None:
        gui = self.gui
        self.chooser = gui.add_dropdown(
            "lab",
            (NONE_CHOSEN, *shipped_labs()),
            initial_value=NONE_CHOSEN,
            hint="A guided lab: steps that set the inputs, questions checked at once.",
            order=_CHOOSER_ORDER + 1,
        )
        self.chooser.on_update(lambda e: self._on_choose(e))
        folder = gui.add_folder("Upload a lab file", order=_CHOOSER_ORDER + 2)
        self._upload = UploadSlot(folder, self._add_upload)
        self.message = gui.add_markdown("", order=_CHOOSER_ORDER + 3)

    # ------------------------------------------------------------------ public seams
    @property
    def store(self) -> Store | None:
        """The class database (None: nothing kept)."""
        try:
            return self.options.store()
        except RipDashError as exc:
            log.warning("class database: %s", exc)
            return None

    def start(self, source: LabSource) -> None:
        """Start ``source`` at its first step (or where this student was, if the store knows)."""
        with self._building():
            if self._stopped:
                return
            if self._unlisten is not None:
                self._unlisten()
                self._unlisten = None
            store = None if self.options.shared else self.store
            self.run = LabRun(source, store, self.student)
            if self.student is not None:
                self.run.bind(store, self.student)
            self._build_lab()
            self._show_step()
            self._learn_student()
            listen = self.store
            if listen is not None:
                self._unlisten = poller().listen(listen, source.id, self._on_move)
        self.link.flush()

    def go(self, step: int) -> bool:
        """Make ``step`` (0-based) current: its set applied, locks and tab; False without a lab."""
        with self._building():
            if self.run is None or self._stopped:
                return False
            self.run.go(step)
            self._show_step()
        self.link.flush()
        return True

    def next(self) -> bool:
        """The next step (False at the last, or without a lab)."""
        run = self.run
        return run is not None and run.step + 1 < len(run.lab.steps) and self.go(run.step + 1)

    def back(self) -> bool:
        """The previous step (False at the first, or without a lab)."""
        run = self.run
        return run is not None and run.step > 0 and self.go(run.step - 1)

    def check(self, qid: str, given: str | None = None) -> Feedback | None:
        """Check question ``qid`` of this step with ``given`` (the answer box's value when None)
        and show the feedback; None (and a message) if it cannot be graded."""
        with self._lock:
            run, box = self.run, self.boxes.get(qid)
        if run is None or box is None:
            return None
        text = str(box.value if given is None else given)
        if not text.strip():  # nothing typed or chosen yet: not a try
            self.feedback[qid].content = "type or choose an answer first"
            self.link.flush()
            return None
        try:
            result = run.check(qid, text)
        except RipDashError as exc:
            self.feedback[qid].content = f"✖ cannot check this question: {_plain(str(exc))}"
            self.link.flush()
            return None
        with self._lock:
            if qid in self.feedback:
                self.feedback[qid].content = result.markdown(run.lab.reveal)
            self._show_header()
        self.link.flush()
        return result

    def set_name(self, name: str) -> None:
        """The name the student typed (kept in the store)."""
        run = self.run
        if run is not None:
            run.set_name(name)

    def attach(self, client: Any, timeout: float = 10.0) -> threading.Thread | None:
        """This session's browser tab: once a lab runs, learn the browser's student key
        (localStorage, made if absent) on a thread of its own and resume from the store.
        Returns that thread if it started now (a lab runs), else None (it starts with a lab)."""
        with self._lock:
            self._client, self._timeout = client, timeout
            return self._learn_student() if self.run is not None else None

    def _learn_student(self) -> threading.Thread | None:
        """Start reading the student key (under the lock; once)."""
        client = self._client
        if client is None or self._asked or self.options.shared:
            return None
        self._asked = True

        def run() -> None:
            try:
                key = client.local_storage.get_item(STUDENT_KEY, timeout=self._timeout)
            except TimeoutError:  # a client that never answers: a key for this tab only
                key = None
            except RuntimeError:  # the tab left, or its browser blocks localStorage
                return
            if not key or len(key) > 64:
                key = secrets.token_urlsafe(16)
                try:
                    client.local_storage.set_item(STUDENT_KEY, key)
                except Exception as exc:  # the tab left meanwhile
                    log.debug("student key: %s", exc)
            self.bind(key)

        thread = threading.Thread(target=run, name="rip-dash-lab-student", daemon=True)
        thread.start()
        return thread

    def bind(self, student: str) -> bool:
        """This browser's student key is ``student``: keep progress under it, resume the lab in
        progress where the store says; True if progress was found."""
        with self._building():
            if self._stopped or self.options.shared:
                return False
            self.student = student
            if self.run is None:
                return False
            resumed = self.run.bind(self.store, student)
            if not resumed:  # a new student: the page is right as it is
                return False
            if self.run.name:
                self.name_box.value = self.run.name
            self._show_step()
        self.link.flush()
        return True

    def load_upload(self, name: str, content: bytes) -> bool:
        """Start an uploaded lab file; a clear message (``FILE:LINE: ...``) if it is not one,
        the session unchanged. True if it started."""
        name = safe_name(name)
        try:
            source = parse_upload(name, content)
        except LabError as exc:
            self._refuse(name, exc)
            return False
        self.message.content = f"✔ started **{_plain(name)}**"
        self.start(source)
        return True

    def stop(self) -> None:
        """The tab has gone: stop listening and renewing."""
        with self._lock:
            self._stopped = True
            if self._unlisten is not None:
                self._unlisten()
                self._unlisten = None
        self._upload.close()
        self._checks.shutdown(wait=False)

    # ------------------------------------------------------------------ building
    def _add_upload(self) -> Any:
        upload = self.gui.add_upload_button(
            "Upload a lab (.toml)",
            icon=viser.Icon.UPLOAD,
            mime_type=".toml,text/plain,application/toml",
            hint=f"A lab file (TOML, docs/labs.md), at most {MAX_UPLOAD_BYTES // 1_000_000} MB.",
        )
        upload.on_upload(lambda e: self._on_upload(e))
        return upload

    def _build_lab(self) -> None:
        """The widgets that stay while a lab runs (under the lock)."""
        for handle in self._lab_widgets:
            handle.remove()
        gui = self.gui
        self.header = gui.add_markdown("")
        self.name_box = gui.add_text(
            "your name", self.run.name if self.run else "", visible=not self.options.shared
        )
        self.name_box.on_update(lambda e: e.client is not None and self.set_name(self.name_box.value))
        self.steps = gui.add_button_group("step", ("Back", "Next"))
        self.steps.on_click(lambda e: self.back() if self.steps.value == "Back" else self.next())
        self._lab_widgets = [self.header, self.name_box, self.steps]

    def _show_header(self) -> None:
        run = self.run
        assert run is not None
        score, of = run.score()
        self.header.content = (
            f"**{_plain(run.lab.title)}** · step {run.step + 1} of {len(run.lab.steps)} · "
            f"{score} of {of} right"
        )

    def _show_step(self) -> None:
        """The current step: its widgets, its inputs, its locks and its tab (under the lock)."""
        run = self.run
        assert run is not None
        step = run.current
        for handle in self._step_widgets:
            handle.remove()
        self.boxes, self.feedback = {}, {}
        gui = self.gui
        widgets = [gui.add_markdown(f"### {_plain(step.title)}\n\n{_text(step.text)}")]
        self.recording = None
        if step.identify is not None:  # the rig's recording, for the student's own fit in the Rig tab
            widgets.append(self._recording_button(Path(step.identify["recording"])))
        for j, q in enumerate(step.questions):
            widgets.append(gui.add_markdown(f"**{answer_label(j)}.** {_text(q.ask)}"))
            last = run.questions.get(q.id)
            if q.kind == "choice":
                options = ("", *q.options)
                initial = last.given if last is not None and last.given in options else ""
                box = gui.add_dropdown(answer_label(j), options, initial_value=initial)
            else:
                box = gui.add_text(answer_label(j), last.given if last is not None else "")
            check = gui.add_button(f"Check {answer_label(j)}")
            check.on_click(self._checker(q.id, box))
            shown = run.feedback(q.id)
            line = gui.add_markdown(shown.markdown(run.lab.reveal) if shown is not None else "")
            self.boxes[q.id], self.feedback[q.id] = box, line
            widgets += [box, check, line]
        self._step_widgets = widgets
        self._show_header()
        self._apply(step)

    def _recording_button(self, path: Path) -> Any:
        """A button that downloads a step's recording (a file next to the lab, checked by the lab)."""
        button = self.gui.add_button(
            f"Download {path.name}",
            icon=viser.Icon.DOWNLOAD,
            hint="The rig's recording: upload it in the Rig tab and fit it.",
        )
        self.recording = path
        button.on_click(lambda e: e.client is not None and self.send_recording(e.client))
        return button

    def send_recording(self, client: Any) -> bool:
        """Send this step's recording (:attr:`recording`) to ``client``'s browser; True if sent."""
        path = self.recording
        if path is None:
            return False
        try:
            data = path.read_bytes()
        except OSError as exc:
            self.message.content = f"✖ cannot read {_plain(path.name)}: {_plain(str(exc))}"
            return False
        client.send_file_download(path.name, data, save_immediately=True)
        return True

    def _apply(self, step: Any) -> None:
        """The step's set, its locks (the last step's released) and its tab (under the lock)."""
        assert self.run is not None
        try:
            state = step_state(self.run.lab, self.run.step)
            if not shown_already(
                self.link.panel, self.link.plant(), *state
            ):  # a tab's connect: often the defaults
                self.link.load_state(*state)
        except RipDashError as exc:
            self.message.content = f"✖ this step's inputs: {_plain(str(exc))}"
        lock_inputs(self.link.panel, self.locked, False)
        self.locked = lock_inputs(self.link.panel, step.lock, True)
        # the Lab tab (the last of the left panel) first, then the step's results tab
        path = (LAB_TAB, *(tab_path(step.show, self.link.layout) if step.show else ()))
        self._opened += 1
        self.bridge.content = open_tab_html(path, f"{self._nonce}-{self._opened}")

    # ------------------------------------------------------------------ callbacks
    def _checker(self, qid: str, box: Any) -> Callable[[Any], Any]:
        """A Check button's callback. Async, so viser runs it on its event loop in message order
        and it reads the box as it was at the click (a sync callback waits in viser's thread
        pool, where under load the box already holds the next answer typed: found by
        ``bench_load.py --lab-answers``); the grading runs on this panel's own thread, in order."""

        async def on_click(_event: Any) -> None:
            text = str(box.value)
            try:
                self._checks.submit(self.check, qid, text).add_done_callback(_log_failure)
            except RuntimeError:  # the tab has gone (the thread is shut down)
                pass

        return on_click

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
            self._refuse(name, exc)
            return
        self.message.content = ""
        self.start(source)

    def _on_upload(self, event: Any) -> None:
        target = getattr(event, "target", None)
        file = (target if target is not None else self._upload.button).value
        self._upload.renew_later()  # not at once: the page's upload notice must see 100 % first
        self.load_upload(file.name, file.content)

    def _on_move(self, generation: int, step: int) -> None:
        log.info("lab: class moved to step %d (generation %d)", step + 1, generation)
        self.go(step)

    def _refuse(self, name: str, exc: LabError) -> None:
        lines = [_plain(str(issue)) for issue in exc.issues[:_MAX_ISSUES]]
        more = len(exc.issues) - len(lines)
        if more > 0:
            lines.append(f"(and {more} more)")
        self.message.content = f"✖ could not open **{_plain(name)}**:\n\n" + "\n\n".join(lines)
        self.link.flush()
