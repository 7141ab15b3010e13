"""Shared fixtures: the paper's plants and their designs (computed once per session); a
dashboard server and a headless Chromium for each test module that asks for them; a bare viser
server and a fresh session on it."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest
import viser
from chromium import chromium_path, launch_chromium
from playwright.sync_api import Browser, sync_playwright

from rip_dash.design import Designs, design_all
from rip_dash.plant.params import PlantParams, load_preset
from rip_dash.ui import DashApp
from rip_dash.ui.session import Session

# no detached ahead-of-time kernel build after a test run (rip_dash.sim.kernel_aot); the
# subprocesses inherit it, tests/test_kernel_aot.py builds its own module
os.environ.setdefault("RIP_DASH_AOT_BUILD", "0")
# and no module from the user's own cache (~/.cache/rip-dash/aot): every test session runs the
# JIT unless a test builds a module into a folder of its own
os.environ.setdefault("RIP_DASH_AOT_DIR", tempfile.mkdtemp(prefix="rip-dash-aot-tests-"))


@pytest.fixture(scope="session")
def paper() -> PlantParams:
    return load_preset("paper")


@pytest.fixture(scope="session")
def paper_pid() -> PlantParams:
    return load_preset("paper-pid")


@pytest.fixture(scope="session")
def designs(paper: PlantParams) -> Designs:
    return design_all(paper)


@pytest.fixture(scope="session")
def designs_pid(paper_pid: PlantParams) -> Designs:
    return design_all(paper_pid)


@pytest.fixture(scope="module")
def app() -> Iterator[DashApp]:
    """A dashboard (one session per tab) on a free port of 127.0.0.1."""
    dash = DashApp(port=0).start()
    assert dash.server is not None
    yield dash
    dash.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    """Debian's headless Chromium with software WebGL (tests/chromium.py)."""
    assert chromium_path(), "Debian's chromium must be installed (apt-get install chromium)"
    with sync_playwright() as pw:
        b = launch_chromium(pw)
        yield b
        b.close()


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    """A viser server without clients, for sessions driven through their public seams."""
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture()
def session(server: viser.ViserServer) -> Iterator[Session]:
    """A fresh ``paper`` session on :func:`server`, stopped and its widgets removed afterwards."""
    s = Session(server.gui, server.scene)
    assert s.wait_idle(30)
    yield s
    s.stop()
    server.gui.reset()
