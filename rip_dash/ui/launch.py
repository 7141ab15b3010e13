"""``rip-dash serve``'s loop: one dashboard process, or a front and its worker processes.

No viser here: with ``workers > 1`` this process is the front (:mod:`rip_dash.ui.web.pool`)
and only the workers import the dashboard, so the front stays small.
"""

from __future__ import annotations

import logging
import signal
import threading
import time

__all__ = ["serve"]


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset: str = "paper",
    shared: bool = False,
    workers: int = 1,
    lab: str | None = None,
    class_db: str | None = None,
) -> None:
    """Run the dashboard until interrupted (what ``rip-dash serve`` calls).

    Parameters
    ----------
    host, port, preset, shared, lab
        See :class:`rip_dash.ui.app.DashApp`.
    workers : int
        Worker processes; above 1 (and not ``shared``), a front on ``host:port`` spreads
        the tabs over them (:mod:`rip_dash.ui.web.pool`). With 1, this process serves.
    class_db : str, optional
        The class database every process writes (default
        :data:`rip_dash.lab.classdb.DEFAULT_CLASS_DB`).
    """
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if workers > 1 and not shared:  # issue 14: the front and its worker processes
        from rip_dash.ui.web.pool import serve_workers

        serve_workers(host=host, port=port, preset=preset, workers=workers, lab=lab, class_db=class_db)
        return
    if threading.current_thread() is threading.main_thread():  # stop cleanly on SIGTERM too
        signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    from rip_dash.ui.app import DashApp, freeze_startup_heap  # viser: only the process that serves the tabs

    app = DashApp(host=host, port=port, preset=preset, shared=shared, lab=lab, class_db=class_db).start()
    freeze_startup_heap()
    print(
        f"rip-dash: open {app.url} in a browser ({'one shared session' if shared else 'one session per tab'})"
    )
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
