"""A lab file: TOML read with :mod:`tomllib`, checked whole, with ``FILE:LINE: what is wrong`` errors.

:func:`load_lab` reads and validates a lab (every error collected, not only the first) and
gives a :class:`Lab` of :class:`Step` and :class:`Question`; :func:`find_lab` resolves a
shipped lab's name or a path. The schema is in ``docs/labs.md``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.lab.expr import Compiled, ExprError, compile_expr
from rip_dash.lab.results import ALIASES, IDENTIFIED, LabInputError, check_identify, check_sweep, set_names
from rip_dash.plant.params import PRESETS

__all__ = [
    "KINDS",
    "LABS_DIR",
    "MAX_BYTES",
    "MAX_COMPARE",
    "MAX_QUESTIONS",
    "MAX_STEPS",
    "TABS",
    "Issue",
    "Lab",
    "LabError",
    "Question",
    "Step",
    "find_lab",
    "load_lab",
    "parse_lab",
    "shipped_labs",
]

#: The shipped labs.
LABS_DIR = Path(__file__).resolve().parent.parent / "data" / "labs"
#: Largest lab file read [bytes].
MAX_BYTES = 1_000_000
#: Most steps in a lab, questions in a step, and designs compared in a step.
MAX_STEPS = 50
MAX_QUESTIONS = 50
MAX_COMPARE = 8
KINDS = ("number", "choice", "text")
#: The results views a step may ``show`` (the keys of rip_dash.ui.page.RESULTS_LAYOUT's views).
TABS = (
    "Responses",
    "Poles & analysis",
    "Table 1",
    "Rig",
    "Robustness",
    "Region of attraction",
    "Q landscape",
)
_LAB_KEYS = {"title", "preset", "step", "reveal", "description"}
_STEP_KEYS = {"title", "text", "set", "show", "lock", "question", "sweep", "compare", "identify"}
_QUESTION_KEYS = {"id", "ask", "kind", "answer", "tolerance", "options"}
_ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True, slots=True)
class Issue:
    """One problem in a lab file."""

    file: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"


class LabError(RipDashError):
    """A lab file with problems; ``issues`` has each one, ``str()`` the first line."""

    def __init__(self, issues: list[Issue]) -> None:
        self.issues = issues
        extra = f" (and {len(issues) - 1} more)" if len(issues) > 1 else ""
        super().__init__(f"{issues[0]}{extra}")


@dataclass(frozen=True, slots=True)
class Question:
    """One question: ``answer`` compiled; ``tolerance`` relative (``"1%"``) or absolute."""

    id: str
    ask: str
    kind: str
    answer: Compiled
    tolerance: float  # absolute, or the fraction when relative
    relative: bool
    options: tuple[str, ...]
    line: int  # of the answer field


@dataclass(frozen=True, slots=True)
class Step:
    """One step: its inputs, the tab it opens, locked inputs and questions."""

    title: str
    text: str
    settings: dict[str, Any]
    show: str | None
    lock: tuple[str, ...]
    questions: tuple[Question, ...]
    line: int
    sweep: dict[str, Any] | None = None  # checked by rip_dash.lab.results.check_sweep
    compare: tuple[dict[str, Any], ...] = ()  # designs compared: set names over the step's set
    identify: dict[str, Any] | None = None  # checked by rip_dash.lab.results.check_identify


@dataclass(frozen=True, slots=True)
class Lab:
    """A checked lab file."""

    title: str
    preset: str
    steps: tuple[Step, ...]
    reveal: int  # tries after which the expected answer is shown (0: never)
    source: str
    questions: dict[str, tuple[int, Question]] = field(default_factory=dict)  # id -> (step index, q)


class _Lines:
    """Line numbers of keys in the TOML text: the n-th ``[[step]]`` and a key below it."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.steps = [i + 1 for i, s in enumerate(self.lines) if re.match(r"\s*\[\[\s*step\s*\]\]", s)]
        self.questions = [
            i + 1 for i, s in enumerate(self.lines) if re.match(r"\s*\[\[\s*step\.question\s*\]\]", s)
        ]

    def step(self, k: int) -> int:
        return self.steps[k] if k < len(self.steps) else 1

    def key(self, start: int, key: str) -> int:
        """First line at or after ``start`` assigning ``key`` (or ``start``)."""
        pat = re.compile(rf"""^\s*["']?{re.escape(key)}["']?\s*=""")
        for i in range(max(start - 1, 0), len(self.lines)):
            if i > start - 1 and re.match(r"\s*\[", self.lines[i]):
                break
            if pat.match(self.lines[i]):
                return i + 1
        return start

    def question(self, step_line: int, j: int) -> int:
        after = [q for q in self.questions if q > step_line]
        return after[j] if j < len(after) else step_line

    def word(self, start: int, word: str) -> int:
        """First line at or after ``start`` with ``word`` (a name in an inline table)."""
        pat = re.compile(rf"(?<![A-Za-z0-9_]){re.escape(word)}(?![A-Za-z0-9_])")
        for i in range(max(start - 1, 0), min(len(self.lines), start + 20)):
            if pat.search(self.lines[i]):
                return i + 1
        return start


def _tolerance(value: Any) -> tuple[float, bool]:
    if isinstance(value, str) and value.strip().endswith("%"):
        try:
            x = float(value.strip()[:-1])
        except ValueError:
            raise ValueError(
                f"tolerance must be a number or a percentage such as '1%', got {value!r}"
            ) from None
        if not (math.isfinite(x) and 0 <= x <= 100):
            raise ValueError("a relative tolerance must be from 0% to 100%")
        return x / 100.0, True
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"tolerance must be a number or a percentage such as '1%', got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {value!r}")
    return float(value), False


class _Checker:
    def __init__(self, file: str, text: str, folder: Path) -> None:
        self.file = file
        self.folder = folder
        self.identified_from: int | None = None  # the first step with an identify table
        self.lines = _Lines(text)
        self.issues: list[Issue] = []
        self.ids: dict[str, int] = {}

    def err(self, line: int, message: str) -> None:
        self.issues.append(Issue(self.file, line, message))

    def text_field(self, table: dict[str, Any], key: str, line: int, required: bool) -> str:
        value = table.get(key)
        if value is None:
            if required:
                self.err(line, f"missing field {key!r}")
            return ""
        if not isinstance(value, str):
            self.err(self.lines.key(line, key), f"{key!r} must be a string")
            return ""
        return value

    def lab(self, data: dict[str, Any], source: str) -> Lab | None:
        for key in sorted(set(data) - _LAB_KEYS):
            self.err(
                self.lines.key(1, key), f"unknown field {key!r}; a lab has {', '.join(sorted(_LAB_KEYS))}"
            )
        title = self.text_field(data, "title", 1, True)
        preset = data.get("preset", "paper")
        if preset not in PRESETS:
            self.err(
                self.lines.key(1, "preset"), f"unknown preset {preset!r}; the presets: {', '.join(PRESETS)}"
            )
        reveal = data.get("reveal", 2)
        if isinstance(reveal, bool) or not isinstance(reveal, int) or not 0 <= reveal <= 100:
            self.err(
                self.lines.key(1, "reveal"), f"reveal must be a whole number of tries 0..100, got {reveal!r}"
            )
            reveal = 2
        steps_data = data.get("step")
        if not isinstance(steps_data, list) or not steps_data:
            self.err(1, "the lab has no steps: add at least one [[step]]")
            steps_data = []
        if len(steps_data) > MAX_STEPS:
            self.err(
                self.lines.step(MAX_STEPS), f"the lab has {len(steps_data)} steps, more than {MAX_STEPS}"
            )
            steps_data = steps_data[:MAX_STEPS]
        steps = [self.step(k, s) for k, s in enumerate(steps_data)]
        if self.issues:
            return None
        questions = {q.id: (k, q) for k, s in enumerate(steps) for q in s.questions}  # type: ignore[union-attr]
        return Lab(title, str(preset), tuple(steps), reveal, source, questions)  # type: ignore[arg-type]

    def step(self, k: int, data: Any) -> Step | None:
        line = self.lines.step(k)
        if not isinstance(data, dict):
            self.err(line, f"step {k + 1}: a step must be a table [[step]]")
            return None
        for key in sorted(set(data) - _STEP_KEYS):
            self.err(self.lines.key(line, key), f"step {k + 1}: unknown field {key!r}")
        sweep = None
        if "sweep" in data:
            try:
                sweep = check_sweep(data["sweep"])
            except LabInputError as exc:
                self.err(self.lines.key(line, "sweep"), f"step {k + 1}: {exc}")
        identify = self.identify(k, data, line)
        title = self.text_field(data, "title", line, True)
        text = self.text_field(data, "text", line, False)
        settings = data.get("set", {})
        if not isinstance(settings, dict):
            self.err(self.lines.key(line, "set"), f"step {k + 1}: 'set' must be a table")
            settings = {}
        names = set(set_names())
        set_line = self.lines.key(line, "set")
        for key in settings:
            if key not in names:
                self.err(self.lines.word(set_line, key), f"step {k + 1}: unknown set name {key!r}")
        if "preset" in settings and settings["preset"] not in PRESETS:
            self.err(
                self.lines.word(set_line, "preset"), f"step {k + 1}: unknown preset {settings['preset']!r}"
            )
        compare = self.compare(k, data.get("compare"), line, names)
        self.identified_use(k, (settings, *compare), set_line)
        show = data.get("show")
        if show is not None and show not in TABS:
            self.err(
                self.lines.key(line, "show"),
                f"step {k + 1}: unknown tab {show!r}; the tabs: {', '.join(TABS)}",
            )
        lock = data.get("lock", [])
        if not isinstance(lock, list) or not all(isinstance(x, str) for x in lock):
            self.err(self.lines.key(line, "lock"), f"step {k + 1}: 'lock' must be a list of input names")
            lock = []
        for name in lock:
            if name not in names:
                self.err(self.lines.key(line, "lock"), f"step {k + 1}: unknown lock name {name!r}")
        qs = data.get("question", [])
        if not isinstance(qs, list):
            self.err(line, f"step {k + 1}: 'question' must be an array of tables [[step.question]]")
            qs = []
        if len(qs) > MAX_QUESTIONS:
            self.err(line, f"step {k + 1}: {len(qs)} questions, more than {MAX_QUESTIONS}")
            qs = qs[:MAX_QUESTIONS]
        questions = [self.question(k, j, q, line) for j, q in enumerate(qs)]
        lock_t = tuple(ALIASES.get(n, n) for n in lock)
        return Step(
            title,
            text,
            dict(settings),
            show,
            lock_t,
            tuple(q for q in questions if q),
            line,
            sweep,
            compare,
            identify,
        )

    def identify(self, k: int, data: dict[str, Any], line: int) -> dict[str, Any] | None:
        """A step's ``identify`` table, checked (None without one)."""
        if "identify" not in data:
            return None
        if self.identified_from is None:
            self.identified_from = k
        try:
            return check_identify(data["identify"], self.folder)
        except LabInputError as exc:
            self.err(self.lines.key(line, "identify"), f"step {k + 1}: {exc}")
        return None

    def identified_use(self, k: int, tables: tuple[dict[str, Any], ...], set_line: int) -> None:
        """``params = "identified"`` only at or after a step that identifies."""
        before = self.identified_from is not None and self.identified_from <= k
        if not before and any(t.get("params") == IDENTIFIED for t in tables):
            self.err(
                self.lines.word(set_line, "params"),
                f'step {k + 1}: params = "identified" needs an identify step at or before this one',
            )

    def compare(self, k: int, value: Any, line: int, names: set[str]) -> tuple[dict[str, Any], ...]:
        """The designs a step compares: tables of ``set`` names, each applied over the step's ``set``."""
        if value is None:
            return ()
        cline = self.lines.key(line, "compare")
        if not isinstance(value, list) or not value or not all(isinstance(v, dict) for v in value):
            self.err(
                cline, f"step {k + 1}: 'compare' must be a list of tables, e.g. [{{ q = [6, 1, 1, 0] }}]"
            )
            return ()
        if len(value) > MAX_COMPARE:
            self.err(cline, f"step {k + 1}: compare has {len(value)} designs, more than {MAX_COMPARE}")
        for entry in value:
            for key in entry:
                if key not in names:
                    self.err(self.lines.word(cline, key), f"step {k + 1}: unknown compare name {key!r}")
        return tuple(dict(v) for v in value[:MAX_COMPARE])

    def question(self, k: int, j: int, data: Any, step_line: int) -> Question | None:
        line = self.lines.question(step_line, j)
        where = f"step {k + 1}, question {j + 1}"
        if not isinstance(data, dict):
            self.err(line, f"{where}: not a table")
            return None
        for key in sorted(set(data) - _QUESTION_KEYS):
            self.err(self.lines.key(line, key), f"{where}: unknown field {key!r}")
        qid = self.text_field(data, "id", line, True)
        if qid and not _ID.match(qid):
            self.err(self.lines.key(line, "id"), f"{where}: id {qid!r} must be 1-64 letters, digits, _ . -")
        elif qid in self.ids:
            self.err(
                self.lines.key(line, "id"),
                f"{where}: duplicate question id {qid!r} (first on line {self.ids[qid]})",
            )
        elif qid:
            self.ids[qid] = self.lines.key(line, "id")
        ask = self.text_field(data, "ask", line, True)
        kind = data.get("kind", "number")
        if kind not in KINDS:
            self.err(
                self.lines.key(line, "kind"), f"{where}: kind must be number, choice or text, got {kind!r}"
            )
        aline = self.lines.key(line, "answer")
        answer = None
        if "answer" not in data:
            self.err(line, f"{where}: missing field 'answer'")
        elif kind == "text" and isinstance(data["answer"], str):
            answer = _literal(data["answer"])
        else:
            try:
                answer = compile_expr(data["answer"])
            except ExprError as exc:
                self.err(aline, f"{where}: bad answer expression: {exc}")
        options = self.options(data, kind, line, where, answer)
        tol, rel = 0.0, False
        if "tolerance" in data:
            try:
                tol, rel = _tolerance(data["tolerance"])
            except ValueError as exc:
                self.err(self.lines.key(line, "tolerance"), f"{where}: {exc}")
        elif kind == "number":
            tol, rel = 0.01, True  # 1 % unless said otherwise
        if answer is None or not qid or kind not in KINDS:
            return None
        return Question(qid, ask, kind, answer, tol, rel, options, aline)

    def options(
        self, data: dict[str, Any], kind: str, line: int, where: str, answer: Compiled | None
    ) -> tuple[str, ...]:
        opts = data.get("options")
        if kind != "choice":
            if opts is not None:
                self.err(self.lines.key(line, "options"), f"{where}: options are for choice questions only")
            return ()
        if not isinstance(opts, list) or len(opts) < 2 or not all(isinstance(o, str) for o in opts):
            self.err(
                self.lines.key(line, "options"),
                f"{where}: a choice needs 'options', a list of 2 or more strings",
            )
            return ()
        if answer is not None:
            fixed = _fixed_index(data["answer"])
            if fixed is not None and not 0 <= fixed < len(opts):
                self.err(
                    self.lines.key(line, "answer"),
                    f"{where}: choice answer {fixed} is out of range of the {len(opts)} options "
                    f"(0 to {len(opts) - 1})",
                )
            args = _argext_count(data["answer"])
            if args is not None and args != len(opts):
                self.err(
                    self.lines.key(line, "answer"),
                    f"{where}: the answer picks among {args} values but there are {len(opts)} options",
                )
        return tuple(opts)


def _literal(text: str) -> Compiled:
    return Compiled(repr(text), lambda _t: text, frozenset())


def _fixed_index(answer: Any) -> int | None:
    """A choice answer given as a whole number (or an expression that is one)."""
    if isinstance(answer, int) and not isinstance(answer, bool):
        return answer
    if isinstance(answer, str) and re.fullmatch(r"\s*-?\d+\s*", answer):
        return int(answer)
    return None


def _argext_count(answer: Any) -> int | None:
    """The number of arguments of a top-level argmin/argmax call, or None."""
    import ast

    if not isinstance(answer, str):
        return None
    try:
        node = ast.parse(answer.strip(), mode="eval").body
    except (SyntaxError, ValueError, RecursionError):
        return None
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id in ("argmin", "argmax")
    ):
        if len(node.args) == 1 and isinstance(node.args[0], ast.Tuple | ast.List):
            return len(node.args[0].elts)
        return len(node.args) if len(node.args) > 1 else None
    return None


def parse_lab(text: str, file: str = "<lab>", folder: str | Path | None = None) -> Lab:
    """Check a lab's TOML text.

    ``folder`` is where a step's ``identify`` recording is looked up: the lab file's folder
    (:func:`load_lab` passes it); None, e.g. for an uploaded lab, the shipped labs' folder
    :data:`LABS_DIR`, so an uploaded lab can use a shipped recording but no other file.

    Raises
    ------
    LabError
        With every problem found, each as ``FILE:LINE: what is wrong``.
    """
    if len(text) > MAX_BYTES:
        raise LabError([Issue(file, 1, f"the file is larger than {MAX_BYTES} bytes: not a lab")])
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        line = int(m.group(1)) if m else max(1, len(text.splitlines()))  # "at end of document"
        raise LabError([Issue(file, line, f"TOML syntax: {exc}")]) from None
    except RecursionError:
        raise LabError([Issue(file, 1, "TOML nested too deeply")]) from None
    checker = _Checker(file, text, LABS_DIR if folder is None else Path(folder))
    lab = checker.lab(data, file)
    if lab is None:
        raise LabError(sorted(checker.issues, key=lambda i: i.line))
    return lab


def shipped_labs() -> tuple[str, ...]:
    """Names of the labs shipped in ``rip_dash/data/labs``."""
    return tuple(sorted(p.stem for p in LABS_DIR.glob("*.toml")))


def find_lab(name_or_path: str) -> Path:
    """A shipped lab's name or a path, as a path (not checked to exist)."""
    if name_or_path in shipped_labs():
        return LABS_DIR / f"{name_or_path}.toml"
    return Path(name_or_path)


def load_lab(name_or_path: str) -> Lab:
    """Read and check a lab file (a path, or a shipped lab's name).

    Raises
    ------
    LabError
        Unreadable, too large, not UTF-8 TOML, or any problem of :func:`parse_lab`.
    """
    path = find_lab(name_or_path)
    file = str(name_or_path)
    try:
        size = path.stat().st_size
        raw = b"" if size > MAX_BYTES else path.read_bytes()
    except OSError as exc:
        raise LabError([Issue(file, 1, f"cannot read the file: {exc.strerror or exc}")]) from None
    except ValueError as exc:  # a NUL in the path
        raise LabError([Issue(file, 1, f"cannot read the file: {exc}")]) from None
    if size > MAX_BYTES:
        raise LabError([Issue(file, 1, f"the file is {size} bytes, larger than {MAX_BYTES}: not a lab")])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise LabError([Issue(file, 1, "not a UTF-8 text file")]) from None
    return parse_lab(text, file, path.resolve().parent)
