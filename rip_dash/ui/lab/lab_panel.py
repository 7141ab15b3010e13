"""The Lab tab of the dashboard: choose or upload a lab, walk its steps, answer its questions.

:class:`LabPanel` lives in the left panel's "Lab" tab and runs one session's lab. Its parts:
the chooser (:mod:`rip_dash.ui.lab.chooser`: shipped labs and uploads), the step's widgets
(:mod:`rip_dash.ui.lab.step_view`), the student key (:mod:`rip_dash.ui.lab.student_key`); the
panel itself applies steps, checks answers and keeps progress.

Each step applies its ``set`` through the session's ``load_state`` (the path a loaded JSON
export takes), disables its ``lock``ed inputs (enabled again on the next step) and opens its
``show`` tab (:mod:`rip_dash.ui.lab.inputs`). Grading and the reveal rule are
:class:`~rip_dash.ui.lab.run.LabRun`'s.

Progress: a private session learns its browser's random student key from localStorage
(:meth:`LabPanel.attach`, :class:`~rip_dash.ui.lab.student_key.StudentKey`)
and keeps its name, step and answers in the class database
(:class:`rip_dash.lab.classdb.ClassDB`: ``join``, ``set_step``, ``answer``; ``progress`` to
resume a reloaded tab). A shared session (``--shared``) stores nothing: every viewer sees
it, so Next moves them all. Either listens for the teacher's "move everyone"
(:class:`~rip_dash.ui.lab.store.MovePoller`, one thread per process).
"""

from __future__ import annotations

import logging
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
from rip_dash.ui.lab.chooser import NONE_CHOSEN, LabChooser
from rip_dash.ui.lab.inputs import lock_inputs, open_tab_html, shown_already, step_state, tab_path
from rip_dash.ui.lab.run import Feedback, LabRun, LabSource
from rip_dash.ui.lab.step_view import StepActions, StepView
from rip_dash.ui.lab.store import Store, poller
from rip_dash.ui.lab.student_key import STUDENT_KEY, StudentKey
from rip_dash.ui.lab.text import answer_label, plain
from rip_dash.ui.web.tabs import TabSpec

__all__ = ["LAB_TAB", "NONE_CHOSEN", "STUDENT_KEY", "LabLink", "LabOptions", "LabPanel", "answer_label"]

log = logging.getLogger("rip_dash.ui")

LAB_TAB = "Lab"
"""The label of the left panel's tab holding the Lab panel (:func:`rip_dash.ui.page.build_page`)."""


def _log_failure(future: Future[Any]) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.error("lab: checking an answer failed", exc_info=future.exception())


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
    """One session's lab: its chooser, its step's widgets, its run (build it inside the tab).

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
        self._unlisten: Callable[[], None] | None = None
        self._nonce = uuid.uuid4().hex[:8]
        self._opened = 0
        self._stopped = False
        self._client: Any = None  # the browser tab (attach), for its localStorage
        self._timeout = 10.0
        self._key = StudentKey(self.bind)
        self._depth = 0  # nested _building() calls of the thread holding the lock
        self._checks = ThreadPoolExecutor(1, thread_name_prefix="rip-dash-lab-check")  # in click order
        self.bridge = gui.add_html("")  # the script that opens the step's tab (inputs.open_tab_html)
        actions = StepActions(self.set_name, self.back, self.next, self._checker, self.send_recording)
        self.view = StepView(gui, actions, shared=self.options.shared)
        with self._building():
            self.chooser_panel = LabChooser(gui, self.start, link.flush)
        if self.options.start is not None:
            self.start(self.options.start)

    # the widgets tests and the load bench read
    @property
    def chooser(self) -> Any:
        """The shipped labs' dropdown."""
        return self.chooser_panel.chooser

    @property
    def message(self) -> Any:
        """The chooser's message line (a bad file's problems, a step's bad inputs)."""
        return self.chooser_panel.message

    @property
    def boxes(self) -> dict[str, Any]:
        """Question id -> its answer box (this step's)."""
        return self.view.boxes

    @property
    def feedback(self) -> dict[str, Any]:
        """Question id -> its feedback line (this step's)."""
        return self.view.feedback

    @property
    def header(self) -> Any:
        """The lab's header line (title, step, score)."""
        return self.view.header

    @property
    def name_box(self) -> Any:
        """The student's name box."""
        return self.view.name_box

    @property
    def steps(self) -> Any:
        """The Back/Next buttons."""
        return self.view.steps

    @property
    def recording(self) -> Path | None:
        """The current step's recording (an identify step), downloadable."""
        return self.view.recording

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
            self.view.build_lab(self.run)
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
            self.feedback[qid].content = f"✖ cannot check this question: {plain(str(exc))}"
            self.link.flush()
            return None
        with self._lock:
            if qid in self.feedback:
                self.feedback[qid].content = result.markdown(run.lab.reveal)
            self.view.show_header(run)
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
        if self._client is None or self._key.asked or self.options.shared:
            return None
        return self._key.read(self._client, self._timeout)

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
        return self.chooser_panel.load_upload(name, content)

    def send_recording(self, client: Any) -> bool:
        """Send this step's recording (:attr:`recording`) to ``client``'s browser; True if sent."""
        path = self.recording
        if path is None:
            return False
        try:
            data = path.read_bytes()
        except OSError as exc:
            self.message.content = f"✖ cannot read {plain(path.name)}: {plain(str(exc))}"
            return False
        client.send_file_download(path.name, data, save_immediately=True)
        return True

    def stop(self) -> None:
        """The tab has gone: stop listening and renewing."""
        with self._lock:
            self._stopped = True
            if self._unlisten is not None:
                self._unlisten()
                self._unlisten = None
        self.chooser_panel.close()
        self._checks.shutdown(wait=False)

    # ------------------------------------------------------------------ the step
    def _show_step(self) -> None:
        """The current step: its widgets, then its inputs, locks and tab (under the lock)."""
        assert self.run is not None
        self.view.show_step(self.run)
        self._apply(self.run.current)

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
            self.message.content = f"✖ this step's inputs: {plain(str(exc))}"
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

    def _on_move(self, generation: int, step: int) -> None:
        """The teacher moved the class to ``step``: go there, unless this tab is there already
        (going again would set the step's inputs anew over what the student has tried)."""
        run = self.run
        if run is not None and run.step == step:
            return
        log.info("lab: class moved to step %d (generation %d)", step + 1, generation)
        self.go(step)
