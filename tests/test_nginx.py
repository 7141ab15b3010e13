"""Several ``rip-dash serve`` processes behind Debian's nginx, with ``docs/nginx.conf``.

nginx runs as an ordinary foreground process with its own prefix and configuration: the
file of the README (``docs/nginx.conf``) with only its upstream servers, listen address and
temporary paths replaced. The clients behave as browsers: the page request gets nginx's
route cookie, the websocket sends it back, and localStorage is kept across a reconnect.
"""

from __future__ import annotations

import asyncio
import http.client
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from tabs import change_and_check, open_tabs

from benchmarks.bench_load import ServeCommand, ViserClient
from rip_dash.ui.web import restart

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "docs" / "nginx.conf"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("nginx") is None, reason="Debian's nginx is not installed"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def nginx_conf(prefix: Path, listen: int, backends: list[str]) -> str:
    """``docs/nginx.conf`` with this test's upstream, listen port and writable paths."""
    text = CONF.read_text()
    servers = "".join(f"        server {b};\n" for b in backends)
    text, n = re.subn(
        r"(upstream rip_dash \{\n\s*hash [^\n]*\n)(\s*server [^\n]*\n)+", rf"\g<1>{servers}", text
    )
    assert n == 1, "docs/nginx.conf: the upstream block moved"
    text, n = re.subn(r"listen [^;]*;", f"listen 127.0.0.1:{listen};", text)
    assert n == 1
    paths = "".join(
        f"    {kind}_temp_path {prefix / kind};\n"
        for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    text = text.replace("http {\n", f"http {{\n    access_log off;\n{paths}", 1)
    return f"pid {prefix / 'nginx.pid'};\nerror_log {prefix / 'error.log'} info;\n" + text


class Nginx:
    """nginx in the foreground on 127.0.0.1:``port``."""

    def __init__(self, prefix: Path, backends: list[str]) -> None:
        self.port = _free_port()
        prefix.mkdir(parents=True, exist_ok=True)
        conf = prefix / "nginx.conf"
        conf.write_text(nginx_conf(prefix, self.port, backends))
        cmd = ["nginx", "-p", str(prefix), "-c", str(conf), "-e", str(prefix / "error.log")]
        check = subprocess.run([*cmd, "-t"], capture_output=True, text=True)
        assert check.returncode == 0, check.stderr
        self.proc = subprocess.Popen([*cmd, "-g", "daemon off;"])
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    break
            time.sleep(0.1)
        self.url = f"http://127.0.0.1:{self.port}"

    def cookie(self) -> str:
        """What a browser's first page load gets: nginx's route cookie (``name=value``)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        conn.request("GET", "/")
        resp = conn.getresponse()
        resp.read()
        assert resp.status == 200
        cookie = resp.getheader("Set-Cookie") or ""
        assert cookie.startswith("rip_dash_route="), resp.getheaders()
        conn.close()
        return cookie.split(";")[0]

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _backend(c: ViserClient) -> str:
    return c.storage[restart.KEY]  # "<boot>:<pid>": which rip-dash process holds the session


def _notice(c: ViserClient) -> bool:
    return any(restart.NOTICE in m for m in c.markdown.values())


def test_ten_browsers_through_nginx_stay_on_their_backend_and_survive_one_stopping(tmp_path: Path) -> None:
    ports = [_free_port(), _free_port()]
    serves = [
        ServeCommand("--workers", "1", "--port", str(p), log=tmp_path / f"serve{k}.log")
        for k, p in enumerate(ports)
    ]
    nginx = None
    try:
        nginx = Nginx(tmp_path / "nginx", [f"127.0.0.1:{p}" for p in ports])

        async def scenario() -> None:
            cookies = [nginx.cookie() for _ in range(10)]
            conns = await open_tabs(nginx.url, cookies=cookies)
            owners = [_backend(c) for c in conns]
            while len(set(owners)) < 2:  # ten random cookies all on one backend (p = 2 ** -9): one more
                cookies.append(nginx.cookie())
                conns += await open_tabs(nginx.url, cookies=cookies[-1:])
                owners.append(_backend(conns[-1]))
            assert not any(_notice(c) for c in conns)
            await change_and_check(conns, [2.0 + 15 * k for k in range(len(conns))])
            # sticky: a second tab of the same browser lands on the same backend
            second = await open_tabs(nginx.url, cookies=cookies[:4], storages=[c.storage for c in conns[:4]])
            assert [_backend(c) for c in second] == owners[:4]
            assert not any(_notice(c) for c in second)  # a live session of this boot: no notice
            await asyncio.gather(*(c.close() for c in second))
            # stop one backend mid-run
            victim_owner = owners[0]
            serves[[victim_owner.endswith(f":{s.pid}") for s in serves].index(True)].stop()
            lost = [k for k, o in enumerate(owners) if o == victim_owner]
            kept = [k for k, o in enumerate(owners) if o != victim_owner]
            assert all(
                await asyncio.gather(*(conns[k].wait_for(lambda k=k: conns[k].closed, 20.0) for k in lost))
            )
            assert not any(conns[k].closed for k in kept)
            await change_and_check([conns[k] for k in kept], [3.0 + 15 * k for k in kept])  # the others go on
            # the lost tabs reconnect (same cookie, same localStorage): the other backend, with the notice
            again = await open_tabs(
                nginx.url, cookies=[cookies[k] for k in lost], storages=[conns[k].storage for k in lost]
            )
            assert {_backend(c) for c in again} == {owners[kept[0]]}
            assert all(await asyncio.gather(*(c.wait_for(lambda c=c: _notice(c), 20.0) for c in again)))
            assert not any(_notice(conns[k]) for k in kept)
            await change_and_check(again, [4.0 + 15 * k for k in lost])
            await asyncio.gather(*(c.close() for c in conns + again))

        asyncio.run(scenario())
    finally:
        if nginx is not None:
            nginx.stop()
        for s in serves:
            if s.proc.poll() is None:
                s.stop()
