"""``rip-dash lab``: the guided labs without a browser: ``list``, ``check`` and ``grade``
(:mod:`rip_dash.lab`, imported only when a lab command runs)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rip_dash.cli.options import UsageError, add_option
from rip_dash.cli.results import add_results_parser

__all__ = ["add_lab_command"]

MAX_ANSWERS_BYTES = 1_000_000


def add_lab_command(sub: Any) -> None:
    """Register ``lab`` (with ``list``, ``check``, ``grade``, ``results``) on the subparsers ``sub``."""
    from rip_dash.cli.options import Parser

    p = sub.add_parser("lab", allow_abbrev=False, help="guided labs: list, check, grade and results")
    labs = p.add_subparsers(dest="lab_command", metavar="LAB_COMMAND", parser_class=Parser)
    p.set_defaults(func=_no_subcommand)
    q = labs.add_parser("list", allow_abbrev=False, help="name the shipped labs")
    q.set_defaults(func=cmd_lab_list)
    q = labs.add_parser("check", allow_abbrev=False, help="check a lab file: FILE:LINE: message per error")
    q.add_argument("lab", metavar="FILE|NAME", help="a lab file or a shipped lab's name")
    q.set_defaults(func=cmd_lab_check)
    q = labs.add_parser("grade", allow_abbrev=False, help="grade answers to a lab")
    q.add_argument("lab", metavar="FILE|NAME", help="a lab file or a shipped lab's name")
    add_option(q, "--answers", required=True, metavar="ANSWERS.json", help='{"question id": answer, ...}')
    q.add_argument("--json", action="store_true", help="print rows, score and of as JSON")
    q.set_defaults(func=cmd_lab_grade)
    add_results_parser(labs)


def _no_subcommand(args: argparse.Namespace) -> int:
    raise UsageError("choose a lab command: list, check, grade or results (see rip-dash lab --help)")


def cmd_lab_list(args: argparse.Namespace) -> int:
    from rip_dash.lab.model import LabError, load_lab, shipped_labs

    for name in shipped_labs():
        try:
            title = load_lab(name).title
        except LabError:  # a broken shipped lab is still listed
            title = "(does not pass lab check)"
        print(f"{name:16} {title}")
    return 0


def cmd_lab_check(args: argparse.Namespace) -> int:
    """Check the file, then compute every step and evaluate every answer on it."""
    from rip_dash.lab.grade import expected_answers
    from rip_dash.lab.model import LabError, load_lab

    try:
        lab = load_lab(args.lab)
        expected_answers(lab)
    except LabError as exc:
        for issue in exc.issues:
            print(issue)
        return 2
    n = len(lab.questions)
    print(f"{args.lab}: ok, {len(lab.steps)} steps, {n} questions")
    return 0


def _read_answers(path: str) -> dict[str, Any]:
    try:
        raw = sys.stdin.buffer.read(MAX_ANSWERS_BYTES + 1) if path == "-" else Path(path).read_bytes()
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read {path!r}: {getattr(exc, 'strerror', None) or exc}") from None
    if len(raw) > MAX_ANSWERS_BYTES:
        raise UsageError(f"{path!r} is larger than {MAX_ANSWERS_BYTES} bytes")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path!r} is not valid JSON: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise UsageError(f"{path!r} is nested too deeply") from None
    if not isinstance(data, dict):
        raise UsageError(f'{path!r} must be a JSON object {{"question id": answer, ...}}')
    return data


def cmd_lab_grade(args: argparse.Namespace) -> int:
    from rip_dash.lab.grade import grade
    from rip_dash.lab.model import LabError, load_lab

    answers = _read_answers(args.answers)
    try:
        lab = load_lab(args.lab)
        result = grade(lab, answers)
    except LabError as exc:
        raise UsageError(
            str(exc.issues[0]) + (f" (and {len(exc.issues) - 1} more)" if len(exc.issues) > 1 else "")
        ) from None
    unknown = sorted(set(answers) - set(lab.questions))
    if args.json:
        from rip_dash.cli.output import print_json

        print_json({**result.to_dict(), "unknown_ids": unknown})
        return 0
    print(f"{'id':24}{'step':>5}  {'expected':>14}  {'given':>14}  correct")
    for row in result.rows:
        print(
            f"{row.id:24}{row.step:>5}  {_cell(row.expected):>14}  {_cell(row.given):>14}  "
            + ("yes" if row.correct else "no")
        )
    print(f"score {result.score} of {result.of}")
    if unknown:
        print(f"ignored answers to unknown ids: {', '.join(u[:40] for u in unknown[:10])}")
    return 0


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    text = "" if value is None else str(value)
    text = " ".join(text.split())
    return text if len(text) <= 30 else text[:27] + "..."
