"""``rip-dash serve --workers N``: N worker processes behind one :class:`~rip_dash.ui.web.front.Front`.

:func:`serve_workers` starts the workers (``python -m rip_dash.ui.web.worker_process``, each reporting
its internal port), puts the front on the public host and port, and runs until SIGINT or
SIGTERM; then it stops the front and every worker. Each worker watches a pipe from this
process and ends when it closes, so the workers also end if this process is killed.
A worker that dies is logged, its tabs are lost, the others go on, and a new worker takes its
place.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable

from rip_dash.errors import RipDashError
from rip_dash.ui.web.front import Backend, Front

__all__ = ["WorkerError", "WorkerPool", "serve_workers"]

log = logging.getLogger("rip_dash.ui.web")

#: How long a worker may take to report its port [s] (imports, warm-up, viser's start).
START_TIMEOUT = 180.0
#: A worker that dies sooner than this after its start is not restarted [s].
MIN_LIFE = 30.0


class WorkerError(RipDashError):
    """A worker process did not start."""


class WorkerPool:
    """The worker processes, started together and stopped together.

    Parameters
    ----------
    workers : int
        How many (at least 1).
    preset : str
        Plant preset of every new session.
    shared : bool
        One shared session per worker (``--shared`` runs one worker).
    lab : str, optional
        The lab every session starts in (``--lab``).
    on_exit : callable, optional
        Called (on a watcher thread) with a worker's :class:`Backend` when it ends unasked.
    class_db : str, optional
        The class database every worker writes (``--class-db``).
    """

    def __init__(
        self,
        workers: int,
        preset: str = "paper",
        shared: bool = False,
        on_exit: Callable[[Backend], None] | None = None,
        lab: str | None = None,
        class_db: str | None = None,
    ) -> None:
        if workers < 1:
            raise WorkerError(f"--workers must be at least 1, got {workers}")
        self.n = workers
        self.preset = preset
        self.shared = shared
        self.lab = lab
        self.on_exit = on_exit
        self.class_db = class_db
        self.on_restart: Callable[[Backend], None] | None = None  # called with a replacement worker
        self.boot = uuid.uuid4().hex[:12]  # one id for every worker: see rip_dash.ui.web.restart
        self.procs: dict[int, subprocess.Popen[str]] = {}  # pid -> process
        self.stopping = False
        self._count = 0
        self._lock = threading.Lock()

    def _spawn(self) -> subprocess.Popen[str]:
        with self._lock:
            self._count += 1
            name = f"worker {self._count}"
        cmd = [
            sys.executable,
            "-m",
            "rip_dash.ui.web.worker_process",
            "--preset",
            self.preset,
            "--name",
            name,
        ]
        if self.shared:
            cmd.append("--shared")
        if self.lab is not None:
            cmd += ["--lab", os.path.abspath(self.lab) if os.path.exists(self.lab) else self.lab]
        if self.class_db is not None:
            cmd += ["--class-db", self.class_db]
        env = {**os.environ, "RIP_DASH_BOOT": self.boot}
        # a session of its own: Ctrl-C in a terminal reaches only this process, which stops them all
        proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, start_new_session=True
        )
        proc.name = name  # type: ignore[attr-defined]
        with self._lock:
            self.procs[proc.pid] = proc
        return proc

    def _port(self, proc: subprocess.Popen[str]) -> int:
        """Read the worker's stdout until it reports its port (its banner comes first)."""
        assert proc.stdout is not None
        deadline = time.monotonic() + START_TIMEOUT
        for line in proc.stdout:
            if line.startswith("PORT "):
                threading.Thread(target=_drain, args=(proc,), daemon=True).start()
                return int(line.split()[1])
            if time.monotonic() > deadline:
                break
        raise WorkerError(f"{proc.name} did not start (exit code {proc.poll()})")  # type: ignore[attr-defined]

    def start(self) -> list[Backend]:
        """Start every worker (in parallel) and return them as backends, in start order."""
        procs = [self._spawn() for _ in range(self.n)]
        try:
            return [self._backend(p) for p in procs]
        except BaseException:
            self.stop()
            raise

    def _backend(self, proc: subprocess.Popen[str]) -> Backend:
        backend = Backend("127.0.0.1", self._port(proc), name=f"{proc.name} (pid {proc.pid})")  # type: ignore[attr-defined]
        threading.Thread(target=self._watch, args=(proc, backend), daemon=True).start()
        return backend

    def _watch(self, proc: subprocess.Popen[str], backend: Backend) -> None:
        started = time.monotonic()
        code = proc.wait()
        with self._lock:
            self.procs.pop(proc.pid, None)
        if self.stopping:
            return
        log.error("%s ended (exit code %s): its tabs are lost", backend.name, code)
        if self.on_exit is not None:
            self.on_exit(backend)
        if time.monotonic() - started < MIN_LIFE:
            log.error("%s lived under %.0f s: not restarted", backend.name, MIN_LIFE)
            return
        try:
            replacement = self._backend(self._spawn())
        except WorkerError as exc:
            log.error("no replacement: %s", exc)
            return
        log.info("%s replaces it", replacement.name)
        if self.on_restart is not None:
            self.on_restart(replacement)

    def stop(self, timeout: float = 20.0) -> None:
        """Stop every worker: close its pipe, SIGTERM, and SIGKILL what is left after ``timeout``."""
        self.stopping = True
        with self._lock:
            procs = list(self.procs.values())
        for p in procs:
            with contextlib.suppress(OSError):
                if p.stdin is not None:
                    p.stdin.close()
            with contextlib.suppress(OSError):
                p.terminate()
        deadline = time.monotonic() + timeout
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop: killed", p.name)  # type: ignore[attr-defined]
                p.kill()
                p.wait()


def _drain(proc: subprocess.Popen[str]) -> None:
    """Keep reading a worker's stdout, so a print there never blocks it."""
    assert proc.stdout is not None
    for _ in proc.stdout:
        pass


def serve_workers(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset: str = "paper",
    shared: bool = False,
    workers: int = 2,
    lab: str | None = None,
    class_db: str | None = None,
) -> None:
    """Run the front and ``workers`` worker processes until SIGINT or SIGTERM.

    Parameters
    ----------
    host, port
        The public address of the front.
    preset, shared, lab
        See :class:`rip_dash.ui.DashApp`. ``shared`` runs one worker: one shared session.
    workers : int
        Worker processes (at least 1).
    class_db : str, optional
        The class database every worker writes.
    """
    if host not in ("127.0.0.1", "localhost", "::1"):
        log.warning(
            "binding %s: the dashboard is reachable from other machines on this network, "
            "without authentication",
            host,
        )
    pool = WorkerPool(1 if shared else workers, preset=preset, shared=shared, lab=lab, class_db=class_db)
    backends = pool.start()
    try:
        asyncio.run(_run_front(pool, backends, host, port, shared))
    finally:
        pool.stop()


async def _run_front(pool: WorkerPool, backends: list[Backend], host: str, port: int, shared: bool) -> None:
    loop = asyncio.get_running_loop()
    front = await Front(backends, host=host, port=port).start()
    pool.on_exit = lambda b: loop.call_soon_threadsafe(front.mark_dead, b)
    pool.on_restart = lambda b: loop.call_soon_threadsafe(front.backends.append, b)
    stop = asyncio.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    log.info(
        "rip-dash front on %s:%d, %d worker(s): %s",
        host,
        front.port,
        len(backends),
        ", ".join(f"{b.name} on port {b.port}" for b in backends),
    )
    print(
        f"rip-dash: open http://{shown}:{front.port} in a browser "
        f"({'one shared session' if shared else f'one session per tab, {len(backends)} worker processes'})",
        flush=True,
    )
    await stop.wait()
    await front.close()
