"""One session's walk through a lab, without widgets: the step, the tries, the grades, the store.

:class:`LabSource` is a checked lab with its text and id; :func:`load_source` reads one
(``--lab FILE|NAME``, the page's list of shipped labs) and :func:`parse_upload` checks an
uploaded file. :class:`LabRun` is where a student is: the step, each question's last
answer, grade and tries, and what the page shows for it (:class:`Feedback`). Grading is
:func:`rip_dash.lab.grade.grade` on :func:`rip_dash.lab.grade.expected_answers`, exactly
what ``rip-dash lab grade`` runs; the expected answers of a lab are computed once per
process (:func:`expected_for`) and shared by its sessions.
"""

from __future__ import annotations

import logging
import math
import threading
import uuid
from collections.abc import Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.lab.grade import MAX_ANSWER, expected_answers, grade
from rip_dash.lab.model import MAX_BYTES, Issue, Lab, LabError, Question, find_lab, load_lab, parse_lab
from rip_dash.ui.lab.store import Store, lab_key

__all__ = [
    "MAX_UPLOAD_BYTES",
    "Feedback",
    "LabRun",
    "LabSource",
    "QuestionState",
    "expected_for",
    "format_expected",
    "load_source",
    "parse_upload",
]

log = logging.getLogger("rip_dash.ui")

MAX_UPLOAD_BYTES = MAX_BYTES
"""Largest lab file the page accepts [bytes] (a lab's own limit, 1 MB): refused before decoding."""
EXPECTED_WAIT = 60.0  # a Check waits at most this long [s] for the lab's expected answers


@dataclass(frozen=True)
class LabSource:
    """A checked lab: ``name`` as the page shows it, ``id`` its rows' key in the store."""

    name: str
    id: str
    lab: Lab


def load_source(name_or_path: str) -> LabSource:
    """A shipped lab's name or a lab file's path, read and checked.

    Raises
    ------
    LabError
        ``FILE:LINE: what is wrong`` for each problem (:func:`rip_dash.lab.model.load_lab`).
    """
    lab = load_lab(name_or_path)
    text = find_lab(name_or_path).read_text(encoding="utf-8")
    return LabSource(str(name_or_path), lab_key(str(name_or_path), text), lab)


def parse_upload(name: str, content: bytes) -> LabSource:
    """An uploaded lab file (its bytes), checked: over :data:`MAX_UPLOAD_BYTES` refused unread.

    Raises
    ------
    LabError
        Too large, not UTF-8, or any problem :func:`rip_dash.lab.model.parse_lab` finds.
    """
    if len(content) > MAX_UPLOAD_BYTES:
        size = len(content) / (1024 * 1024)
        raise LabError([Issue(name, 1, f"the file is {size:.1f} MB, larger than a lab's {MAX_BYTES} bytes")])
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError:
        raise LabError([Issue(name, 1, "not a UTF-8 text file")]) from None
    lab = parse_lab(text, name)
    return LabSource(name, lab_key(name, text), lab)


_EXPECTED: dict[str, Future[dict[str, Any]]] = {}
_EXPECTED_LOCK = threading.Lock()


def expected_for(source: LabSource) -> Future[dict[str, Any]]:
    """The lab's expected answers (:func:`rip_dash.lab.grade.expected_answers`), computed once per
    process on a thread of its own; the future's exception is the :class:`LabError` if any."""
    with _EXPECTED_LOCK:
        future = _EXPECTED.get(source.id)
        if future is not None:
            return future
        future = Future()
        _EXPECTED[source.id] = future

    def run() -> None:
        try:
            future.set_result(expected_answers(source.lab))
        except BaseException as exc:  # LabError, or a bug: every Check says so
            if not isinstance(exc, RipDashError):
                log.exception("expected answers of %s", source.name)
            future.set_exception(exc)

    threading.Thread(target=run, name="rip-dash-lab-expected", daemon=True).start()
    return future


def format_expected(value: Any) -> str:
    """An expected answer as the page shows it (a number to 6 significant digits)."""
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return str(value)


@dataclass(frozen=True, slots=True)
class QuestionState:
    """A question's last answer: what was given, whether it was right, how many tries."""

    given: str
    correct: bool
    tries: int


@dataclass(frozen=True, slots=True)
class Feedback:
    """What the page shows under a question after a Check."""

    correct: bool
    tries: int
    expected: str | None  # revealed (the lab's ``reveal`` rule), else None

    def markdown(self, reveal: int) -> str:
        """The feedback line."""
        if self.correct:
            return "✔ correct"
        if self.expected is not None:
            return f"✖ not right; the expected answer is **{self.expected}**"
        left = f" ({self.tries} of {reveal} tries before the answer is shown)" if reveal else ""
        return f"✖ not right, try again{left}"


class LabRun:
    """Where one session is in a lab; the store (if any) keeps it for a reloaded tab.

    Parameters
    ----------
    source : LabSource
        The lab.
    store : Store, optional
        The class database; None keeps nothing (a shared session).
    student : str, optional
        The browser's random key; set later with :meth:`bind` once the browser answered.
    """

    def __init__(self, source: LabSource, store: Store | None = None, student: str | None = None) -> None:
        self.source, self.lab = source, source.lab
        self.store, self.student = store, student
        self.step = 0
        self.name = ""
        self.questions: dict[str, QuestionState] = {}
        self._lock = threading.Lock()
        self.expected = expected_for(source)

    # ------------------------------------------------------------------ the store
    def bind(self, store: Store | None, student: str) -> bool:
        """Keep progress in ``store`` under ``student``; resume from it. True if progress was found."""
        self.store, self.student = store, student
        progress = self._call("progress", self.source.id, student)
        if progress is None:  # a new student: a row (no name yet) the teacher sees at once
            self._call("set_step", self.source.id, student, self.step)
            return False
        with self._lock:
            self.step = min(max(int(progress.step), 0), len(self.lab.steps) - 1)
            self.name = str(progress.name)
            self.questions = {
                qid: QuestionState(str(a.given), bool(a.correct), int(a.tries))
                for qid, a in progress.answers.items()
                if qid in self.lab.questions
            }
        return True

    def _call(self, method: str, *args: Any) -> Any:
        if self.store is None or self.student is None:
            return None
        try:
            return getattr(self.store, method)(*args)
        except RipDashError as exc:  # a database that cannot be written: the page goes on
            log.warning("class database: %s: %s", method, exc)
            return None

    def set_name(self, name: str) -> None:
        """The name the student typed (the store trims and limits it)."""
        self.name = " ".join(str(name).split())[:60]
        self._call("join", self.source.id, self.student, str(name))

    # ------------------------------------------------------------------ steps
    @property
    def current(self) -> Any:
        """The current :class:`~rip_dash.lab.model.Step`."""
        return self.lab.steps[self.step]

    def go(self, step: int) -> bool:
        """Make ``step`` (0-based, clipped to the lab) current; True if it changed."""
        step = min(max(int(step), 0), len(self.lab.steps) - 1)
        with self._lock:
            changed, self.step = step != self.step, step
        self._call("set_step", self.source.id, self.student, step)
        return changed

    def step_questions(self) -> tuple[Question, ...]:
        """The current step's questions."""
        return self.current.questions

    # ------------------------------------------------------------------ answers
    def check(self, qid: str, given: Any, attempt: str | None = None) -> Feedback:
        """Grade ``given`` for question ``qid`` (one more try), store it, and say what to show.

        Raises
        ------
        RipDashError
            An unknown question, or a lab whose expected answers cannot be computed.
        """
        if qid not in self.lab.questions:
            raise RipDashError(f"no question {qid[:40]!r} in this lab")
        k = self.lab.questions[qid][0]
        text = str(given)[:MAX_ANSWER]
        expected = self.expected.result(timeout=EXPECTED_WAIT)
        row = grade(self.lab, {qid: text}, expected).rows
        correct = next(r.correct for r in row if r.id == qid)
        with self._lock:
            tries = self.questions[qid].tries + 1 if qid in self.questions else 1
            self.questions[qid] = QuestionState(text, correct, tries)
        self._call("answer", self.source.id, self.student, qid, k, text, correct, attempt or uuid.uuid4().hex)
        return self.feedback(qid)

    def feedback(self, qid: str) -> Feedback | None:
        """The feedback of question ``qid``'s last try, or None before any."""
        state = self.questions.get(qid)
        if state is None:
            return None
        reveal = self.lab.reveal
        shown = None
        if not state.correct and reveal and state.tries >= reveal and self.expected.done():
            try:
                shown = format_expected(self.expected.result()[qid])
            except RipDashError:
                shown = None
        return Feedback(state.correct, state.tries, shown)

    def score(self) -> tuple[int, int]:
        """Questions whose last answer is right, and the lab's questions."""
        return sum(s.correct for s in self.questions.values()), len(self.lab.questions)

    def answers(self) -> Mapping[str, str]:
        """Each answered question's last given text."""
        return {qid: s.given for qid, s in self.questions.items()}
