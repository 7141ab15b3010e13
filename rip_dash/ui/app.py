"""The viser server of the dashboard: one session per browser tab, or one shared.

:class:`DashApp` starts it without blocking, for tests and scripts (``rip-dash serve``
runs it through :func:`rip_dash.ui.launch.serve`)::

    app = DashApp(port=0).start()
    print(app.url)
    ...
    app.stop()
"""

from __future__ import annotations

import gc
import logging
import threading
import time

import viser

from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import warm_up
from rip_dash.ui.lab.lab_panel import LabOptions
from rip_dash.ui.lab.run import LabSource, load_source
from rip_dash.ui.lab.store import Store, open_store
from rip_dash.ui.session import Session
from rip_dash.ui.web import casts, guard, netlog, wire
from rip_dash.ui.web.layout import adapt_to_viewport
from rip_dash.ui.web.restart import watch_restart

__all__ = ["DashApp", "freeze_startup_heap"]

log = logging.getLogger("rip_dash.ui")

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def freeze_startup_heap() -> None:
    """Leave the objects made at start-up out of the garbage collector's passes (``gc.freeze``).

    For a serving process, once its :class:`DashApp` has started: the imports, the
    warm-up and viser's start leave a few hundred thousand objects that live as long as the
    process, and every full collection walked them all again (about 50 ms each in a worker,
    three to four times while a class of 30 connects; issue 14). Objects made later are
    collected as before.
    """
    gc.collect()
    gc.freeze()


class DashApp:
    """The dashboard server.

    Parameters
    ----------
    host : str
        Interface to bind; ``127.0.0.1`` unless another is asked for (then a
        warning is logged: anyone on that network can then use the dashboard).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    preset : str
        Plant preset every new session starts from.
    shared : bool
        One session followed by every tab (for a lecture) instead of one per tab.
    lab : str, optional
        A lab (a shipped lab's name or a file) every session starts in (``serve --lab``).
    class_db : path, optional
        The class database of lab progress (:data:`rip_dash.lab.classdb.DEFAULT_CLASS_DB`
        when None), opened when a lab first starts.

    Raises
    ------
    LabError
        A ``lab`` that is not a valid lab file (``FILE:LINE: what is wrong``).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        preset: str = "paper",
        shared: bool = False,
        lab: str | None = None,
        class_db: str | None = None,
    ) -> None:
        load_preset(preset)  # fail early on an unknown preset
        self.lab: LabSource | None = load_source(lab) if lab is not None else None
        self.class_db = class_db
        self._store: Store | None = None
        self.host = host
        self.requested_port = port
        self.preset = preset
        self.shared = shared
        self.class_db = class_db
        self.server: viser.ViserServer | None = None
        self.sessions: dict[int, Session] = {}
        self.shared_session: Session | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> DashApp:
        """Warm up the simulator, start the server and return self."""
        if self.host not in LOCAL_HOSTS:
            log.warning(
                "binding %s: the dashboard is reachable from other machines on this network, "
                "without authentication",
                self.host,
            )
        t0 = time.perf_counter()
        netlog.install()  # a port probe logs one line, not a traceback
        casts.install()  # issue 14: viser's prop casts without rebuilding type hints per call
        wire.install()  # issue 14: viser's message serialization, plain values taken as they are
        guard.install()  # a client changes only the values of enabled inputs (a lab's locks hold)
        warm_up()
        server = viser.ViserServer(host=self.host, port=self.requested_port, label="rip-dash", verbose=False)
        self.server = server
        server.gui.configure_theme(
            dark_mode=False,
            show_logo=False,
            show_share_button=False,
            brand_color=(37, 99, 235),
            control_width="large",
        )
        server.initial_camera.position = (0.55, -0.62, 0.5)
        server.initial_camera.look_at = (0.05, 0.0, 0.2)
        if self.shared:
            self.shared_session = Session(
                server.gui,
                server.scene,
                preset=self.preset,
                flush=server.flush,
                atomic=server.atomic,
                lab=self._lab_options(),
            )
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        log.info("rip-dash ready at %s (%.1f s)", self.url, time.perf_counter() - t0)
        return self

    def stop(self) -> None:
        """Stop every session and the server."""
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        if self.shared_session is not None:
            sessions.append(self.shared_session)
        for s in sessions:
            s.stop()
        if self.server is not None:
            self.server.stop()
            self.server = None

    # ------------------------------------------------------------------ properties
    @property
    def port(self) -> int:
        """The port actually bound."""
        assert self.server is not None, "start() the app first"
        return self.server.get_port()

    @property
    def url(self) -> str:
        """Address to open in a browser."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"

    def session_for(self, client_id: int) -> Session:
        """The session a client sees."""
        if self.shared_session is not None:
            return self.shared_session
        return self.sessions[client_id]

    def store(self) -> Store:
        """The class database (opened on first use, one per process)."""
        with self._lock:
            if self._store is None:
                self._store = open_store(self.class_db)
            return self._store

    def _lab_options(self) -> LabOptions:
        return LabOptions(start=self.lab, store=self.store, shared=self.shared)

    # ------------------------------------------------------------------ clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        watch_restart(client)  # issue 14: tell a reconnecting tab its session is gone (own thread)
        if self.shared:
            return
        # One batch (issue 14): inside client.atomic() viser queues the page's few hundred
        # messages without waking its event loop for each (a self-pipe write and a window
        # each) and sends them together at the end; the first results follow as before.
        with client.atomic():
            session = Session(
                client.gui,
                client.scene,
                preset=self.preset,
                flush=client.flush,
                atomic=client.atomic,
                lab=self._lab_options(),
            )
            adapt_to_viewport(client, session.view.panel)  # projectors: panels narrow or start minimized
            # listed before the batch is sent: a tab that shows its page has its session listed
            with self._lock:
                self.sessions[client.client_id] = session
        session.lab.attach(client)  # the student key, once a lab runs
        log.info("client %d connected", client.client_id)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.get(client.client_id)
        if session is not None:
            session.stop()  # then it leaves the registry: one no longer listed has stopped
        with self._lock:
            self.sessions.pop(client.client_id, None)
        log.info("client %d disconnected", client.client_id)
