"""The ahead-of-time kernel (rip_dash.sim.kernel_aot): the JIT kernel's numbers without numba.

The module fixture builds the AOT module once (in CI, with numba's cache cold, about a
minute and a half of CPU for the kernel's two signatures) into a temporary cache folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import kernel_reference
import numpy as np
import pytest

from rip_dash.sim import angles, kernel_aot

REPO = Path(__file__).resolve().parents[1]


def _fresh_state(monkeypatch) -> None:
    monkeypatch.setenv(kernel_aot.ENV_BUILD, "0")  # a JIT call here starts no background build
    kernel_aot.forget()


@pytest.fixture(autouse=True)
def _forget_after():
    yield
    kernel_aot.forget()  # the next test (or test file) finds its own folder


@pytest.fixture(scope="module")
def aot_dir(tmp_path_factory):
    """A cache folder holding the module built for every signature the scenarios use."""
    folder = tmp_path_factory.mktemp("aot")
    os.environ[kernel_aot.ENV_SWITCH] = "0"  # the JIT runs below: no background build
    kernel_aot.forget()  # nor a module an earlier test loaded: the dispatchers must compile
    try:
        jit = {name: kernel_reference.run(name) for name in kernel_reference.SCENARIOS}
        angles.wrap_array(np.array([4.0]))  # wrap_into compiled too: both entries exported
    finally:
        del os.environ[kernel_aot.ENV_SWITCH]
    kernel_aot.build(folder=folder)
    return folder, jit


def test_aot_equals_jit_bit_for_bit(aot_dir, monkeypatch):
    folder, jit = aot_dir
    monkeypatch.setenv(kernel_aot.ENV_DIR, str(folder))
    _fresh_state(monkeypatch)
    exports = kernel_aot.load()["closed_loop"]
    # friction None and float, and any other record layout an earlier test compiled (a test of
    # test_simulate reorders the record's fields: a third signature when it runs first)
    assert len(exports) >= 2
    calls = []
    for i, (keys, func) in enumerate(exports):
        exports[i] = (keys, lambda *a, f=func: calls.append(1) or f(*a))
    for name in kernel_reference.SCENARIOS:
        a, j = kernel_reference.run(name), jit[name]
        assert a.status == j.status and a.catch_times == j.catch_times, name
        for field in ("t", "x", "u", "mode"):
            assert np.array_equal(getattr(a, field), getattr(j, field)), (name, field)
    assert len(calls) == len(kernel_reference.SCENARIOS)  # every run went through the AOT module


def _counted(exports: list) -> list:
    """Record the calls of every export of an entry (in place): a list of the argument keys of
    the export each call ran."""
    calls: list = []
    for i, (keys, func) in enumerate(exports):
        exports[i] = (keys, lambda *a, f=func, k=keys: calls.append(k) or f(*a))
    return calls


def test_aot_wrap_equals_numbas(aot_dir, monkeypatch):
    folder, _ = aot_dir
    monkeypatch.setenv(kernel_aot.ENV_DIR, str(folder))
    _fresh_state(monkeypatch)
    calls = _counted(kernel_aot.load()["wrap_into"])  # one export a signature the session compiled
    a = np.random.default_rng(1).uniform(-300.0, 300.0, 10_000)
    a[:5] = [np.pi, -np.pi, np.nan, np.inf, 3 * np.pi]
    out_aot, out_jit = np.empty_like(a), np.empty_like(a)
    kernel_aot.call("wrap_into", a, out_aot)
    assert len(calls) == 1  # it ran in the AOT module
    angles.wrap_into(a, out_jit)
    assert np.array_equal(out_aot, out_jit, equal_nan=True)


def test_a_read_only_array_is_not_given_to_a_writable_export(aot_dir, monkeypatch):
    folder, _ = aot_dir
    monkeypatch.setenv(kernel_aot.ENV_DIR, str(folder))
    _fresh_state(monkeypatch)
    calls = _counted(kernel_aot.load()["wrap_into"])
    a = np.array([4.0, -4.0])
    assert np.array_equal(angles.wrap_array(a), [4.0 - 2 * np.pi, -4.0 + 2 * np.pi]) and len(calls) == 1
    a.flags.writeable = False
    assert np.array_equal(angles.wrap_array(a), [4.0 - 2 * np.pi, -4.0 + 2 * np.pi])
    # the read-only array went to numba (no call), whose signature for it differs, or to an
    # export of that read-only signature if the session had compiled one: never the writable one
    assert len(calls) in (1, 2)
    assert len(calls) == 1 or calls[1] != calls[0]


def _simulate_fresh(folder: Path, **env: str) -> subprocess.CompletedProcess:
    code = (
        "import sys\n"
        "from rip_dash.cli import main\n"
        "status = main(['simulate', '--controller', 'lqr', '--duration', '1'])\n"
        "print('NUMBA', 'numba' in sys.modules)\n"
    )
    full = dict(os.environ, PYTHONPATH=str(REPO), RIP_DASH_AOT="1", RIP_DASH_AOT_BUILD="0")
    full.update(env)
    full[kernel_aot.ENV_DIR] = str(folder)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=full)


def test_fresh_simulate_does_not_import_numba(aot_dir):
    folder, _ = aot_dir
    proc = _simulate_fresh(folder)
    assert proc.returncode == 0, proc.stderr
    assert "NUMBA False" in proc.stdout
    assert proc.stderr == ""


def test_disabled_uses_numba(aot_dir):
    folder, _ = aot_dir
    proc = _simulate_fresh(folder, RIP_DASH_AOT="0")
    assert proc.returncode == 0, proc.stderr
    assert "NUMBA True" in proc.stdout


def _copy(folder: Path, dest: Path) -> Path:
    dest.mkdir()
    for f in folder.iterdir():
        if f.is_file():
            (dest / f.name).write_bytes(f.read_bytes())
    return dest


def test_stale_key_is_not_used(aot_dir, tmp_path, monkeypatch):
    folder, _ = aot_dir
    monkeypatch.setenv(kernel_aot.ENV_DIR, str(folder))
    manifest = json.loads(kernel_aot.manifest_path(folder).read_text())
    assert (
        "rip_dash/sim/kernel.py" in manifest["files"] and "rip_dash/sim/kernel_record.py" in manifest["files"]
    )
    assert "rip_dash/plant/model.py" in manifest["files"]  # rk4_step's module, found by the walk
    for changed in (False, True):  # a copy of the sources as they are, then with kernel.py edited
        root = tmp_path / str(changed)
        for name in manifest["files"]:
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes((kernel_aot.ROOT / name).read_bytes())
        if changed:
            with (root / "rip_dash" / "sim" / "kernel.py").open("a") as fh:
                fh.write("\n# changed\n")
        monkeypatch.setattr(kernel_aot, "ROOT", root)
        kernel_aot.manifest_path(folder).write_text(json.dumps(manifest))
        _fresh_state(monkeypatch)
        assert bool(kernel_aot.load()) is not changed


@pytest.mark.parametrize("what", ["module", "manifest"])
def test_corrupt_cache_falls_back_to_jit(aot_dir, tmp_path, what):
    folder, _ = aot_dir
    copy = _copy(folder, tmp_path / "aot")
    manifest = json.loads(kernel_aot.manifest_path(copy).read_text())
    if what == "module":
        (copy / (manifest["module"] + manifest["suffix"])).write_bytes(b"\x7fELF not a library")
    else:
        kernel_aot.manifest_path(copy).write_text('{"key": ')
    proc = _simulate_fresh(copy)
    assert proc.returncode == 0, proc.stderr
    assert "NUMBA True" in proc.stdout
    assert "Traceback" not in proc.stderr and proc.stderr == ""
