"""``rip-dash serve``: the browser dashboard (:mod:`rip_dash.ui`, imported only here)."""

from __future__ import annotations

import argparse
import os
import socket
from typing import TYPE_CHECKING

from rip_dash.cli.options import (
    CLASS_DB_HELP,
    UsageError,
    add_option,
    integer,
)
from rip_dash.plant.params import load_preset

if TYPE_CHECKING:
    from rip_dash.ui.web.teacher import TeacherServer

__all__ = ["add_class_options", "cmd_serve"]


def add_class_options(p: argparse.ArgumentParser) -> None:
    """``serve``'s class options: ``--class-db`` and ``--teacher-port`` (issue 15)."""
    add_option(
        p,
        "--class-db",
        metavar="PATH",
        default=None,
        help=f"the class database (SQLite) that every worker writes and the teacher view reads "
        f"(default {CLASS_DB_HELP})",
    )
    add_option(
        p,
        "--teacher-port",
        type=integer,
        metavar="N",
        default=None,
        help="port of the teacher view, which starts with --lab or this option "
        "(default: --port + 1; 0: any free port)",
    )


def _check_host(host: str) -> None:
    """Raise :class:`UsageError` unless this machine can listen on ``host``.

    viser retries an unusable host on 1000 ports and then waits forever; a bind to
    port 0 here turns that into one line.
    """
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(address)
    except (OSError, UnicodeError) as exc:  # gaierror is an OSError; UnicodeError: an IDNA label
        reason = getattr(exc, "strerror", None) or str(exc)
        raise UsageError(f"cannot listen on --host {host!r}: {reason}") from None


def cmd_serve(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be in [0, 65535], got {args.port}")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    _check_host(args.host)
    load_preset(args.preset)  # fail here, in one line, on an unknown preset
    lab = getattr(args, "lab", None)
    if lab is not None:
        from rip_dash.lab.model import load_lab

        load_lab(lab)  # a LabError: FILE:LINE: what is wrong, in one line and exit 2
    try:
        from rip_dash.ui import serve  # viser: only for the dashboard
    except ImportError as exc:
        raise UsageError(f"the dashboard is not available: {exc}") from None
    class_db = _class_db(args)
    teacher = _start_teacher(args, class_db)
    try:
        serve(
            host=args.host,
            port=args.port,
            preset=args.preset,
            shared=args.shared,
            workers=workers,
            class_db=class_db,
            lab=lab,
        )
    except KeyboardInterrupt:
        pass
    finally:
        if teacher is not None:
            teacher.stop()
    return 0


def _class_db(args: argparse.Namespace) -> str:
    """The class database's path; opened once here (so that a bad one fails in one line) when
    given, or when a lab or the teacher view will use it (else only the Lab panel creates it)."""
    from rip_dash.lab.classdb import DEFAULT_CLASS_DB, ClassDB

    path = os.path.abspath(os.path.expanduser(args.class_db or str(DEFAULT_CLASS_DB)))
    if args.class_db is not None or getattr(args, "lab", None) is not None or args.teacher_port is not None:
        ClassDB(path).close()  # ClassDBError: one line, exit 2
    return path


def _start_teacher(args: argparse.Namespace, class_db: str) -> TeacherServer | None:
    """The teacher's view, with ``--lab`` or ``--teacher-port``; prints its address."""
    lab = getattr(args, "lab", None)  # serve --lab (the Lab panel's option)
    if lab is None and args.teacher_port is None:
        return None
    from rip_dash.ui.web.teacher import start_teacher, teacher_port  # the standard library only

    port = teacher_port(args.port, args.teacher_port)
    if port == args.port != 0:
        raise UsageError(f"--teacher-port must differ from --port ({port})")
    teacher = start_teacher(class_db, lab if isinstance(lab, str) else None, args.host, port)
    print(f"rip-dash: teacher view at {teacher.url} (keep this address to yourself)", flush=True)
    return teacher
