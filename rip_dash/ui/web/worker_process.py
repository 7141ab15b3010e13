"""One worker process of ``rip-dash serve --workers N``: ``python -m rip_dash.ui.web.worker_process``.

It serves :class:`rip_dash.ui.DashApp` on ``127.0.0.1`` at a port of its own choosing, writes
``PORT <n>`` on its stdout once ready, and runs until its stdin reaches end of file (the
parent closed the pipe, or died), or until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run one worker (see the module doc)."""
    ap = argparse.ArgumentParser(prog="python -m rip_dash.ui.web.worker_process")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--shared", action="store_true")
    ap.add_argument("--name", default="worker")
    ap.add_argument("--lab", default=None)
    ap.add_argument("--class-db", default=None)
    args = ap.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(
            level=logging.INFO, format=f"%(asctime)s %(levelname)s {args.name}: %(name)s: %(message)s"
        )
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())

    def watch_parent() -> None:  # end of file on stdin: the parent is gone
        while sys.stdin.buffer.read(4096):
            pass
        stop.set()

    threading.Thread(target=watch_parent, name="parent-pipe", daemon=True).start()
    from rip_dash.ui.app import DashApp, freeze_startup_heap

    app = DashApp(
        host="127.0.0.1", port=0, preset=args.preset, shared=args.shared, lab=args.lab, class_db=args.class_db
    ).start()
    freeze_startup_heap()
    try:
        print(f"PORT {app.port}", flush=True)
        while not stop.wait(1.0):
            pass
    finally:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
