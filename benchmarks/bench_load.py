"""A classroom on one server: N headless clients change ``q22`` and time their results.

No browser: each client speaks viser's websocket protocol (``viser/infra/_infra.py``):
it sends msgpack-encoded messages (``{"type": "GuiUpdateMessage", "uuid": ..., "updates":
{"value": v}}``) and receives frames of

    [8 bytes little-endian: msgpack size][8 bytes: zstd size][zstd(msgpack)][pad][raw buffers]

where the msgpack holds ``{"messages": [...], "timestampSec": perf_counter(), ...}``. A
client finds the ``q22 (α)`` number box by its label in the GUI-create messages and the
gains text as the markdown whose content begins with ``**State feedback**``; nothing
depends on the dashboard's Python classes, so the benchmark survives refactors of
``rip_dash/ui/session.py``.

The server runs in a SEPARATE process (this file with ``--serve``), so its CPU time
(``/proc/PID/stat``) and RSS (``/proc/PID/status``) are its own.

What is measured, per change
----------------------------
* **server latency**: ``timestampSec`` of the first frame that carries this client's new
  gains text, minus the client's ``time.perf_counter()`` just before it sent the change.
  Both are ``CLOCK_MONOTONIC`` on Linux, so they compare across processes. On loopback
  the send takes microseconds, so this is "from the server receiving the change to the
  results being sent"; it excludes the client's own decoding.
* **client latency**: the client's receive time of that frame minus its send time.
* A change whose result was superseded (latest wins: a newer value arrived before the
  worker started) counts as done when the results of a LATER value of the same client
  arrive; that is what the user sees.
* **CPU per change**: the server's user+system CPU time over the run divided by the
  number of changes sent; **RSS** before and after.
* **Nothing lost**: after the last change, each client's final gains text must equal
  :func:`rip_dash.ui.results.texts.gains_markdown` of :func:`rip_dash.design.design_all` on its own
  final values; every gains text a client received must belong to one of its own values
  (the clients' value sets are disjoint), so there is no cross-talk.

``--shared``: the server runs one shared session; viewer 0 changes ``q22`` and the latency
of every viewer to the new gains text is recorded (target p95 <= 300 ms with 30 viewers).

Phases (issue 14)
----------------
1. **Tabs opened at once**: all N clients connect together; each tab's time from its
   connect to its first gains text (p50/p95/max).
2. **Changes**: each client changes q22 ``--rate`` times a second for ``--duration`` s
   (the figures above).
3. **Capacity** (``--capacity S``): ``--capacity-clients`` tabs each send the next value as
   soon as the results of the last one arrive, for S seconds; the changes per second the
   server completes.

``--workers N`` runs ``rip-dash serve --workers N`` (the front of
:mod:`rip_dash.ui.web.front` and N worker processes; also with N = 1) instead of one
:class:`~rip_dash.ui.DashApp`; CPU and RSS then sum the front and its workers, and the
front's own CPU per change is printed.

``--lab-answers`` (issue 15) runs ``rip-dash serve --lab`` itself (:data:`LOAD_LAB`, a fresh
class database, the teacher view, ``--workers N``, default 1): each tab, besides changing
q22, types its name and answers a question every ``--answer-every`` s (the answer box, then
Check, as a browser sends them). Afterwards every answer must be in the class database
exactly once, in the order sent, graded as expected, and the teacher's table (the database's,
the teacher view's JSON and its CSV) must match what the tabs sent (:func:`check_class`).

Usage::

    python benchmarks/bench_load.py --clients 30 [--rate 2] [--duration 60] [--shared]
        [--workers N] [--capacity S] [--capacity-clients 30] [--lab-answers [--answer-every 2]]
        [--json out.json] [--profile out.txt]   # --profile: py-spy samples of the server

Target (issue 7): with 30 clients changing q22 twice a second, p95 <= 250 ms.

Measured 2026-12-14 on the shared 2-core machine (load average 4-8 from other jobs, so the
server got only 0.6-0.9 of a core; latencies at N = 30 varied 30x between repeats of the
SAME code, CPU per result is the steadier figure). "before" is commit 750d29d, "after"
adds the shared run cache (rip_dash.ui.results.state) and the faster GLB trail:

    N   code    median   p95     max     CPU/result  RSS connected -> end
    1   before  13 ms    53 ms   91 ms   15.8 ms     185 -> 187 MB
    1   after   12 ms    42 ms   101 ms  14.9 ms     185 -> 192 MB
    10  before  11 ms    19 ms   185 ms  14.6 ms     223 -> 239 MB
    10  after   11 ms    73 ms   379 ms  12.4 ms     220 -> 233 MB
    30  before  1369 ms  3118 ms 5192 ms 17.3 ms     268 -> 327 MB   (2272 of 3600 changes got results)
    30  after   45 ms    778 ms  1556 ms 12.1 ms     262 -> 287 MB   (3572 of 3600)
    30  before  36 ms    2434 ms 6543 ms ~15 ms      278 -> 331 MB   (repeat)
    30  after   776 ms   3024 ms 4870 ms 15.4 ms     258 -> 301 MB   (repeat, 2748 of 3600)
    30  shared  25 ms    73 ms   177 ms  1.1 ms/viewer              (one change to 30 viewers)

Measured 2026-12-21 (issue 14) on the same machine, other engineers' jobs running (1-minute
load average in brackets); "w2" is ``--workers 2`` (the front and two workers), "one" the
single process that ``--workers 1`` runs:

    N   server  first results p95   changes median / p95      capacity (30 tabs, closed loop)
    30  w2      1.56-2.43 s (5-9)   8-21 / 19-321 ms (5-9)    w2 131.8 vs w1 81.9 /s (4-6): 1.61x
    30  one     2.29-6.80 s (3-14)  9-2070 / 200-3133 ms      w2 164.8 vs w1 75.0 /s (3-4): 2.20x
    60  w2      3.67 s (7)          471 / 1053 ms (7)         front: 0.16-0.52 ms CPU a change
    60  one     5.89 s (6)          1073 / 1615 ms (6)        (2-4 % of the workers' CPU)
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import websockets
import zstandard

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout, not an installed copy

GAINS_PREFIX = "**State feedback**"
Q22_LABEL = "q22 (α)"

#: The first message a browser sends: viser counts a client as connected at its first camera report.
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [0.5, -0.5, 0.5],
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": [0.0, 0.0, 0.2],
    "up_direction": [0.0, 0.0, 1.0],
}


# --------------------------------------------------------------------------- protocol
def decode_frame(raw: bytes) -> tuple[list[dict[str, Any]], float, int]:
    """Messages, server ``timestampSec`` and the size of raw buffers of one viser frame."""
    size = int.from_bytes(raw[:8], "little")
    zsize = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + zsize], max_output_size=size)
    payload = msgspec.msgpack.decode(inner)
    return payload["messages"], float(payload["timestampSec"]), sum(payload["binaryBufferLengths"])


def encode(message: dict[str, Any]) -> bytes:
    """One client-to-server message, as a browser sends it."""
    return msgspec.msgpack.encode(message)


def gui_update(uuid: str, **updates: Any) -> bytes:
    """A ``GuiUpdateMessage``: what a browser sends when a widget changes."""
    return encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})


@dataclass
class Received:
    """One gains text as it arrived."""

    text: str
    server_ts: float  # the frame's timestampSec (server perf_counter when serialised) [s]
    recv_ts: float  # client perf_counter on receipt [s]


@dataclass
class ViserClient:
    """A headless viser client: connects, learns the widgets, records every gains text.

    Use inside a running asyncio loop: ``await c.connect()``, ``await c.send(...)``,
    ``await c.close()``. ``labels`` maps a widget label to its uuid; ``gains`` lists
    every gains text received, oldest first.
    """

    url: str
    labels: dict[str, str] = field(default_factory=dict)
    markdown: dict[str, str] = field(default_factory=dict)  # uuid -> latest content
    gains: list[Received] = field(default_factory=list)
    frames: int = 0
    bytes_in: int = 0
    closed: bool = False
    close_code: int | None = None
    on_gains: Callable[[Received], None] | None = None
    storage: dict[str, str] = field(default_factory=dict)  # the browser's localStorage
    answer_storage: bool = True  # answer localStorage reads, as a browser does
    headers: dict[str, str] = field(default_factory=dict)  # e.g. a Cookie, as a browser sends it
    storage_sets: int = 0  # localStorage writes received on this connection
    storage_reads: list[str] = field(default_factory=list)  # the keys of the localStorage reads answered
    ws: Any = None
    _reader: asyncio.Task | None = None
    _replies: set[asyncio.Future] = field(default_factory=set)

    async def connect(self, timeout: float = 30.0) -> ViserClient:
        import viser

        self.ws = await websockets.connect(
            self.url.replace("http", "ws", 1),
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            compression=None,
            open_timeout=timeout,
            additional_headers=self.headers or None,
        )
        self._reader = asyncio.ensure_future(self._read())
        await self.ws.send(encode(CAMERA))  # viser counts a client as connected at its first camera
        return self

    async def _read(self) -> None:
        try:
            async for raw in self.ws:
                now = time.perf_counter()
                self.frames += 1
                self.bytes_in += len(raw)
                messages, server_ts, _ = decode_frame(raw)
                for m in messages:
                    self._handle(m, server_ts, now)
        except websockets.ConnectionClosed as exc:
            self.close_code = exc.rcvd.code if exc.rcvd is not None else None
        finally:
            self.closed = True

    def _handle(self, m: dict[str, Any], server_ts: float, now: float) -> None:
        kind = m.get("type")
        if kind == "LocalStorageSetItemMessage":
            self.storage[m["key"]] = m["value"]
            self.storage_sets += 1
        elif kind == "LocalStorageGetItemRequestMessage" and self.answer_storage:
            reply = {"type": "LocalStorageGetItemResponseMessage", "request_uuid": m["request_uuid"]}
            reply.update(value=self.storage.get(m["key"]), error=None)
            self.storage_reads.append(m["key"])
            self._replies.add(task := asyncio.ensure_future(self.ws.send(encode(reply))))
            task.add_done_callback(self._replies.discard)
        if kind == "GuiRemoveMessage":  # a rebuilt widget (the Lab panel's step) comes back anew
            for label in [k for k, v in self.labels.items() if v == m.get("uuid")]:
                del self.labels[label]
        props = m.get("props")
        if isinstance(props, dict):  # a GUI-create message
            label = props.get("label")
            if isinstance(label, str) and "uuid" in m:
                self.labels.setdefault(label, m["uuid"])
            if "_markdown" in props:
                self._markdown(m["uuid"], props["_markdown"], server_ts, now)
        elif kind == "GuiUpdateMessage" and "_markdown" in m.get("updates", {}):
            self._markdown(m["uuid"], m["updates"]["_markdown"], server_ts, now)

    def _markdown(self, uuid: str, text: str, server_ts: float, now: float) -> None:
        self.markdown[uuid] = text
        if text.startswith(GAINS_PREFIX):
            rec = Received(text, server_ts, now)
            self.gains.append(rec)
            if self.on_gains is not None:
                self.on_gains(rec)

    async def wait_for(self, pred: Callable[[], bool], timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            if self.closed:
                return bool(pred())
            await asyncio.sleep(0.01)
        return bool(pred())

    async def ready(self, timeout: float = 60.0) -> bool:
        """Wait until the q22 box is known and the first gains text arrived."""
        return await self.wait_for(lambda: Q22_LABEL in self.labels and bool(self.gains), timeout)

    async def send(self, payload: bytes | str) -> None:
        await self.ws.send(payload)

    async def uuid(self, label: str, timeout: float = 30.0) -> str:
        """The uuid of the widget ``label``, once its message has arrived (a tab's widgets are
        not all known when its first results are: viser sends them in windows)."""
        if not await self.wait_for(lambda: label in self.labels, timeout):
            raise KeyError(f"no widget labelled {label!r} within {timeout:g} s")
        return self.labels[label]

    async def set_value(self, label: str, value: Any) -> float:
        """Send a new value for the widget ``label``; returns the send time (perf_counter)."""
        uuid = await self.uuid(label)
        t = time.perf_counter()
        await self.ws.send(gui_update(uuid, value=value))
        return t

    async def close(self) -> None:
        if self.ws is not None:
            with contextlib.suppress(Exception):
                await self.ws.close()
        if self._reader is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._reader, 5.0)


# --------------------------------------------------------------------------- server
def _proc_stat(pid: int) -> tuple[float, int, int]:
    """(user+system CPU [s], RSS [bytes], thread count) of a process, from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    threads = int(fields[17])
    rss = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) * 1024
    return cpu, rss, threads


def _children(pid: int) -> list[int]:
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    return out


def tree_usage(pid: int) -> tuple[float, int, int]:
    """(CPU time [s], RSS [bytes], threads) of process ``pid`` with its live children."""
    cpu, rss, threads = _proc_stat(pid)
    for child in _children(pid):
        with contextlib.suppress(OSError):
            c_cpu, c_rss, _ = _proc_stat(child)
            cpu, rss = cpu + c_cpu, rss + c_rss
    return cpu, rss, threads


class ServerProcess:
    """The dashboard in its own process (``python bench_load.py --serve``).

    The child prints ``READY <port>`` and then, every ``stats_period`` seconds, one JSON
    line ``{"sessions": n, "threads": n, "rss": bytes}`` (read by :meth:`stats`): the
    number of live per-tab sessions is what :class:`rip_dash.ui.DashApp` offers in
    ``app.sessions``.
    """

    def __init__(
        self,
        shared: bool = False,
        stats_period: float = 1.0,
        log: Path | None = None,
        prototypes: list[str] | None = None,
        workers: int | None = None,
    ) -> None:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--serve", "--stats-period", str(stats_period)]
        if shared:
            cmd.append("--shared")
        if workers is not None:  # the front and N worker processes (rip-dash serve --workers N)
            cmd += ["--workers", str(workers)]
        self.workers = workers
        if prototypes:
            cmd += ["--prototype", ",".join(prototypes)]
        self.log_path = log
        self._log = open(log, "w") if log is not None else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=self._log, text=True, cwd=str(ROOT), bufsize=1
        )
        self.pid = self.proc.pid
        self.latest: dict[str, Any] = {}
        self.history: list[tuple[float, dict[str, Any]]] = []
        line = ""
        while not line.startswith(("READY", "rip-dash: open")):  # viser prints a banner first
            line = self.proc.stdout.readline()
            if not line:
                self.proc.kill()
                raise RuntimeError("the server did not start (see its log)")
        self.port = int(line.split()[1] if line.startswith("READY") else line.split()[2].rsplit(":", 1)[1])
        self.url = f"http://127.0.0.1:{self.port}"
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with contextlib.suppress(ValueError):
                data = json.loads(line)
                self.latest = data
                self.history.append((time.monotonic(), data))

    def usage(self) -> tuple[float, int, int]:
        """(CPU time [s], RSS [bytes], threads) of the server now; CPU time and RSS include
        its live child processes (worker processes, if it has any)."""
        return tree_usage(self.pid)

    def children(self) -> list[int]:
        """Process ids of the server's child processes (with workers: the workers)."""
        return _children(self.pid)

    def own_cpu(self) -> float:
        """CPU time of the server's own process [s] (with workers: the front's)."""
        return _proc_stat(self.pid)[0]

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        if self._log is not subprocess.DEVNULL:
            self._log.close()


class ServeCommand:
    """``rip-dash serve ARGS`` as a user runs it (``python -m rip_dash serve``), in its own process.

    :attr:`url` is read from the line it prints (and :attr:`teacher_url`, the teacher view's,
    when it starts one); :meth:`stop` sends SIGTERM (as a service manager does) and waits.
    """

    def __init__(self, *args: str, log: Path | None = None) -> None:
        self._log = open(log, "w") if log is not None else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rip_dash", "serve", *args],
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            cwd=str(ROOT),
        )
        self.pid = self.proc.pid
        assert self.proc.stdout is not None
        self.teacher_url: str | None = None  # printed before the dashboard's address
        for line in self.proc.stdout:
            if line.startswith("rip-dash: teacher view at "):
                self.teacher_url = line.split()[4]
            if line.startswith("rip-dash: open "):
                self.url = line.split()[2]
                break
        else:
            raise RuntimeError(f"rip-dash serve {' '.join(args)} did not start (exit {self.proc.wait()})")
        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()

    def children(self) -> list[int]:
        """Process ids of its child processes (its workers)."""
        return _children(self.pid)

    def stop(self, timeout: float = 30.0) -> int:
        """SIGTERM, wait (SIGKILL after ``timeout``); the exit code."""
        self.proc.terminate()
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        if self._log is not subprocess.DEVNULL:
            self._log.close()
        return code


def _apply_prototypes(names: list[str]) -> None:
    """Measurement-only patches of the server process, to size session-level changes.

    ``icons``: cache viser's icon lookup (it re-opens a 1.9 MB zip per icon);
    ``switch``: ``sys.setswitchinterval(0.5 ms)`` (default 5 ms), so the event loop's
    thread waits less for the GIL behind the session workers; ``stock``: viser's own prop
    casts, type hints and icon reads (:mod:`rip_dash.ui.web.casts` not installed), the
    baseline of those cuts. None of these is in the
    package. (Earlier prototypes, now adopted or measured and rejected as the README
    says: computing in worker processes, a PID cache, skipping the detail views.)
    """
    import functools

    if "stock" in names:  # the baseline of rip_dash.ui.web.casts
        from rip_dash.ui.web import casts

        casts.install = lambda: False
    if "switch" in names:  # hand the GIL over every 0.5 ms instead of 5 ms
        sys.setswitchinterval(0.0005)
    if "icons" in names:
        import viser._gui_api as gui_api
        import viser._gui_handles as gui_handles

        cached = functools.lru_cache(maxsize=None)(gui_handles.svg_from_icon)
        gui_api.svg_from_icon = gui_handles.svg_from_icon = cached


def _serve_workers_child(workers: int, shared: bool) -> None:
    """``rip-dash serve --workers N`` on a free port (the front, always, also for N = 1)."""
    import logging

    from rip_dash.ui.web.pool import serve_workers

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    serve_workers(port=0, workers=workers, shared=shared)


def _serve_child(shared: bool, stats_period: float, prototypes: list[str] | None = None) -> None:
    import gc
    import logging

    _apply_prototypes(prototypes or [])
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    import weakref

    from rip_dash.ui import DashApp
    from rip_dash.ui.app import freeze_startup_heap
    from rip_dash.ui.session import Session

    # Count Session objects through weak references. (Not gc.get_objects(): it hands out
    # tuples other threads are still building, and CPython then fails in _PyTuple_Resize
    # with "SystemError: bad argument to internal function".)
    alive: weakref.WeakSet[Session] = weakref.WeakSet()
    init = Session.__init__

    def tracked_init(self: Session, *args: Any, **kwargs: Any) -> None:
        alive.add(self)
        init(self, *args, **kwargs)

    Session.__init__ = tracked_init  # type: ignore[method-assign]
    app = DashApp(port=0, shared=shared).start()
    freeze_startup_heap()  # as rip-dash serve does
    print(f"READY {app.port}", flush=True)
    try:
        while True:
            time.sleep(stats_period)
            _, rss, threads = _proc_stat(os.getpid())
            names = [t.name for t in threading.enumerate()]
            stats = {
                "sessions": len(app.sessions),  # DashApp's registry of per-tab sessions
                "threads": len(names),
                "os_threads": threads,
                "session_threads": sum(n.startswith("rip-dash") for n in names),
                "pool_threads": sum(n.startswith("ThreadPoolExecutor") for n in names),
                "thread_names": sorted({n.rstrip("0123456789_") for n in names}),
                "rss": rss,
            }
            if stats_period >= 2.0:  # a full collection: only when sampling slowly
                gc.collect()
                stats["live_sessions"] = len(alive)
            print(json.dumps(stats), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


# --------------------------------------------------------------------------- expected results
def expected_gains(q22_values: list[float]) -> dict[str, float]:
    """Gains text of a fresh design for each q22 (all other values at their defaults)."""
    from rip_dash.design import design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.ui.panel.values import default_values, specs_from_values
    from rip_dash.ui.results.texts import gains_markdown

    base = load_preset("paper")
    out: dict[str, float] = {}
    for v in q22_values:
        values = default_values(base)
        values["q22"] = v
        params, design, _ = specs_from_values(values, base)
        text = gains_markdown(design_all(params, design))
        if text in out:
            raise RuntimeError(f"q22 = {v} and {out[text]} give the same gains text")
        out[text] = v
    return out


def client_values(c: int, m: int) -> list[float]:
    """The ``m`` q22 values client ``c`` sends, each once (disjoint between clients, never 1.0).

    No value repeats, so no cache in the server can answer a change from an earlier one.
    """
    if m > 150:
        raise ValueError("at most 150 values per client (they must not overlap the next client's)")
    return [round(2.0 + 15.0 * c + 0.1 * j, 4) for j in range(m)]


# --------------------------------------------------------------------------- the benchmark
@dataclass
class Change:
    value: float
    sent: float
    server_latency: float | None = None
    client_latency: float | None = None


def _resolve(changes: list[Change], rec: Received, value: float) -> None:
    """Mark every pending change up to the latest send of ``value`` as done by ``rec``."""
    last = max(
        (i for i, ch in enumerate(changes) if ch.value == value and ch.sent <= rec.recv_ts), default=-1
    )
    for ch in changes[: last + 1]:
        if ch.server_latency is None:
            ch.server_latency = rec.server_ts - ch.sent
            ch.client_latency = rec.recv_ts - ch.sent


async def open_tabs(
    url: str, clients: int, timeout: float = 120.0, storages: list[dict[str, str]] | None = None
) -> tuple[list[ViserClient], list[float]]:
    """Open ``clients`` tabs at once (``storages``: each one's localStorage before it opens);
    each tab's time from its connect to its first results [s]."""
    conns = [ViserClient(url, storage=dict(storages[k]) if storages else {}) for k in range(clients)]

    async def one(c: ViserClient) -> float:
        t0 = time.perf_counter()
        await c.connect(timeout=timeout)
        if not await c.ready(timeout):
            raise RuntimeError("a client never got its widgets and first results")
        return time.perf_counter() - t0

    first = await asyncio.gather(*(one(c) for c in conns))
    return conns, list(first)


async def run_capacity(
    url: str, clients: int, duration: float, values_per_client: int = 150
) -> dict[str, Any]:
    """Saturation: each of ``clients`` tabs sends its next q22 as soon as the results of its
    last one arrive, for ``duration`` s; returns the changes per second completed."""
    expected = [
        {v: t for t, v in expected_gains(client_values(c, values_per_client)).items()} for c in range(clients)
    ]
    conns, _ = await open_tabs(url, clients)
    await asyncio.sleep(2.0)  # let the tabs' own first work settle
    done = [0] * clients
    latencies: list[float] = []
    stop_at = time.perf_counter() + duration

    async def drive(k: int) -> None:
        values = client_values(k, values_per_client)
        i = 0
        while time.perf_counter() < stop_at:
            v = values[i % len(values)]
            i += 1
            sent = await conns[k].set_value(Q22_LABEL, str(v))
            want = expected[k][v]
            if not await conns[k].wait_for(lambda want=want: conns[k].gains[-1].text == want, 30.0):
                raise RuntimeError(f"client {k}: no results for q22 = {v}")
            latencies.append(conns[k].gains[-1].recv_ts - sent)
            done[k] += 1

    t0 = time.perf_counter()
    await asyncio.gather(*(drive(k) for k in range(clients)))
    wall = time.perf_counter() - t0
    await asyncio.gather(*(c.close() for c in conns))
    return {"clients": clients, "changes": sum(done), "per_s": sum(done) / wall, "latency": latencies}


async def run_load(
    url: str,
    clients: int,
    rate: float,
    duration: float,
    shared: bool = False,
    settle: float = 10.0,
    values_per_client: int | None = None,
    usage: Callable[[], tuple[float, int, int]] | None = None,
    own_cpu: Callable[[], float] | None = None,
    storages: list[dict[str, str]] | None = None,
    during: Callable[[list[ViserClient]], Awaitable[Any]] | None = None,
) -> dict[str, Any]:
    """Connect ``clients``, change q22 at ``rate`` per client for ``duration`` s; see the module doc.

    ``storages``: each tab's localStorage; ``during(conns)`` runs next to the changes (the
    lab answers of :func:`answer_lab`), its result returned as ``"during"``."""
    senders = 1 if shared else clients
    period = 1.0 / rate
    n_changes = max(1, round(duration * rate))
    values_per_client = values_per_client or min(n_changes, 150)
    by_text: dict[str, tuple[int, float]] = {}
    for c in range(senders):
        for text, v in expected_gains(client_values(c, values_per_client)).items():
            by_text[text] = (c, v)
    # the gains of the starting q22: a tab may see them again while it is being synced (not cross-talk)
    from rip_dash.ui.panel.values import default_values

    initial = set(expected_gains([float(default_values()["q22"])]))
    conns, first = await open_tabs(url, clients, storages=storages)
    start_counts = [len(c.gains) for c in conns]
    changes: list[list[Change]] = [[] for _ in range(clients)]  # per receiving client
    crosstalk: list[str] = []

    def listener(k: int) -> Callable[[Received], None]:
        def on_gains(rec: Received) -> None:
            owner = by_text.get(rec.text)
            if owner is None and rec.text in initial:
                return
            if owner is None:
                crosstalk.append(f"client {k}: unexpected gains text")
                return
            c, v = owner
            if not shared and c != k:
                crosstalk.append(f"client {k} received the gains of client {c}'s q22 = {v}")
                return
            _resolve(changes[k], rec, v)

        return on_gains

    for k, c in enumerate(conns):
        c.on_gains = listener(k)

    async def drive(k: int) -> None:
        values = client_values(k, values_per_client)
        await asyncio.sleep(period * k / senders)  # spread the clients over one period
        t0 = time.perf_counter()
        for i in range(n_changes):
            v = values[i % len(values)]
            sent = await conns[k].set_value(Q22_LABEL, str(v))  # a text box: the browser sends text
            targets = range(clients) if shared else (k,)
            for j in targets:
                changes[j].append(Change(v, sent))
            await asyncio.sleep(max(0.0, t0 + (i + 1) * period - time.perf_counter()))

    use0 = usage() if usage is not None else (0.0, 0, 0)
    own0 = own_cpu() if own_cpu is not None else 0.0
    wall0 = time.perf_counter()
    beside = asyncio.ensure_future(during(conns)) if during is not None else None
    await asyncio.gather(*(drive(k) for k in range(senders)))
    wall = time.perf_counter() - wall0
    during_result = await beside if beside is not None else None
    # wait until every client shows the results of its own final value (nothing lost)
    finals = [changes[k][-1].value for k in range(clients)]
    expected_final = {v: t for t, (_, v) in by_text.items()}
    done = await asyncio.gather(
        *(
            c.wait_for(lambda c=c, v=v: bool(c.gains) and c.gains[-1].text == expected_final[v], settle)
            for c, v in zip(conns, finals, strict=True)
        )
    )
    await asyncio.sleep(0.5)  # anything still in flight would show up as a changed last text
    use1 = usage() if usage is not None else (0.0, 0, 0)
    own1 = own_cpu() if own_cpu is not None else 0.0
    lost = [k for k, c in enumerate(conns) if not c.gains or c.gains[-1].text != expected_final[finals[k]]]
    closed = [k for k, c in enumerate(conns) if c.closed]
    received = sum(len(c.gains) - s for c, s in zip(conns, start_counts, strict=True))
    bytes_in = sum(c.bytes_in for c in conns)
    await asyncio.gather(*(c.close() for c in conns))
    all_changes = [ch for per in changes for ch in per]
    return {
        "clients": clients,
        "shared": shared,
        "first_results": first,
        "rate": rate,
        "duration": wall,
        "changes_sent": senders * n_changes,
        "gains_updates_received": received,
        "server_latency": [ch.server_latency for ch in all_changes],
        "client_latency": [ch.client_latency for ch in all_changes],
        "unresolved": sum(ch.server_latency is None for ch in all_changes),
        "lost": lost,
        "settled": all(done),
        "crosstalk": crosstalk[:10],
        "crosstalk_count": len(crosstalk),
        "closed": closed,
        "bytes_in_per_client_per_s": bytes_in / clients / wall,
        "server_cpu_s": use1[0] - use0[0],
        "own_cpu_s": own1 - own0,  # the server's own process: with workers, the front
        "cpu_share": (use1[0] - use0[0]) / (time.perf_counter() - wall0),
        "rss_start_mb": use0[1] / 2**20,
        "rss_end_mb": use1[1] / 2**20,
        "threads_loaded": use1[2],
        "during": during_result,
    }


def summary(values: list[float | None]) -> dict[str, float]:
    """Median, p95 and max in ms of the resolved latencies."""
    xs = sorted(1e3 * v for v in values if v is not None)
    if not xs:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan"), "n": 0}
    p95 = xs[min(len(xs) - 1, max(0, round(0.95 * len(xs)) - 1))]
    return {"median": statistics.median(xs), "p95": p95, "max": xs[-1], "n": len(xs)}


def run_once(
    clients: int,
    rate: float,
    duration: float,
    shared: bool = False,
    profile: Path | None = None,
    log: Path | None = None,
    prototypes: list[str] | None = None,
    workers: int | None = None,
    capacity: float = 0.0,
    capacity_clients: int = 30,
) -> dict[str, Any]:
    """Start a server process, run the load against it, return figures (see the module doc)."""
    server = ServerProcess(shared=shared, log=log, prototypes=prototypes, workers=workers)
    spy = None
    try:
        time.sleep(1.0)
        cpu0, rss0, thr0 = server.usage()
        if profile is not None:
            spy = subprocess.Popen(
                [
                    *("py-spy", "record", "-p", str(server.pid), "-f", "raw", "-o", str(profile)),
                    *("-r", "200", "--gil", "--nonblocking", "-d", str(int(duration + 15))),
                    *(("--subprocesses",) if workers is not None else ()),  # the front and its workers
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        res = asyncio.run(
            run_load(
                server.url, clients, rate, duration, shared=shared, usage=server.usage, own_cpu=server.own_cpu
            )
        )
        time.sleep(1.0)
        cpu1, rss1, thr1 = server.usage()
        res["load_average"] = os.getloadavg()
        if capacity > 0:
            time.sleep(2.0)
            res["capacity"] = asyncio.run(run_capacity(server.url, capacity_clients, capacity))
            res["capacity"]["load_average"] = os.getloadavg()
    finally:
        if spy is not None:
            spy.send_signal(2)  # SIGINT: py-spy writes what it has
            with contextlib.suppress(subprocess.TimeoutExpired):
                spy.wait(30)
        server.stop()
    _figures(res, (cpu0, rss0, thr0), (cpu1, rss1, thr1), workers)
    return res


def _figures(
    res: dict[str, Any], before: tuple[float, int, int], after: tuple[float, int, int], workers: int | None
) -> None:
    """Add the per-change CPU and the idle/closed RSS to a :func:`run_load` result."""
    (cpu0, rss0, thr0), (cpu1, rss1, thr1) = before, after
    res.update(
        cpu_ms_per_change=1e3 * res["server_cpu_s"] / res["changes_sent"],
        cpu_ms_per_result=1e3 * res["server_cpu_s"] / max(1, res["gains_updates_received"]),
        own_cpu_ms_per_change=1e3 * res["own_cpu_s"] / res["changes_sent"],
        workers=workers,
        connect_cpu_s=cpu1 - cpu0 - res["server_cpu_s"],
        rss_before_mb=rss0 / 2**20,
        rss_after_mb=rss1 / 2**20,
        threads_before=thr0,
        threads_after=thr1,
    )


# --------------------------------------------------------------------------- lab answers (issue 15)
#: The lab of ``--lab-answers``: one step with no ``set`` (the inputs stay the preset's, so the
#: q22 changes keep their expected gains), a number and a text question, nothing locked.
LOAD_LAB = """\
title = "Load test: answers while q22 changes"
preset = "paper"

[[step]]
title = "Answer while you change q22"
text = "Type the answers; change q22 as you like."

[[step.question]]
id = "two"
ask = "What is 1 + 1?"
kind = "number"
answer = "1 + 1"
tolerance = 0.01

[[step.question]]
id = "word"
ask = "Which design minimises a quadratic cost?"
kind = "text"
answer = "LQR"
"""
#: Each question's answer box label in the Lab panel (rip_dash.ui.lab.text.answer_label: its
#: place in the step, ``Answer 1``, ``Answer 2``) and the right answer.
LAB_BOXES = {"two": "Answer 1", "word": "Answer 2"}
LAB_RIGHT = {"two": "2", "word": "LQR"}
#: The browser's localStorage key of its student key (rip_dash.ui.lab.lab_panel.STUDENT_KEY).
STUDENT_KEY = "rip-dash-student"
_WRONG = ("{k}-{i}", "NaN", "1e309", "<script>alert({k})</script>", "{k}.{i} & <b>more</b>")


def student_name(k: int) -> str:
    """The name client ``k`` types (markup in it, to be shown escaped)."""
    return f"Student {k:02d} <b>&amp;</b>"


def answer_plan(k: int, n: int) -> list[tuple[str, str]]:
    """Client ``k``'s ``n`` answers, (question id, text) in order: every third right."""
    out = []
    for i in range(n):
        qid = ("two", "word")[i % 2]
        wrong = _WRONG[(i // 2 + k) % len(_WRONG)].format(k=k, i=i)
        out.append((qid, LAB_RIGHT[qid] if (i + k) % 3 == 0 else wrong))
    return out


async def answer_lab(
    conns: list[ViserClient], n: int, every: float, db_path: Path, lab: str
) -> dict[str, Any]:
    """Each tab types its name, then answers ``n`` questions, one every ``every`` s (typing
    in the answer box and pressing Check, as a browser sends them); what each one sent."""
    from rip_dash.lab.classdb import ClassDB

    db = ClassDB(db_path)  # read only, to know that a tab's name has arrived

    async def join(k: int, c: ViserClient) -> None:
        if not await c.wait_for(lambda: STUDENT_KEY in c.storage_reads, 60.0):
            raise RuntimeError(f"client {k}: the Lab panel never read its student key")
        key = c.storage[STUDENT_KEY]
        for attempt in range(5):  # the key is bound just after the read: retry the name a few times
            await asyncio.sleep(0.5)
            await c.set_value("your name", student_name(k) + " " * attempt)
            for _ in range(20):
                p = await asyncio.to_thread(db.progress, lab, key)
                if p is not None and p.name == student_name(k):
                    return
                await asyncio.sleep(0.1)
        raise RuntimeError(f"client {k}: its name never reached the class database")

    async def one(k: int) -> tuple[list[tuple[str, str]], list[float]]:
        c = conns[k]
        await join(k, c)
        await asyncio.sleep(every * k / len(conns))  # spread the clients over one period
        sent: list[tuple[str, str]] = []
        clicks: list[float] = []  # time.time() of each Check (the server stamps its rows so)
        t0 = time.perf_counter()
        for i, (qid, given) in enumerate(answer_plan(k, n)):
            await c.set_value(LAB_BOXES[qid], given)
            clicks.append(time.time())
            check = f"Check {LAB_BOXES[qid].lower()}"
            await c.set_value(check, True)  # a button: value true, as viser's client
            sent.append((qid, given))
            await asyncio.sleep(max(0.0, t0 + (i + 1) * every - time.perf_counter()))
        key, deadline = c.storage[STUDENT_KEY], time.monotonic() + 30.0  # the tab stays open until
        while len(await asyncio.to_thread(db.attempts, lab, key)) < n and time.monotonic() < deadline:
            await asyncio.sleep(0.2)  # its last Check is stored
        return sent, clicks

    t0 = time.perf_counter()
    done = await asyncio.gather(*(one(k) for k in range(len(conns))))
    return {
        "sent": [[list(x) for x in sent] for sent, _ in done],
        "clicks": [clicks for _, clicks in done],
        "wall": time.perf_counter() - t0,
    }


async def poll_teacher(teacher_url: str, lab: str, duration: float, every: float = 2.0) -> list[float]:
    """The teacher's page meanwhile: ``table.json`` every ``every`` s for ``duration`` s, as
    its script fetches it; each fetch's time [s]."""
    import urllib.request

    def fetch() -> float:
        t = time.perf_counter()
        with urllib.request.urlopen(f"{teacher_url}table.json?lab={lab}", timeout=30) as r:
            json.loads(r.read())
        return time.perf_counter() - t

    out: list[float] = []
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < duration:
        out.append(await asyncio.to_thread(fetch))
        await asyncio.sleep(max(0.0, every - out[-1]))
    return out


def stored_latency(db_path: Path, lab: str, keys: list[str], clicks: list[list[float]]) -> list[float]:
    """Each answer's time from its Check to its row in the class database [s] (the n-th row of
    a tab against its n-th Check; both times are time.time() on this machine)."""
    import sqlite3

    out: list[float] = []
    with contextlib.closing(sqlite3.connect(db_path)) as conn:
        for key, mine in zip(keys, clicks, strict=True):
            rows = conn.execute(
                "SELECT at FROM answers WHERE lab = ? AND student = ? ORDER BY id", (lab, key)
            ).fetchall()
            out += [at - click for (at,), click in zip(rows, mine, strict=False)]
    return out


def _expected_rows(sent: list[tuple[str, str]]) -> tuple[dict[str, tuple[str, bool, int]], int]:
    """question -> (last given, correct, tries), and the score, of one client's answers."""
    out: dict[str, tuple[str, bool, int]] = {}
    for qid, given in sent:
        tries = out[qid][2] + 1 if qid in out else 1
        out[qid] = (given, given == LAB_RIGHT[qid], tries)
    return out, sum(v[1] for v in out.values())


def check_class(
    db_path: Path, lab: str, lab_file: Path, teacher_url: str, sent: list[list[list[str]]], keys: list[str]
) -> dict[str, Any]:
    """Every answer stored exactly once, and the teacher's table (from the database and from
    the teacher view's JSON and CSV) as the clients sent it; the problems found."""
    import urllib.request

    from rip_dash.lab.classdb import ClassDB, clean_name
    from rip_dash.lab.classview import class_table, table_csv
    from rip_dash.lab.model import load_lab

    db = ClassDB(db_path)
    total = sum(len(s) for s in sent)
    deadline = time.monotonic() + 30.0
    while db.count_answers(lab) < total and time.monotonic() < deadline:  # the last Check in flight
        time.sleep(0.2)
    problems: list[str] = []
    rows = {r.student: r for r in db.table(lab)}
    with urllib.request.urlopen(f"{teacher_url}table.json?lab={lab}", timeout=30) as r:
        http_rows = {row["name"]: row for row in json.loads(r.read())["rows"]}
    with urllib.request.urlopen(f"{teacher_url}results.csv?lab={lab}", timeout=30) as r:
        csv_ok = r.read().decode() == table_csv(class_table(db, lab, load_lab(str(lab_file))))
    for k, (key, mine) in enumerate(zip(keys, sent, strict=True)):
        tries = db.attempts(lab, key)
        stored_k, sent_k = [(q, g) for _, q, g, _ in tries], [tuple(x) for x in mine]
        if stored_k != sent_k:
            i = next(
                (i for i, (a, b) in enumerate(zip(stored_k, sent_k, strict=False)) if a != b),
                min(len(stored_k), len(sent_k)),
            )
            problems.append(
                f"client {k}: {len(tries)} answers stored for {len(mine)} sent; the first difference,"
                f" answer {i}: stored {stored_k[i] if i < len(stored_k) else None},"
                f" sent {sent_k[i] if i < len(sent_k) else None}"
            )
        if len({a for a, *_ in tries}) != len(tries):
            problems.append(f"client {k}: an attempt stored twice")
        if any(c != (g == LAB_RIGHT[q]) for _, q, g, c in tries):
            problems.append(f"client {k}: an answer graded wrongly")
        want, score = _expected_rows([(q, g) for q, g in mine])
        row, name = rows.get(key), clean_name(student_name(k))
        got = None if row is None else {q: (a.given, a.correct, a.tries) for q, a in row.answers.items()}
        if row is None or row.name != name or row.score != score or got != want or row.step != 0:
            problems.append(f"client {k}: the database's row differs from what it sent")
        h = http_rows.get(name)
        got_h = (
            None
            if h is None
            else {q: (a["given"], a["correct"], a["tries"]) for q, a in h["answers"].items()}
        )
        if h is None or h["score"] != score or got_h != want or h["step"] != 0:
            problems.append(f"client {k}: the teacher view's row differs from what it sent")
    if len(rows) != len(keys) or len(http_rows) != len(keys):
        problems.append(
            f"{len(rows)} rows in the database, {len(http_rows)} in the teacher view, {len(keys)} tabs"
        )
    if not csv_ok:
        problems.append("the teacher view's CSV differs from lab results --csv")
    return {"answers_sent": total, "answers_stored": db.count_answers(lab), "problems": problems}


async def _answer_and_watch(
    conns: list[ViserClient], n: int, every: float, db_path: Path, lab: str, teacher_url: str
) -> dict[str, Any]:
    """:func:`answer_lab` with the teacher's page polling (:func:`poll_teacher`) alongside."""
    answers, polls = await asyncio.gather(
        answer_lab(conns, n, every, db_path, lab), poll_teacher(teacher_url, lab, n * every)
    )
    return {**answers, "teacher_fetch": polls}


def run_lab_once(
    clients: int, rate: float, duration: float, every: float = 2.0, workers: int = 1, log: Path | None = None
) -> dict[str, Any]:
    """``rip-dash serve --lab`` (the load lab, a fresh class database, the teacher view) with
    ``workers`` processes; each tab changes q22 at ``rate`` and answers a question every
    ``every`` s for ``duration`` s; the figures of :func:`run_load` and the class checks."""
    import shutil
    import tempfile

    from rip_dash.lab.classdb import lab_id

    tmp = Path(tempfile.mkdtemp(prefix="rip-dash-lab-load-"))
    lab_file, db_path = tmp / "load.toml", tmp / "class.sqlite"
    lab_file.write_text(LOAD_LAB)
    lab = lab_id(str(lab_file))
    keys = [f"load-student-{k:02d}-{os.getpid()}" for k in range(clients)]
    server = ServeCommand(
        *("--port", "0", "--workers", str(workers), "--lab", str(lab_file), "--class-db", str(db_path)),
        *("--teacher-port", "0"),
        log=log,
    )
    try:
        assert server.teacher_url is not None, "serve --lab printed no teacher address"
        time.sleep(1.0)
        before = tree_usage(server.pid)
        n = max(1, round(duration / every))
        res = asyncio.run(
            run_load(
                server.url,
                clients,
                rate,
                duration,
                usage=lambda: tree_usage(server.pid),
                own_cpu=lambda: _proc_stat(server.pid)[0],
                storages=[{STUDENT_KEY: key} for key in keys],
                during=lambda conns: _answer_and_watch(conns, n, every, db_path, lab, server.teacher_url),
            )
        )
        res["load_average"] = os.getloadavg()
        res["class"] = check_class(db_path, lab, lab_file, server.teacher_url, res["during"]["sent"], keys)
        res["answer_latency"] = stored_latency(db_path, lab, keys, res["during"]["clicks"])
        time.sleep(1.0)
        _figures(res, before, tree_usage(server.pid), workers)
    finally:
        server.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--rate", type=float, default=2.0, help="changes per second per client")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of changes")
    ap.add_argument("--shared", action="store_true", help="one shared session; viewer 0 changes q22")
    ap.add_argument("--json", type=Path, help="write the full figures here")
    ap.add_argument("--profile", type=Path, help="py-spy raw samples of the server here")
    ap.add_argument("--server-log", type=Path, help="the server's stderr here")
    ap.add_argument(
        "--prototype",
        default="",
        help="measurement-only server patches: icons, switch, stock",
    )
    ap.add_argument(
        "--workers", type=int, help="serve through the front with N worker processes (default: one DashApp)"
    )
    ap.add_argument(
        *("--capacity", "--capacity-seconds"),
        type=float,
        default=0.0,
        metavar="S",
        help="then S seconds of saturation (see run_capacity)",
    )
    ap.add_argument("--capacity-clients", type=int, default=30, help="tabs sending as fast as results come")
    ap.add_argument(
        "--lab-answers",
        action="store_true",
        help="rip-dash serve --lab: each tab also answers a lab question every --answer-every s (issue 15)",
    )
    ap.add_argument("--answer-every", type=float, default=2.0, help="seconds between a tab's answers")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--stats-period", type=float, default=1.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    prototypes = [p for p in args.prototype.split(",") if p]
    unknown = sorted(set(prototypes) - {"icons", "switch", "stock"})
    if unknown:
        known = "icons, switch, stock"
        print(f"bench_load: error: unknown --prototype {', '.join(unknown)} ({known})", file=sys.stderr)
        return 2
    if args.serve and args.workers is not None:
        _serve_workers_child(args.workers, args.shared)
        return 0
    if args.serve:
        _serve_child(args.shared, args.stats_period, prototypes)
        return 0
    if args.lab_answers:
        res = run_lab_once(
            args.clients, args.rate, args.duration, args.answer_every, args.workers or 1, args.server_log
        )
    else:
        res = run_once(
            *(args.clients, args.rate, args.duration, args.shared, args.profile, args.server_log, prototypes),
            workers=args.workers,
            capacity=args.capacity,
            capacity_clients=args.capacity_clients,
        )
    srv, cli, first = (summary(res[k]) for k in ("server_latency", "client_latency", "first_results"))
    print(
        f"clients={res['clients']}{' shared' if res['shared'] else ''} rate={res['rate']}/s "
        f"{'prototypes=' + ','.join(prototypes) + ' ' if prototypes else ''}"
        f"{'workers=' + str(args.workers) + ' (front) ' if args.workers else 'one process (no front) '}"
        f"changes={res['changes_sent']} over {res['duration']:.1f} s"
        f"  load average {' '.join(f'{x:.2f}' for x in res['load_average'])}"
    )
    print(
        f"  tabs opened at once: first results median {first['median']:.0f} ms  p95 {first['p95']:.0f} ms"
        f"  max {first['max']:.0f} ms"
    )
    print(
        f"  server latency  median {srv['median']:.0f} ms  p95 {srv['p95']:.0f} ms  max {srv['max']:.0f} ms"
        f"  (n={srv['n']}, unresolved {res['unresolved']})"
    )
    print(
        f"  client latency  median {cli['median']:.0f} ms  p95 {cli['p95']:.0f} ms  max {cli['max']:.0f} ms"
    )
    print(
        f"  server CPU {res['cpu_ms_per_change']:.1f} ms/change, {res['cpu_ms_per_result']:.1f} ms/result"
        f" ({res['gains_updates_received']} results; {100 * res['cpu_share']:.0f} % of one core)"
        f"  RSS {res['rss_before_mb']:.0f} (idle) {res['rss_start_mb']:.0f} (connected)"
        f" {res['rss_end_mb']:.0f} (end) -> {res['rss_after_mb']:.0f} MB (closed)"
        f"  threads {res['threads_before']} -> {res['threads_after']}"
        f"  in {res['bytes_in_per_client_per_s'] / 1e3:.0f} kB/s/client"
        f"  connect+close CPU {1e3 * res['connect_cpu_s'] / res['clients']:.0f} ms/tab"
    )
    if args.workers:
        print(f"  front CPU {res['own_cpu_ms_per_change']:.2f} ms/change (the parent process alone)")
    if "capacity" in res:
        cap, lat = res["capacity"], summary(res["capacity"]["latency"])
        print(
            f"  capacity: {cap['per_s']:.1f} changes/s with {cap['clients']} tabs sending as fast as results"
            f" come (latency median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms)"
            f"  load average {' '.join(f'{x:.2f}' for x in cap['load_average'])}"
        )
    ok = not res["lost"] and not res["crosstalk_count"] and not res["closed"]
    if "class" in res:
        cls = res["class"]
        ok = ok and not cls["problems"] and cls["answers_stored"] == cls["answers_sent"]
        print(
            f"  lab answers: {cls['answers_sent']} sent, {cls['answers_stored']} stored;"
            f" the database's and the teacher view's table as sent:"
            f" {'yes' if not cls['problems'] else 'NO: ' + '; '.join(cls['problems'][:5])}"
        )
        ans, fetch = summary(res["answer_latency"]), summary(res["during"]["teacher_fetch"])
        print(
            f"  answer latency (Check to its row in the class database) median {ans['median']:.0f} ms"
            f"  p95 {ans['p95']:.0f} ms  max {ans['max']:.0f} ms  (n={ans['n']})"
        )
        print(
            f"  teacher view table.json every 2 s: median {fetch['median']:.0f} ms  p95 {fetch['p95']:.0f} ms"
            f"  max {fetch['max']:.0f} ms  (n={fetch['n']})"
        )
    print(
        f"  nothing lost: {'yes' if ok else 'NO'} (lost {res['lost']}, cross-talk {res['crosstalk_count']},"
        f" closed {res['closed']})"
    )
    if args.json:
        args.json.write_text(json.dumps({**res, "server_summary": srv, "client_summary": cli}, indent=1))
    return 0 if ok else 1


@contextlib.contextmanager
def running_server(shared: bool = False, log: Path | None = None) -> Iterator[ServerProcess]:
    """A :class:`ServerProcess` for a ``with`` block."""
    server = ServerProcess(shared=shared, log=log)
    try:
        yield server
    finally:
        server.stop()


if __name__ == "__main__":
    sys.exit(main())
