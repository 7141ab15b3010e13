"""Grading a lab: each step's results computed (:mod:`rip_dash.lab.results`), each question's
expected answer evaluated on them, and a student's answers compared.

* ``number``: a finite real number (or a numeric string such as ``"27.6"``) within the
  question's tolerance, relative (``|given - expected| <= tol |expected|``) or absolute;
  NaN, infinities, ``1e309`` and other text are wrong, never an error.
* ``choice``: the expected answer is an index into ``options``; the student may give the
  option's text (case-insensitive, stripped) or its 0-based index.
* ``text``: compared case-insensitively after stripping surrounding white space.

Deterministic: the same lab and answers give the same rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.lab.expr import EvalError
from rip_dash.lab.model import Issue, Lab, LabError, Question
from rip_dash.lab.results import (
    ALIASES,
    IDENTIFIED,
    LabInputError,
    identification,
    results_table,
    step_specs,
)
from rip_dash.plant.params import PlantParams

__all__ = ["MAX_ANSWER", "Graded", "Row", "expected_answers", "grade", "step_inputs", "step_tables"]

MAX_ANSWER = 10_000  # characters of a given answer kept


@dataclass(frozen=True, slots=True)
class Row:
    """One graded question."""

    id: str
    step: int  # 1-based
    expected: Any
    given: Any
    correct: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "step": self.step,
            "expected": self.expected,
            "given": self.given,
            "correct": self.correct,
        }


@dataclass(frozen=True, slots=True)
class Graded:
    """The rows and the score (questions right) of ``of`` questions."""

    rows: tuple[Row, ...]
    score: int
    of: int

    def to_dict(self) -> dict[str, Any]:
        return {"rows": [r.to_dict() for r in self.rows], "score": self.score, "of": self.of}


def step_tables(lab: Lab) -> list[dict[str, Any]]:
    """The results table of every step (each computed by the dashboard's engine calls).

    Raises
    ------
    LabError
        A step whose ``set`` the engine refuses, with the step's line.
    """
    tables: list[dict[str, Any]] = []
    issues: list[Issue] = []
    fit: Any = None  # the last identify step's Identification
    for k, step in enumerate(lab.steps):
        try:
            if step.identify is not None:
                fit = _identify(lab, step)
            plant = None if fit is None else fit.params
            _, params, design, sim = step_specs(lab.preset, step.settings, identified=plant)
            table = results_table(params, design, sim, step.sweep, fit if step.identify else None)
            if step.compare:
                table["compare"] = tuple(
                    results_table(
                        *step_specs(lab.preset, _merged(step.settings, entry), identified=plant)[1:]
                    )
                    for entry in step.compare
                )
            tables.append(table)
        except LabInputError as exc:
            issues.append(Issue(lab.source, step.line, f"step {k + 1}: {exc}"))
            tables.append({})
    if issues:
        raise LabError(issues)
    return tables


def _identify(lab: Lab, step: Any) -> Any:
    """The identification of a step's ``identify``, from the step's plant (``identified`` not
    yet known there: an identify step's fit starts from its preset and ``params`` table)."""
    settings = {k: v for k, v in step.settings.items() if not (k == "params" and v == IDENTIFIED)}
    _, base, _, _ = step_specs(lab.preset, settings)
    return identification(step.identify, base)


def step_inputs(lab: Lab, k: int) -> tuple[str, PlantParams, Any, Any]:
    """The preset, plant, design and scenario step ``k`` (0-based) applies, as
    :func:`rip_dash.lab.results.step_specs` gives them, with ``params = "identified"``
    resolved to the plant of the last identify step at or before ``k`` (fitted once per
    process: :func:`rip_dash.lab.results.identification` keeps it).

    Raises
    ------
    LabInputError
        ``k`` out of range, or a step the engine refuses.
    """
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(lab.steps):
        raise LabInputError(f"step index {k!r} out of range 0..{len(lab.steps) - 1}")
    plant = None
    for step in reversed(lab.steps[: k + 1]):
        if step.identify is not None:
            plant = _identify(lab, step).params
            break
    return step_specs(lab.preset, lab.steps[k].settings, identified=plant)


def _merged(settings: Mapping[str, Any], entry: Mapping[str, Any]) -> dict[str, Any]:
    """A compared design's inputs: ``entry`` over the step's ``settings`` (``r`` and ``R`` alike)."""
    out = {ALIASES.get(k, k): v for k, v in settings.items()}
    out.update({ALIASES.get(k, k): v for k, v in entry.items()})
    return out


def _expected(q: Question, table: Mapping[str, Any]) -> Any:
    value = q.answer(table)
    if q.kind == "text":
        return str(value)
    if isinstance(value, bool) or not isinstance(value, int | float | complex):
        raise EvalError(f"the answer is a {type(value).__name__}, not a number")
    if isinstance(value, complex):
        raise EvalError("the answer is a complex number: take .real, .imag or abs() of it")
    if q.kind == "choice":
        if float(value) != int(value) or not 0 <= int(value) < len(q.options):
            raise EvalError(f"choice answer {value!r} is not an index 0..{len(q.options) - 1} of the options")
        return q.options[int(value)]
    if not math.isfinite(value):
        raise EvalError(f"the answer is {value} for this step (an undefined metric?)")
    return float(value)


def expected_answers(lab: Lab, tables: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Each question's expected answer (a float, or the option's or text's string).

    Raises
    ------
    LabError
        Every question whose answer cannot be evaluated on its step, with the answer's line.
    """
    tables = step_tables(lab) if tables is None else tables
    out: dict[str, Any] = {}
    issues: list[Issue] = []
    for qid, (k, q) in lab.questions.items():
        try:
            out[qid] = _expected(q, tables[k])
        except RipDashError as exc:
            issues.append(Issue(lab.source, q.line, f"step {k + 1}, question {qid!r}: {exc}"))
    if issues:
        raise LabError(issues)
    return out


def _as_number(given: Any) -> float | None:
    if isinstance(given, bool):
        return None
    if isinstance(given, str):
        if len(given) > 100:
            return None
        try:
            given = float(given.strip())
        except ValueError:
            return None
    if not isinstance(given, int | float):
        return None
    try:
        x = float(given)
    except OverflowError:  # a huge integer
        return None
    return x if math.isfinite(x) else None


def _correct(q: Question, expected: Any, given: Any) -> bool:
    if q.kind == "number":
        x = _as_number(given)
        if x is None:
            return False
        bound = q.tolerance * abs(expected) if q.relative else q.tolerance
        return abs(x - expected) <= bound + 1e-12 * abs(expected)
    if q.kind == "choice":
        if isinstance(given, int) and not isinstance(given, bool):
            return 0 <= given < len(q.options) and q.options[given] == expected
        return isinstance(given, str) and given.strip().casefold() == expected.strip().casefold()
    return isinstance(given, str) and given.strip().casefold() == str(expected).strip().casefold()


def _shown(given: Any) -> Any:
    if isinstance(given, str) and len(given) > MAX_ANSWER:
        return given[:MAX_ANSWER]
    if given is None or isinstance(given, bool | int | float | str):
        if isinstance(given, int) and not isinstance(given, bool) and abs(given) > 10**18:
            return str(given)[:100]
        return given
    return repr(given)[:200]


def grade(lab: Lab, answers: Mapping[str, Any], expected: Mapping[str, Any] | None = None) -> Graded:
    """Grade ``answers`` (question id -> the student's answer); a missing answer is wrong.

    Raises
    ------
    LabError
        If an expected answer cannot be computed (see :func:`expected_answers`).
    """
    if not isinstance(answers, Mapping):
        raise LabInputError("the answers must be a mapping of question id to answer")
    expected = expected_answers(lab) if expected is None else expected
    rows: list[Row] = []
    for qid, (k, q) in lab.questions.items():
        given = answers.get(qid)
        ok = qid in answers and _correct(q, expected[qid], given)
        rows.append(Row(qid, k + 1, expected[qid], _shown(given), ok))
    return Graded(tuple(rows), sum(r.correct for r in rows), len(rows))
