"""Where a session keeps a student's lab progress, and the one thread that hears the teacher's moves.

The store is :class:`rip_dash.lab.classdb.ClassDB` (SQLite, shared by every worker process of
``rip-dash serve``). :class:`MemoryStore` has the same methods and keeps everything in this
process only; it stands in when the class database module is not installed (and in tests).
:func:`open_store` picks one.

:class:`MovePoller` is one daemon thread per process: every :data:`POLL_EVERY` seconds it
asks the store for the last "move everyone to step k" (:meth:`ClassDB.class_move`) of each
lab that has a session listening, once per lab whatever the number of sessions, and calls
the listeners of a lab whose generation changed.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

__all__ = ["POLL_EVERY", "MemoryStore", "MovePoller", "Store", "lab_key", "open_store", "poller"]

log = logging.getLogger("rip_dash.ui")

POLL_EVERY = 1.0
"""Period of the class-move poll [s] (one query per lab with listeners, per process)."""


class Store(Protocol):
    """The part of :class:`rip_dash.lab.classdb.ClassDB` a session uses."""

    def join(self, lab: str, student: str, name: str) -> None: ...
    def set_step(self, lab: str, student: str, step: int) -> None: ...
    def answer(
        self, lab: str, student: str, question: str, step: int, given: str, correct: bool, attempt: str
    ) -> bool: ...
    def progress(self, lab: str, student: str) -> Any: ...
    def move_everyone(self, lab: str, step: int) -> int: ...
    def class_move(self, lab: str) -> tuple[int, int] | None: ...


@dataclass(frozen=True, slots=True)
class MemoryAnswer:
    """A question's last answer (as :class:`rip_dash.lab.classdb.Answer`)."""

    given: str
    correct: bool
    tries: int
    step: int
    at: float


@dataclass(frozen=True, slots=True)
class MemoryProgress:
    """Where a student is (as :class:`rip_dash.lab.classdb.Progress`)."""

    name: str
    step: int
    answers: dict[str, MemoryAnswer] = field(default_factory=dict)


class MemoryStore:
    """:class:`~rip_dash.lab.classdb.ClassDB`'s session methods, in this process's memory only."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._students: dict[tuple[str, str], list[Any]] = {}  # (lab, student) -> [name, step]
        self._answers: dict[tuple[str, str], dict[str, MemoryAnswer]] = {}
        self._attempts: set[tuple[str, str, str]] = set()
        self._moves: dict[str, tuple[int, int]] = {}

    def join(self, lab: str, student: str, name: str) -> None:
        """Add the student, or rename the student's own row."""
        with self._lock:
            self._students.setdefault((lab, student), ["", 0])[0] = " ".join(str(name).split())[:60]

    def set_step(self, lab: str, student: str, step: int) -> None:
        """The student's current (0-based) step."""
        with self._lock:
            self._students.setdefault((lab, student), ["", 0])[1] = int(step)

    def answer(
        self, lab: str, student: str, question: str, step: int, given: str, correct: bool, attempt: str
    ) -> bool:
        """Store one try; False if ``attempt`` was stored before."""
        with self._lock:
            if (lab, student, attempt) in self._attempts:
                return False
            self._attempts.add((lab, student, attempt))
            self._students.setdefault((lab, student), ["", 0])
            mine = self._answers.setdefault((lab, student), {})
            tries = mine[question].tries + 1 if question in mine else 1
            mine[question] = MemoryAnswer(str(given), bool(correct), tries, int(step), time.time())
            return True

    def progress(self, lab: str, student: str) -> MemoryProgress | None:
        """The student's name, step and last answers, or None if never seen."""
        with self._lock:
            row = self._students.get((lab, student))
            if row is None:
                return None
            return MemoryProgress(row[0], row[1], dict(self._answers.get((lab, student), {})))

    def move_everyone(self, lab: str, step: int) -> int:
        """Record a move of the class to ``step``; its new generation."""
        with self._lock:
            generation = self._moves.get(lab, (0, 0))[0] + 1
            self._moves[lab] = (generation, int(step))
            return generation

    def class_move(self, lab: str) -> tuple[int, int] | None:
        """(generation, step) of the last move, or None."""
        with self._lock:
            return self._moves.get(lab)


def open_store(path: str | os.PathLike[str] | None) -> Store:
    """The class database at ``path`` (its default when None), or a :class:`MemoryStore`
    when :mod:`rip_dash.lab.classdb` is not installed.

    Raises
    ------
    RipDashError
        If the database cannot be opened (``ClassDBError``).
    """
    try:
        from rip_dash.lab import classdb
    except ImportError:
        log.warning("rip_dash.lab.classdb is not installed: lab progress is kept in memory only")
        return MemoryStore()
    return classdb.ClassDB(classdb.DEFAULT_CLASS_DB if path is None else path)


def lab_key(name_or_path: str, text: str) -> str:
    """The id a lab's rows are stored under: :func:`rip_dash.lab.classdb.lab_id` (a shipped
    lab's name, else the file's stem and 10 hex digits of its text's SHA-256)."""
    try:
        from rip_dash.lab.classdb import lab_id
    except ImportError:
        from rip_dash.lab.model import shipped_labs

        if name_or_path in shipped_labs():
            return name_or_path
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(str(name_or_path)).stem)[:60] or "lab"
        return f"{stem}-{hashlib.sha256(text.encode('utf-8', 'surrogatepass')).hexdigest()[:10]}"
    from rip_dash.lab.model import shipped_labs

    return lab_id(name_or_path, None if name_or_path in shipped_labs() else text)


class MovePoller:
    """One thread that polls each listened lab's class move and calls its listeners on a change.

    Parameters
    ----------
    every : float
        Poll period [s].
    """

    def __init__(self, every: float = POLL_EVERY) -> None:
        self.every = every
        self._lock = threading.Lock()
        self._listeners: dict[tuple[int, str], dict[int, Callable[[int, int], None]]] = {}
        self._stores: dict[tuple[int, str], tuple[Store, str]] = {}
        self._seen: dict[tuple[int, str], int | None] = {}
        self._thread: threading.Thread | None = None
        self._next = 0
        self.polls = 0  #: queries made (one per listened lab per period)

    def listen(self, store: Store, lab: str, callback: Callable[[int, int], None]) -> Callable[[], None]:
        """Call ``callback(generation, step)`` on each new move of ``lab`` after now; returns the
        function that stops listening. The move in place now is not a change."""
        key = (id(store), lab)
        try:
            current = store.class_move(lab)
        except Exception as exc:  # a database that cannot be read now: every move is new
            log.warning("class move of %s: %s", lab, exc)
            current = None
        with self._lock:
            self._next += 1
            token = self._next
            if key not in self._listeners:
                self._seen[key] = None if current is None else current[0]
                self._stores[key] = (store, lab)
            self._listeners.setdefault(key, {})[token] = callback
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="rip-dash-class-move", daemon=True)
                self._thread.start()

        def stop() -> None:
            with self._lock:
                listeners = self._listeners.get(key, {})
                listeners.pop(token, None)
                if not listeners:
                    self._listeners.pop(key, None)
                    self._stores.pop(key, None)
                    self._seen.pop(key, None)

        return stop

    def poll(self) -> int:
        """Poll every listened lab once (what the thread does each period); the number of moves seen."""
        with self._lock:
            labs = list(self._stores.items())
        moved = 0
        for key, (store, lab) in labs:
            try:
                move = store.class_move(lab)
            except Exception as exc:
                log.warning("class move of %s: %s", lab, exc)
                continue
            self.polls += 1
            with self._lock:
                if move is None or key not in self._seen or self._seen[key] == move[0]:
                    continue
                self._seen[key] = move[0]
                callbacks = list(self._listeners.get(key, {}).values())
            moved += 1
            for callback in callbacks:
                try:
                    callback(*move)
                except Exception:
                    log.exception("class move listener failed")
        return moved

    def _run(self) -> None:
        while True:
            time.sleep(self.every)
            self.poll()


_POLLER = MovePoller()


def poller() -> MovePoller:
    """This process's one :class:`MovePoller`."""
    return _POLLER
