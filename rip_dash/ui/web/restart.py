"""The "server restarted" notice: a tab learns that its previous session is gone.

Every session writes :data:`KEY` into its browser's localStorage: the id of the server
process that holds it, ``"<boot>:<pid>"`` (``boot`` is one random id per ``rip-dash serve``,
shared by its worker processes). A new session first reads the key, on a thread of its own
(never in the connect or the first results; a browser that never answers times out
quietly), and shows :data:`NOTICE` when the key names a process whose sessions are gone:
another ``rip-dash serve`` boot (a restart, or another machine behind a load balancer), or a
worker of this boot that is no longer running. Tabs of one browser share localStorage, so a
key naming a live sibling worker is not a restart.
"""

from __future__ import annotations

import logging
import os
import threading
import uuid

import viser

__all__ = ["BOOT_ENV", "KEY", "NOTICE", "previous_gone", "process_id", "watch_restart"]

log = logging.getLogger("rip_dash.ui")

KEY = "rip-dash-server"
BOOT_ENV = "RIP_DASH_BOOT"
NOTICE = (
    "The server restarted: this tab's previous session is gone; the inputs are back at the preset's defaults."
)
_BOOT = os.environ.get(BOOT_ENV) or uuid.uuid4().hex[:12]


def process_id() -> str:
    """This process's id as the key stores it: ``"<boot>:<pid>"``."""
    return f"{os.environ.get(BOOT_ENV) or _BOOT}:{os.getpid()}"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def previous_gone(stored: str | None, mine: str) -> bool:
    """Whether the session that wrote ``stored`` is gone, seen from process ``mine``.

    Parameters
    ----------
    stored : str or None
        The key's value in the browser (None: never written, a first visit).
    mine : str
        :func:`process_id` of this process.
    """
    if not stored or stored == mine:
        return False
    boot, _, pid = stored.partition(":")
    if boot != mine.partition(":")[0]:
        return True
    return not (pid.isdigit() and _running(int(pid)))


def watch_restart(client: viser.ClientHandle, timeout: float = 10.0) -> threading.Thread:
    """Read the key, write this process's id, show the notice if the previous session is gone.

    Parameters
    ----------
    client : viser.ClientHandle
        The tab.
    timeout : float
        How long to wait for the browser's answer [s].
    """

    def run() -> None:
        mine = process_id()
        try:
            stored = client.local_storage.get_item(KEY, timeout=timeout)
        except TimeoutError:  # a client that never answers: write the key all the same
            stored = None
        except RuntimeError:  # the tab left, or its browser blocks localStorage: nothing to do
            return
        try:
            client.local_storage.set_item(KEY, mine)
            if previous_gone(stored, mine):
                client.gui.add_markdown(f"**{NOTICE}**", order=-1.0)
                log.info("client %d: previous session (%s) is gone", client.client_id, stored)
            client.flush()
        except Exception as exc:  # the tab left meanwhile
            log.debug("client %d: restart check: %s", client.client_id, exc)

    thread = threading.Thread(target=run, name="rip-dash-restart-check", daemon=True)
    thread.start()
    return thread
