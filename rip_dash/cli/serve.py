"""``rip-dash serve``: the browser dashboard (:mod:`rip_dash.ui`, imported only here)."""

from __future__ import annotations

import argparse
import os
import socket
from typing import TYPE_CHECKING

from rip_dash.cli.options import (
    UsageError,
)
from rip_dash.params import load_preset

if TYPE_CHECKING:
    pass

__all__ = ["cmd_serve"]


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
    try:
        serve(
            host=args.host, port=args.port, preset=args.preset, shared=args.shared, workers=workers, lab=lab
        )
    except KeyboardInterrupt:
        pass
    return 0
