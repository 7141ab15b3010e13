"""``rip-dash emulate`` as a subprocess: :func:`spawn`, a context manager yielding its port."""

from __future__ import annotations

import contextlib
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from rip_dash.emulator.errors import EmulatorError

__all__ = ["spawn"]


def _flags(
    preset: str | None,
    params_file: str | Path | None,
    port: str,
    log: str | Path | None,
    corrupt: float,
    seed: int | None,
    x0: Sequence[float] | None,
    duration: float | None,
) -> list[str]:
    argv = ["--port", port]
    if preset is not None:
        argv += ["--preset", preset]
    if params_file is not None:
        argv += ["--params", str(params_file)]
    if log is not None:
        argv += ["--log", str(log)]
    if corrupt:
        argv += ["--corrupt", repr(float(corrupt))]
    if seed is not None:
        argv += ["--seed", str(int(seed))]
    if x0 is not None:
        argv.append("--x0=" + ",".join(repr(float(v)) for v in x0))
    if duration is not None:
        argv += ["--duration", repr(float(duration))]
    return argv


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (Linux ``PR_SET_PDEATHSIG``), so a
    killed test run leaves no emulator behind; elsewhere nothing."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _serving_line(proc: subprocess.Popen, timeout: float) -> str:
    """The port of the child's first stdout line ``serving PORT``; EmulatorError if none comes."""
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout
    buf = b""
    try:
        while b"\n" not in buf:
            left = end - time.monotonic()
            if left <= 0 or not sel.select(left):
                raise EmulatorError(f"rip-dash emulate printed no 'serving' line within {timeout:g} s")
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                raise EmulatorError("rip-dash emulate exited before it served")
            buf += chunk
    finally:
        sel.close()
    line = buf.split(b"\n", 1)[0].decode("utf-8", "replace").strip()
    if not line.startswith("serving "):
        raise EmulatorError(f"rip-dash emulate printed {line!r}, not 'serving PORT'")
    return line[len("serving ") :]


@contextlib.contextmanager
def spawn(
    preset: str | None = None,
    params_file: str | Path | None = None,
    port: str = "tcp://127.0.0.1:0",
    log: str | Path | None = None,
    corrupt: float = 0.0,
    *,
    seed: int | None = None,
    x0: Sequence[float] | None = None,
    duration: float | None = None,
    args: Sequence[str] = (),
    timeout: float = 60.0,
    stderr: str | Path | None = None,
) -> Iterator[str]:
    """Start ``python -m rip_dash emulate`` and yield the port it serves; stop it on exit.

    Parameters
    ----------
    preset, params_file : str, optional
        The plant (``--preset`` or ``--params``; default the paper's).
    port : str
        ``'pty'`` or ``'tcp://127.0.0.1:PORT'`` (0, the default: a free port).
    log : path, optional
        ``--log``: the per-sample CSV, complete once the context has exited.
    corrupt : float
        ``--corrupt``: the probability of flipping each byte.
    seed, x0, duration : optional
        ``--seed``, ``--x0`` [rad, rad, rad/s, rad/s], ``--duration`` [s].
    args : sequence of str
        Further options, e.g. ``("--noise", "0.001", "--watchdog-ms", "50")``.
    timeout : float
        Seconds to wait for the ``serving`` line (the first start compiles the plant and builds the
        device: several seconds).
    stderr : path, optional
        A file for the emulator's stderr (its exit summary: samples, missed deadlines, the device's
        frames, CRC errors, bad frames, lost, NAKs); default a temporary file.

    Yields
    ------
    str
        The port: a pty path or ``tcp://127.0.0.1:PORT`` with the real port.

    Raises
    ------
    EmulatorError
        The emulator refused its options (its one-line error) or did not serve within ``timeout``.

    The subprocess gets SIGTERM on exit (it flushes its log and exits 0), and is killed if it has
    not ended within 10 s; on Linux it also gets SIGTERM if the thread that spawned it dies first
    (so a killed test run leaves no emulator behind). Its stderr's last line is quoted in an error.
    """
    argv = [sys.executable, "-m", "rip_dash", "emulate"]
    argv += _flags(preset, params_file, port, log, corrupt, seed, x0, duration) + list(args)
    with open(stderr, "w+b") if stderr is not None else tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )  # fmt: skip
        try:
            try:
                served = _serving_line(proc, timeout)
            except EmulatorError as exc:
                proc.kill()
                proc.wait()
                err.seek(0)
                tail = err.read().decode("utf-8", "replace").strip().splitlines()
                raise EmulatorError(f"{exc}: {tail[-1] if tail else 'no message'}") from None
            yield served
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
