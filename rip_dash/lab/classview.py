"""The class table, as the teacher's view shows it and ``rip-dash lab results --csv`` prints it.

:func:`class_table` reads a lab's rows from a :class:`~rip_dash.lab.classdb.ClassDB` and
orders the questions as the lab file does (or, for a lab not at hand, in the order they were
first answered); :func:`table_csv` and :func:`table_json` write it. The teacher's HTTP view
and the command line call exactly these, so the CSV download and ``lab results --csv`` are
the same bytes for the same database.

The CSV: a header ``name,step,score,of`` then, for each question id ``Q``, ``Q`` (the last
answer as typed) and ``Q correct`` (``yes``, ``no``, or empty when not answered); ``step`` is
1-based. A cell that a spreadsheet would read as a formula (starting with ``=``, ``+``,
``-``, ``@``, a tab or a carriage return, and not a number) gets a leading ``'``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any

from rip_dash.lab.classdb import ClassDB, ClassDBError, StudentRow
from rip_dash.lab.model import Lab, LabError, load_lab, shipped_labs

__all__ = ["JSON_ANSWER", "ClassTable", "class_table", "resolve_lab", "table_csv", "table_json"]

#: Characters of an answer sent in the JSON (the CSV has the whole answer).
JSON_ANSWER = 300


@dataclass(frozen=True, slots=True)
class ClassTable:
    """A lab's class: its questions in order (id, 0-based step) and one row per student."""

    lab: str  # the lab's id in the database
    title: str
    steps: int  # number of steps (0 when the lab file is not at hand)
    questions: tuple[tuple[str, int], ...]
    rows: tuple[StudentRow, ...]
    move: tuple[int, int] | None  # the last "move everyone": (generation, 0-based step)


def resolve_lab(db: ClassDB, name: str | None) -> tuple[str, Lab | None]:
    """The lab id and (when it can be read) the lab file for a ``--lab`` value.

    ``name`` may be a lab id stored in the database, a shipped lab's name, or a lab file's path;
    None picks the database's only lab.

    Raises
    ------
    ClassDBError
        No lab given and the database has none or several; or a name that is none of these.
    """
    from rip_dash.lab.classdb import lab_id

    stored = db.labs()
    if name is None:
        if len(stored) != 1:
            found = f"labs {', '.join(stored[:10])}" if stored else "no lab yet"
            raise ClassDBError(f"{str(db.path)!r} has {found}: choose one with --lab NAME")
        name = stored[0]
    if name in shipped_labs():
        return name, load_lab(name)
    if name in stored:
        return name, None
    try:
        lab = load_lab(name)
    except LabError:
        known = ", ".join(list(dict.fromkeys([*shipped_labs(), *stored]))[:12])
        raise ClassDBError(
            f"unknown lab {name!r:.80}: not in {str(db.path)!r}, not a lab file ({known})"
        ) from None
    return lab_id(name), lab


def class_table(db: ClassDB, lab_id: str, lab: Lab | None = None) -> ClassTable:
    """The class of ``lab_id``, with the questions of ``lab`` (when given) first, in its order."""
    rows = db.table(lab_id)
    questions: list[tuple[str, int]] = []
    if lab is not None:
        questions = [(qid, k) for qid, (k, _) in lab.questions.items()]
    known = {q for q, _ in questions}
    seen: dict[str, tuple[float, int]] = {}  # answered ids the lab does not have (an older file)
    for row in rows:
        for qid, a in row.answers.items():
            if qid not in known and (qid not in seen or a.at < seen[qid][0]):
                seen[qid] = (a.at, a.step)
    questions += [(qid, step) for qid, (_, step) in sorted(seen.items(), key=lambda kv: (kv[1][1], kv[1][0]))]
    title = lab.title if lab is not None else lab_id
    steps = len(lab.steps) if lab is not None else 0
    return ClassTable(lab_id, title, steps, tuple(questions), tuple(rows), db.class_move(lab_id))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _cell(text: str) -> str:
    if text[:1] in ("=", "+", "-", "@", "\t", "\r") and not _is_number(text):
        return "'" + text
    return text


def table_csv(table: ClassTable) -> str:
    """The CSV text of ``table`` (``\\r\\n`` line ends, as :mod:`csv` writes)."""
    out = io.StringIO()
    w = csv.writer(out)
    header = ["name", "step", "score", "of"]
    for qid, _ in table.questions:
        header += [qid, f"{qid} correct"]
    w.writerow(header)
    for row in table.rows:
        cells = [_cell(row.name), str(row.step + 1), str(row.score), str(len(table.questions))]
        for qid, _ in table.questions:
            a = row.answers.get(qid)
            cells += ["", ""] if a is None else [_cell(a.given), "yes" if a.correct else "no"]
        w.writerow(cells)
    return out.getvalue()


def table_json(table: ClassTable, labs: list[str] | None = None) -> dict[str, Any]:
    """``table`` as JSON-ready data (steps 0-based; answers cut to :data:`JSON_ANSWER` characters)."""
    rows = []
    for row in table.rows:
        answers = {
            qid: {
                "given": a.given[:JSON_ANSWER],
                "length": len(a.given),
                "correct": a.correct,
                "tries": a.tries,
            }
            for qid, a in row.answers.items()
        }
        rows.append(
            {
                "name": row.name,
                "step": row.step,
                "score": row.score,
                "answers": answers,
                "seen": row.seen if math.isfinite(row.seen) else None,
            }
        )
    return {
        "lab": table.lab,
        "title": table.title,
        "steps": table.steps,
        "questions": [{"id": q, "step": k} for q, k in table.questions],
        "rows": rows,
        "move": None if table.move is None else {"generation": table.move[0], "step": table.move[1]},
        "labs": labs if labs is not None else [table.lab],
    }
