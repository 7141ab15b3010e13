"""The class database: each student's progress and answers in a lab, in one SQLite file.

Every process of ``rip-dash serve`` (the one process, or each worker of ``--workers N``)
opens the same file; the teacher's view and ``rip-dash lab results --csv`` read it.
Standard library :mod:`sqlite3` only, in WAL mode (readers never wait for the writer),
with a ``busy_timeout`` so that writers from several processes queue instead of failing,
and every write one statement, so one short transaction (see :meth:`ClassDB._write`).
Every value is passed as an SQL parameter: a student's text is never SQL.

Durability: ``synchronous=NORMAL`` in WAL mode, so a committed answer survives the
server's process being killed or restarted; only a power cut can roll back the last
commits.

The schema (version 1)::

    students(lab, student, name, step, joined, seen)        key (lab, student)
    answers(lab, student, attempt, question, step, given, correct, at)
                                                             key (lab, student, attempt)
    moves(lab, generation, step, at)                         key (lab, generation)

``lab`` is the lab's id, :func:`lab_id`: a shipped lab's name (``"paper"``), or for any
other file its stem and the first 10 hex digits of the SHA-256 of its text
(``"mylab-3f2a9c0d1e"``), so that two different files called ``mylab.toml`` never share
rows, and an edited file starts a new table. ``student`` is an opaque random key chosen
by the browser (kept in its ``localStorage``); the displayed ``name`` is only text, so a
name can never reach another student's row. ``step`` is 0-based.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rip_dash.errors import RipDashError

__all__ = [
    "DEFAULT_CLASS_DB",
    "MAX_ATTEMPT",
    "MAX_KEY",
    "MAX_NAME",
    "MAX_STEP",
    "Answer",
    "ClassDB",
    "ClassDBError",
    "Progress",
    "StudentRow",
    "default_class_db",
    "lab_id",
]

#: Characters of a student name kept (after trimming).
MAX_NAME = 60
#: Longest lab id, student key or question id [characters].
MAX_KEY = 128
#: Longest attempt id [characters].
MAX_ATTEMPT = 128
#: Largest step index stored (a lab has at most rip_dash.lab.model.MAX_STEPS steps).
MAX_STEP = 1000
#: Seconds a writer waits for another process's transaction before giving up.
BUSY_TIMEOUT_S = 30.0

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS students (
    lab TEXT NOT NULL, student TEXT NOT NULL, name TEXT NOT NULL DEFAULT '',
    step INTEGER NOT NULL DEFAULT 0, joined REAL NOT NULL, seen REAL NOT NULL,
    PRIMARY KEY (lab, student));
CREATE TABLE IF NOT EXISTS answers (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    lab TEXT NOT NULL, student TEXT NOT NULL, attempt TEXT NOT NULL, question TEXT NOT NULL,
    step INTEGER NOT NULL, given TEXT NOT NULL, correct INTEGER NOT NULL, at REAL NOT NULL,
    UNIQUE (lab, student, attempt));
CREATE INDEX IF NOT EXISTS answers_by_question ON answers (lab, student, question, id);
CREATE TABLE IF NOT EXISTS moves (
    lab TEXT NOT NULL, generation INTEGER NOT NULL, step INTEGER NOT NULL, at REAL NOT NULL,
    PRIMARY KEY (lab, generation));
"""
_SURROGATE = re.compile("[\ud800-\udfff]")
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")


def default_class_db() -> Path:
    """``$XDG_DATA_HOME/rip-dash/class.sqlite``, or ``~/.local/share/rip-dash/class.sqlite``."""
    base = os.environ.get("XDG_DATA_HOME") or ""
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".local" / "share"
    return root / "rip-dash" / "class.sqlite"


#: The database ``rip-dash serve`` and ``rip-dash lab results`` use without ``--class-db``
#: (read when this module is imported; :func:`default_class_db` reads the environment again).
DEFAULT_CLASS_DB: Path = default_class_db()


class ClassDBError(RipDashError):
    """A class database that cannot be opened or read, or an invalid value given to it."""


@dataclass(frozen=True, slots=True)
class Answer:
    """A question's last answer: the text as typed, whether it was right, and how many tries."""

    given: str
    correct: bool
    tries: int
    step: int  # 0-based step it was answered in
    at: float  # time.time() of the last try [s]


@dataclass(frozen=True, slots=True)
class Progress:
    """Where one student is in a lab (for resuming a reloaded tab)."""

    name: str
    step: int  # 0-based
    answers: dict[str, Answer] = field(default_factory=dict)  # question id -> last answer


@dataclass(frozen=True, slots=True)
class StudentRow:
    """One row of the teacher's table.

    ``score`` counts the questions whose last answer is right.
    """

    student: str  # the opaque key (not shown to the teacher, used to tell rows apart)
    name: str
    step: int  # 0-based
    score: int
    answers: dict[str, Answer]
    joined: float  # [s, time.time()]
    seen: float  # [s, time.time()] of the last join, step or answer


def lab_id(name_or_path: str, text: str | bytes | None = None) -> str:
    """The id a lab's rows are stored under.

    Parameters
    ----------
    name_or_path : str
        A shipped lab's name, or a lab file's path (or an uploaded file's name).
    text : str or bytes, optional
        The file's text; read from the path when omitted and not a shipped name.

    Returns
    -------
    str
        The shipped name, or ``STEM-HASH`` with the first 10 hex digits of the text's SHA-256.
    """
    from rip_dash.lab.model import shipped_labs

    if text is None and name_or_path in shipped_labs():
        return name_or_path
    if text is None:
        try:
            text = Path(name_or_path).read_bytes()
        except (OSError, ValueError) as exc:
            raise ClassDBError(f"cannot read the lab {name_or_path!r}: {exc}") from None
    raw = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(str(name_or_path)).stem)[:60] or "lab"
    return f"{stem}-{hashlib.sha256(raw).hexdigest()[:10]}"


def _key(value: object, what: str, limit: int = MAX_KEY) -> str:
    if not isinstance(value, str) or not value or len(value) > limit:
        raise ClassDBError(
            f"{what} must be a non-empty string of at most {limit} characters, got {value!r:.80}"
        )
    return _storable(value)


def _step(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_STEP:
        raise ClassDBError(f"step must be an integer in [0, {MAX_STEP}], got {value!r:.80}")
    return int(value)


def _storable(text: str) -> str:
    """``text``, or with lone surrogates (which UTF-8 cannot hold) replaced by U+FFFD."""
    return _SURROGATE.sub("\ufffd", text)


def clean_name(name: object) -> str:
    """A display name: control characters as spaces, trimmed, at most :data:`MAX_NAME` characters."""
    if not isinstance(name, str):
        raise ClassDBError(f"the name must be a string, got {type(name).__name__}")
    return _storable(_CONTROL.sub(" ", name[: 4 * MAX_NAME]).strip()[:MAX_NAME].strip())


def _given(given: object) -> str:
    from rip_dash.lab.grade import MAX_ANSWER

    if isinstance(given, bool) or given is None:
        raise ClassDBError(f"an answer must be text, got {given!r}")
    if isinstance(given, float) and not math.isfinite(given):
        given = repr(given)
    if isinstance(given, int | float):
        given = repr(given)
    if not isinstance(given, str):
        raise ClassDBError(f"an answer must be text, got {type(given).__name__}")
    return _storable(given[:MAX_ANSWER])


class ClassDB:
    """The class database in the SQLite file ``path`` (created, with its folder, if missing).

    Safe to share between threads (one connection per thread) and between processes
    (SQLite's locking, WAL mode, :data:`BUSY_TIMEOUT_S`). A forked child opens its own
    connections.

    Raises
    ------
    ClassDBError
        If the file cannot be created or opened, or is not a class database.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        try:
            self.path = Path(os.fspath(path)).expanduser()
        except TypeError:
            raise ClassDBError(f"the class database must be a path, got {path!r:.80}") from None
        self._local = threading.local()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ClassDBError(
                f"cannot create the folder of {str(self.path)!r}: {exc.strerror or exc}"
            ) from None
        self._create_schema()

    def _create_schema(self) -> None:
        for tries in range(50):  # several processes creating the same new file at once
            try:
                conn = self._conn()
                conn.execute("BEGIN IMMEDIATE")
                try:
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            conn.execute(statement)
                    conn.execute(
                        "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema', ?)", (str(SCHEMA_VERSION),)
                    )
                    version = conn.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0]
                    conn.execute("COMMIT")
                except BaseException:
                    conn.execute("ROLLBACK")
                    raise
                break
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or tries == 49:
                    raise ClassDBError(f"cannot open the class database {str(self.path)!r}: {exc}") from None
                self.close()
                time.sleep(0.1)
            except sqlite3.DatabaseError as exc:
                raise ClassDBError(f"{str(self.path)!r} is not a class database: {exc}") from None
        if version != str(SCHEMA_VERSION):
            raise ClassDBError(f"{str(self.path)!r} has schema version {version}, this rip-dash reads 1")

    # -- connections --------------------------------------------------------------------
    def _conn(self) -> sqlite3.Connection:
        local = self._local
        conn = getattr(local, "conn", None)
        if conn is None or local.pid != os.getpid():
            conn, mode = self._open()
            if str(mode).lower() != "wal":
                raise ClassDBError(f"{str(self.path)!r}: SQLite refused WAL mode ({mode})")
            local.conn, local.pid = conn, os.getpid()
        return conn

    def _open(self) -> tuple[sqlite3.Connection, str]:
        """A new connection in WAL mode (switching a new file to WAL can meet another opener)."""
        for tries in range(100):
            conn = None
            try:
                conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
                conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
                mode = str(conn.execute("PRAGMA journal_mode = WAL").fetchone()[0])
                conn.execute("PRAGMA synchronous = NORMAL")
                return conn, mode
            except sqlite3.OperationalError as exc:
                if conn is not None:
                    conn.close()
                if "locked" not in str(exc) or tries == 99:
                    raise ClassDBError(f"cannot open the class database {str(self.path)!r}: {exc}") from None
                time.sleep(0.05)
            except sqlite3.Error as exc:
                if conn is not None:
                    conn.close()
                raise ClassDBError(f"cannot open the class database {str(self.path)!r}: {exc}") from None
        raise AssertionError("unreachable")

    def _write(self, sql: str, params: tuple[object, ...]) -> tuple[list[tuple[object, ...]], int]:
        """One statement in its own transaction: its rows (``RETURNING``) and its row count.

        One statement, not ``BEGIN`` ... ``COMMIT``: SQLite takes and releases the write lock
        inside the one ``sqlite3_step`` call, during which :mod:`sqlite3` lets go of the GIL. A
        transaction of several statements holds the lock between them while its thread waits
        for the GIL, which with 60 busy sessions in a process took longer than the other
        writers' busy timeout (``bench_load.py --lab-answers --clients 60``: "database is locked").
        """
        try:
            cur = self._conn().execute(sql, params)
            return cur.fetchall(), cur.rowcount
        except sqlite3.Error as exc:
            raise ClassDBError(f"cannot write the class database {str(self.path)!r}: {exc}") from None

    def close(self) -> None:
        """Close this thread's connection (others close when their thread ends)."""
        conn = getattr(self._local, "conn", None)
        if conn is not None and self._local.pid == os.getpid():
            conn.close()
        self._local.conn = None

    def _read(self, sql: str, params: tuple[object, ...]) -> list[tuple[object, ...]]:
        try:
            return self._conn().execute(sql, params).fetchall()
        except sqlite3.Error as exc:
            raise ClassDBError(f"cannot read the class database {str(self.path)!r}: {exc}") from None

    # -- writes -------------------------------------------------------------------------
    def join(self, lab: str, student: str, name: str) -> None:
        """Add ``student`` to ``lab``, or update the name of that student's own row.

        Parameters
        ----------
        lab : str
            The lab's id (:func:`lab_id`).
        student : str
            The browser's opaque random key: the row's key.
        name : str
            Display text: control characters become spaces, then trimmed and cut to
            :data:`MAX_NAME` characters.
        """
        lab, student, name = _key(lab, "lab"), _key(student, "student"), clean_name(name)
        now = time.time()
        self._write(
            "INSERT INTO students (lab, student, name, step, joined, seen) VALUES (?, ?, ?, 0, ?, ?)"
            " ON CONFLICT (lab, student) DO UPDATE SET name = excluded.name, seen = excluded.seen",
            (lab, student, name, now, now),
        )

    def set_step(self, lab: str, student: str, step: int) -> None:
        """Record ``student``'s current (0-based) step (a student not joined yet gets a row)."""
        lab, student, step = _key(lab, "lab"), _key(student, "student"), _step(step)
        now = time.time()
        self._write(
            "INSERT INTO students (lab, student, name, step, joined, seen) VALUES (?, ?, '', ?, ?, ?)"
            " ON CONFLICT (lab, student) DO UPDATE SET step = excluded.step, seen = excluded.seen",
            (lab, student, step, now, now),
        )

    def answer(
        self, lab: str, student: str, question: str, step: int, given: str, correct: bool, attempt: str
    ) -> bool:
        """Store one try at a question.

        Parameters
        ----------
        lab, student : str
            As in :meth:`join` (a student not joined yet gets a row with no name).
        question : str
            The question's id.
        step : int
            The 0-based step the question is in.
        given : str
            The answer exactly as typed (cut to ``rip_dash.lab.grade.MAX_ANSWER`` characters).
        correct : bool
            The grade.
        attempt : str
            A unique id chosen by the client for this try.

        Returns
        -------
        bool
            True if stored, False if this student's ``attempt`` was stored before.
        """
        lab, student = _key(lab, "lab"), _key(student, "student")
        question, step, given = _key(question, "question"), _step(step), _given(given)
        attempt = _key(attempt, "attempt", MAX_ATTEMPT)
        if not isinstance(correct, bool):
            raise ClassDBError(f"correct must be a bool, got {correct!r:.80}")
        now = time.time()
        # the student's row first: an answer is never stored without one (each is its own write)
        self._write(
            "INSERT INTO students (lab, student, name, step, joined, seen) VALUES (?, ?, '', ?, ?, ?)"
            " ON CONFLICT (lab, student) DO UPDATE SET seen = excluded.seen",
            (lab, student, step, now, now),
        )
        _, count = self._write(
            "INSERT OR IGNORE INTO answers (lab, student, attempt, question, step, given, correct, at)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (lab, student, attempt, question, step, given, int(correct), now),
        )
        return count == 1

    def move_everyone(self, lab: str, step: int) -> int:
        """Ask every session of ``lab`` to go to the 0-based ``step``; returns the move's generation.

        Generations count up from 1 per lab; the dashboard sessions poll :meth:`class_move`
        and apply a generation they have not applied yet.
        """
        lab, step = _key(lab, "lab"), _step(step)
        rows, _ = self._write(
            "INSERT INTO moves (lab, generation, step, at)"
            " SELECT ?, COALESCE(MAX(generation), 0) + 1, ?, ? FROM moves WHERE lab = ? RETURNING generation",
            (lab, step, time.time(), lab),
        )
        return int(rows[0][0])  # type: ignore[call-overload]

    # -- reads --------------------------------------------------------------------------
    def class_move(self, lab: str) -> tuple[int, int] | None:
        """``(generation, step)`` of ``lab``'s last :meth:`move_everyone`, or None."""
        rows = self._read(
            "SELECT generation, step FROM moves WHERE lab = ? ORDER BY generation DESC LIMIT 1",
            (_key(lab, "lab"),),
        )
        return (int(rows[0][0]), int(rows[0][1])) if rows else None

    def progress(self, lab: str, student: str) -> Progress | None:
        """``student``'s name, step and last answer to each question, or None if never seen."""
        lab, student = _key(lab, "lab"), _key(student, "student")
        rows = self._read("SELECT name, step FROM students WHERE lab = ? AND student = ?", (lab, student))
        if not rows:
            return None
        answers = self._answers(lab, student).get(student, {})
        return Progress(str(rows[0][0]), int(rows[0][1]), answers)

    def table(self, lab: str) -> list[StudentRow]:
        """One row per student of ``lab``, in the order they joined."""
        lab = _key(lab, "lab")
        students = self._read(
            "SELECT student, name, step, joined, seen FROM students WHERE lab = ? ORDER BY joined, rowid",
            (lab,),
        )
        answers = self._answers(lab, None)
        out: list[StudentRow] = []
        for student, name, step, joined, seen in students:
            mine = answers.get(str(student), {})
            score = sum(a.correct for a in mine.values())
            out.append(
                StudentRow(str(student), str(name), int(step), score, mine, float(joined), float(seen))
            )
        return out

    def labs(self) -> list[str]:
        """The ids of the labs that have students, in the order first seen."""
        rows = self._read("SELECT lab FROM students GROUP BY lab ORDER BY MIN(joined)", ())
        return [str(r[0]) for r in rows]

    def count_answers(self, lab: str) -> int:
        """How many tries are stored for ``lab`` (every student, every question)."""
        return int(self._read("SELECT COUNT(*) FROM answers WHERE lab = ?", (_key(lab, "lab"),))[0][0])

    def attempts(self, lab: str, student: str) -> list[tuple[str, str, str, bool]]:
        """Every stored try of ``student``, oldest first: ``(attempt, question, given, correct)``."""
        rows = self._read(
            "SELECT attempt, question, given, correct FROM answers WHERE lab = ? AND student = ? ORDER BY id",
            (_key(lab, "lab"), _key(student, "student")),
        )
        return [(str(a), str(q), str(g), bool(c)) for a, q, g, c in rows]

    def _answers(self, lab: str, student: str | None) -> dict[str, dict[str, Answer]]:
        """student -> question -> last answer (with the count of tries)."""
        where = "lab = ?" + ("" if student is None else " AND student = ?")
        params: tuple[object, ...] = (lab,) if student is None else (lab, student)
        rows = self._read(
            "SELECT a.student, a.question, a.given, a.correct, a.step, a.at, t.tries FROM answers a JOIN"
            f" (SELECT student, question, MAX(id) AS last, COUNT(*) AS tries FROM answers WHERE {where}"
            "  GROUP BY student, question) t ON a.id = t.last ORDER BY a.student, a.id",
            params,
        )
        out: dict[str, dict[str, Answer]] = {}
        for who, question, given, correct, step, at, tries in rows:
            out.setdefault(str(who), {})[str(question)] = Answer(
                str(given), bool(correct), int(tries), int(step), float(at)
            )
        return out
