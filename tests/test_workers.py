"""``rip-dash serve --workers N``: the front, the worker processes, the "server restarted" notice.

The processes are driven as a user drives them (``python -m rip_dash serve``) and through
viser's websocket protocol only (``benchmarks/bench_load.py``'s client, which answers
localStorage reads as a browser does).
"""

from __future__ import annotations

import ast
import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tabs import change_and_check, open_tabs

from benchmarks.bench_load import ServeCommand, ViserClient
from rip_dash.ui.web import restart
from rip_dash.ui.web.front import Backend, Front, is_websocket, parse_head

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- units
def test_parse_head_reads_the_request_line_and_lower_cased_headers() -> None:
    line, headers = parse_head(
        b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: WebSocket\r\nConnection: Upgrade\r\nX-Odd:a:b\r\n\r\n"
    )
    assert line == "GET /ws HTTP/1.1"
    assert headers["upgrade"] == "WebSocket" and headers["x-odd"] == "a:b"
    assert is_websocket(headers)
    assert not is_websocket(parse_head(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")[1])


def test_front_picks_the_backend_with_fewest_websockets_ties_in_turn() -> None:
    a, b, c = Backend("h", 1, "a"), Backend("h", 2, "b"), Backend("h", 3, "c")
    front = Front([a, b, c])
    a.websockets, b.websockets, c.websockets = 2, 1, 1
    picks = [front.choose(websocket=True) for _ in range(4)]
    assert a not in picks and {b, c} == set(picks)  # the two least loaded, alternating
    b.websockets = 0
    assert front.choose(websocket=True) is b
    front.mark_dead(b)
    assert front.choose(websocket=True) is c  # a dead backend gets nothing
    assert {front.choose(websocket=False) for _ in range(4)} == {a, c}  # plain HTTP: any live one
    pinned = Front([a, c], pin=a)
    assert all(pinned.choose(websocket=True) is a for _ in range(3))
    front.mark_dead(a)
    front.mark_dead(c)
    assert front.choose(websocket=True) is None and front.choose(websocket=False) is None


def test_previous_session_is_gone_when_the_key_names_another_boot_or_a_dead_worker() -> None:
    mine = restart.process_id()
    boot = mine.partition(":")[0]
    assert not restart.previous_gone(None, mine)  # a first visit
    assert not restart.previous_gone(mine, mine)
    assert restart.previous_gone("another-boot:1", mine)  # the server restarted
    assert not restart.previous_gone(f"{boot}:{os.getppid()}", mine)  # a live sibling worker
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    assert restart.previous_gone(f"{boot}:{dead.pid}", mine)  # a worker of this boot that ended
    assert restart.previous_gone(f"{boot}:garbage", mine)


def test_the_front_and_the_pool_never_import_viser() -> None:
    for name in ("front.py", "pool.py"):
        tree = ast.parse((ROOT / "rip_dash" / "ui" / "web" / name).read_text())
        imported = {
            alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names
        } | {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert not any(m.split(".")[0] == "viser" for m in imported), (name, imported)
        assert "rip_dash.ui.app" not in imported and "rip_dash.ui.session" not in imported


def test_the_front_process_loads_no_viser() -> None:
    """What ``rip-dash serve --workers 2`` imports before it becomes the front: no viser, no numba."""
    code = (
        "import sys; import rip_dash.cli.serve, rip_dash.ui, rip_dash.ui.launch, rip_dash.ui.web.pool; "
        "print([m for m in ('viser', 'numba', 'rip_dash.ui.app') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


def test_workers_must_be_at_least_one() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "rip_dash", "serve", "--workers", "0", "--port", "0"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 2 and "--workers must be at least 1" in out.stderr


# --------------------------------------------------------------------------- processes
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pids: list[int], timeout: float = 30.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.slow
def test_tabs_spread_over_two_workers_and_a_dead_worker_loses_only_its_own(tmp_path: Path) -> None:
    serve = ServeCommand("--workers", "2", "--port", "0", log=tmp_path / "serve.log")
    workers = serve.children()
    try:
        assert len(workers) == 2

        async def scenario() -> None:
            conns = await open_tabs(serve.url, 6)
            pids = [int(c.storage[restart.KEY].rpartition(":")[2]) for c in conns]
            assert sorted(pids.count(w) for w in workers) == [3, 3], pids  # spread by load
            assert not any(restart.NOTICE in m for c in conns for m in c.markdown.values())
            await change_and_check(conns, [2.0 + 15 * k for k in range(6)])
            victim = workers[0]
            os.kill(victim, signal.SIGKILL)  # a worker crashes
            lost = [c for c, p in zip(conns, pids, strict=True) if p == victim]
            kept = [c for c, p in zip(conns, pids, strict=True) if p != victim]
            assert all(await asyncio.gather(*(c.wait_for(lambda c=c: c.closed, 20.0) for c in lost)))
            await change_and_check(kept, [3.0 + 15 * k for k in range(3)])  # the others go on
            # the lost tabs reconnect, as the browser does, with their localStorage
            again = [ViserClient(serve.url, storage=dict(c.storage)) for c in lost]
            await asyncio.gather(*(c.connect() for c in again))
            assert all(await asyncio.gather(*(c.ready() for c in again)))
            notice = lambda c: any(restart.NOTICE in m for m in c.markdown.values())  # noqa: E731
            assert all(await asyncio.gather(*(c.wait_for(lambda c=c: notice(c), 20.0) for c in again)))
            assert not any(notice(c) for c in kept)
            await change_and_check(again, [4.0 + 15 * k for k in range(3)])
            await asyncio.gather(*(c.close() for c in conns + again))

        asyncio.run(scenario())
        assert "ended (exit code -9): its tabs are lost" in (tmp_path / "serve.log").read_text()
    finally:
        live = serve.children()
        assert serve.stop() == 0  # SIGTERM stops the front and every worker
        assert _wait_gone(workers + live) == []


@pytest.mark.slow
def test_ctrl_c_or_a_killed_parent_stops_every_worker() -> None:
    serve = ServeCommand("--workers", "2", "--port", "0")
    workers = serve.children()
    assert len(workers) == 2 and all(_alive(w) for w in workers)
    serve.proc.send_signal(signal.SIGINT)  # Ctrl-C
    assert serve.proc.wait(30) == 0
    assert _wait_gone(workers) == []
    serve = ServeCommand("--workers", "2", "--port", "0")
    workers = serve.children()
    os.kill(serve.pid, signal.SIGKILL)  # no chance to clean up: the workers see their pipe close
    serve.proc.wait(10)
    assert _wait_gone(workers) == []


def test_the_prebuilt_casts_give_what_visers_own_give() -> None:

    import numpy as np
    import numpy.typing as npt

    from rip_dash.ui.web import casts

    class Props:
        def _cast_value_recursive(self, hint: object, value: object, name: str) -> object:
            return self.impl(self, hint, value, name)

    cases = [
        (tuple[npt.NDArray[np.float64], ...], (np.arange(3), np.array([1.5, np.nan])), "data"),
        (npt.NDArray[np.float32], [1.0, 2.0], "points"),
        (npt.NDArray[np.float16], np.ones(2), "x"),
        (npt.NDArray[np.uint8], np.array([1.0, 0.0, 0.5]), "color"),
        (tuple[float, ...], (1.0, 2.0), "wxyz"),
        (str, "text", "content"),
        (npt.NDArray[np.uint8], np.zeros(3, np.uint8), "mask"),
    ]
    for hint, value, name in cases:
        got = []
        for impl in (casts.VISER_CAST, casts.cast_value_recursive):
            props = Props()
            props.impl = impl
            got.append(props._cast_value_recursive(hint, value, name))
        a, b = got
        assert type(a) is type(b), (hint, a, b)
        pairs = zip(a, b, strict=True) if isinstance(a, tuple) else [(a, b)]
        for x, y in pairs:
            if isinstance(x, np.ndarray):
                assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), (hint, x, y)
            else:
                assert x == y
