"""Server CPU a new browser tab costs: N tabs opened at once against ``rip-dash serve --workers W``.

The connect figure of issue 14 (bench_load's "tabs opened at once" phase) without its
change phase, so that a run is short and can be repeated. Each run starts a fresh server
(:class:`bench_load.ServerProcess`, the front and its workers), opens ``--clients`` tabs at
once with bench_load's headless viser-protocol client, waits for every tab's first gains
text and for the workers to go quiet, then closes the tabs. Reported per run:

* **connect CPU per tab**: the workers' user+system CPU (``/proc/PID/stat``) from just
  before the tabs connect until the workers are idle again, divided by the number of tabs
  [ms]; the front's own CPU likewise;
* **close CPU per tab**: the same over closing them;
* the tabs' first results p50 / p95 / max [ms] (wall clock, noisy on a shared machine) and
  the 1-minute load average.

Usage::

    python benchmarks/bench_connect.py [--clients 30] [--workers 2] [--runs 3] [--profile prof.txt]
        [--one-by-one]   # each tab connects after the one before has its results: steadier CPU figures

``--profile``: py-spy raw samples (200 Hz) of the first worker during the first run's connects.
``PYTHONPATH`` picks the checkout the server runs (compare two checkouts in one session by
alternating runs of each).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_load import ServerProcess, open_tabs, summary


def _cpu(pids: list[int]) -> float:
    """User+system CPU time of the processes ``pids`` [s] (``/proc/PID/stat``)."""
    total = 0.0
    for pid in pids:
        with contextlib.suppress(OSError), open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


async def _quiet(pids: list[int], period: float = 0.5, below: float = 0.02, timeout: float = 60.0) -> None:
    """Wait until ``pids`` use less than ``below`` of a core over ``period`` s."""
    deadline = time.monotonic() + timeout
    last = _cpu(pids)
    while time.monotonic() < deadline:
        await asyncio.sleep(period)
        now = _cpu(pids)
        if now - last < below * period * len(pids):
            return
        last = now


async def _scenario(
    server: ServerProcess, clients: int, profile: Path | None, one_by_one: bool
) -> dict[str, Any]:
    kids = server.children()
    await _quiet(kids)
    spy = None
    if profile is not None:
        spy = subprocess.Popen(
            [
                *("py-spy", "record", "-r", "200", "--gil", "--nonblocking", "--format", "raw"),
                *("-o", str(profile), "--pid", str(kids[0])),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        await asyncio.sleep(1.0)
    w0, f0 = _cpu(kids), server.own_cpu()
    if one_by_one:  # each tab connects once the one before has its first results
        conns, first = [], []
        for _ in range(clients):
            c, t = await open_tabs(server.url, 1)
            conns += c
            first += t
    else:
        conns, first = await open_tabs(server.url, clients)
    await _quiet(kids)
    w1, f1 = _cpu(kids), server.own_cpu()
    if spy is not None:
        spy.send_signal(2)
        with contextlib.suppress(subprocess.TimeoutExpired):
            spy.wait(30)
    load = os.getloadavg()[0]
    await asyncio.gather(*(c.close() for c in conns))
    await _quiet(kids)
    w2 = _cpu(kids)
    fr = summary(first)
    return {
        "connect_ms": 1e3 * (w1 - w0) / clients,
        "front_ms": 1e3 * (f1 - f0) / clients,
        "close_ms": 1e3 * (w2 - w1) / clients,
        "p50": fr["median"],
        "p95": fr["p95"],
        "max": fr["max"],
        "load": load,
    }


def run(clients: int, workers: int, profile: Path | None = None, one_by_one: bool = False) -> dict[str, Any]:
    """One fresh server: open ``clients`` tabs at once, then close them."""
    server = ServerProcess(workers=workers)
    try:
        time.sleep(1.0)
        return asyncio.run(_scenario(server, clients, profile, one_by_one))
    finally:
        server.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--profile", type=Path, help="py-spy raw samples of the first worker (first run)")
    ap.add_argument("--one-by-one", action="store_true", help="connect the tabs one after another")
    args = ap.parse_args(argv)
    for i in range(args.runs):
        r = run(args.clients, args.workers, args.profile if i == 0 else None, args.one_by_one)
        print(
            f"{args.clients} tabs, {args.workers} workers: connect CPU {r['connect_ms']:.1f} ms/tab"
            f" (front {r['front_ms']:.1f}), close {r['close_ms']:.1f} ms/tab;"
            f" first results p50 {r['p50']:.0f} p95 {r['p95']:.0f} max {r['max']:.0f} ms;"
            f" load {r['load']:.2f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
