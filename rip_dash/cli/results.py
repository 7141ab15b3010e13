"""``rip-dash lab results``: the class table of the class database, as the teacher's view shows it.

``--csv`` prints exactly the CSV that the teacher view's download gives
(:func:`rip_dash.lab.classview.table_csv`); without it, a readable summary.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from rip_dash.cli.options import CLASS_DB_HELP, UsageError, add_option

__all__ = ["add_results_parser", "cmd_lab_results"]


def add_results_parser(labs: Any) -> None:
    """Register ``results`` on the ``lab`` subparsers ``labs``."""
    q = labs.add_parser("results", allow_abbrev=False, help="the class's progress and answers (--csv)")
    add_option(
        q, "--class-db", metavar="PATH", default=None, help=f"the class database (default {CLASS_DB_HELP})"
    )
    add_option(
        q,
        "--lab",
        metavar="NAME",
        default=None,
        help="a shipped lab's name, a lab file or a lab id in the database (default: its only lab)",
    )
    q.add_argument("--csv", action="store_true", help="print the table as CSV (the teacher view's download)")
    q.set_defaults(func=cmd_lab_results)


def cmd_lab_results(args: argparse.Namespace) -> int:
    from rip_dash.lab.classdb import DEFAULT_CLASS_DB, ClassDB
    from rip_dash.lab.classview import class_table, resolve_lab, table_csv

    path = os.path.expanduser(args.class_db or str(DEFAULT_CLASS_DB))
    if not os.path.isfile(path):  # never create a database only to read it
        raise UsageError(f"no class database at {path!r} (see --class-db)")
    db = ClassDB(path)
    lab, file = resolve_lab(db, args.lab)
    table = class_table(db, lab, file)
    if args.csv:
        sys.stdout.write(table_csv(table))
        return 0
    print(f"{table.title} ({table.lab}): {len(table.rows)} students, {len(table.questions)} questions")
    for row in table.rows:
        name = " ".join(row.name.split()) or "(no name)"
        print(f"  {name[:40]:40} step {row.step + 1:>3}  score {row.score:>3} of {len(table.questions)}")
    return 0
