"""What the Estimator folder costs a change: server CPU per q22 change on each estimator.

An in-process session on the ``qube-servo-2`` preset (on a viser server of its own without
clients, the tests' way) changes q22 to a new value each time (no run cache hit: the LQR is
redesigned and re-simulated, its estimator redesigned for the new closed loop); blocks of
changes alternate between four sessions, one per estimator, so all see the same machine load.
The report is the median process CPU and wall time [ms] per change of each, their ratio to
``true`` (the dashboard's loop before the folder on this preset, exact rates), and the bytes of
the estimate plot's data per change (sent beside the three response plots'; none with ``true``,
where the plot is hidden).

    PYTHONPATH=$PWD python benchmarks/bench_estimator_ui.py [--changes 30] [--rounds 3]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import viser

from rip_dash.ui.session import Session

ESTIMATORS = ("true", "derivative", "observer", "kalman")


def _session(server: viser.ViserServer, estimator: str) -> Session:
    s = Session(server.gui, server.scene, preset="qube-servo-2")
    assert s.wait_idle(60)
    s.apply_values({"estimator": estimator, "quantize": True})
    assert s.wait_idle(60) and s.results.sim.estimator == estimator
    return s


def _block(s: Session, values: itertools.count, changes: int) -> tuple[list[float], list[float], int]:
    cpu, wall = [], []
    for _ in range(changes):
        value = 1.0 + next(values) * 1e-3  # never seen before: a cache miss
        c0, w0 = time.process_time(), time.perf_counter()
        s.apply_values({"q22": value})
        assert s.wait_idle(30)
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
        assert s.error is None, s.error
    plot = s.view.responses.estimate  # hidden, and not sent, with 'true'
    data = sum(col.nbytes for col in plot.data) if plot.visible else 0
    return cpu, wall, data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=30, help="changes per block")
    ap.add_argument("--rounds", type=int, default=3, help="blocks per estimator, interleaved")
    args = ap.parse_args()
    servers = {e: viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for e in ESTIMATORS}
    sessions = {e: _session(server, e) for e, server in servers.items()}
    figures: dict[str, dict[str, list[float]]] = {e: {"cpu": [], "wall": []} for e in sessions}
    sizes: dict[str, int] = {}
    values = itertools.count()
    for _ in range(args.rounds):
        for e, s in sessions.items():
            cpu, wall, size = _block(s, values, args.changes)
            figures[e]["cpu"] += cpu
            figures[e]["wall"] += wall
            sizes[e] = size
    base_cpu = statistics.median(figures["true"]["cpu"])
    base_wall = statistics.median(figures["true"]["wall"])
    print(f"qube-servo-2, quantised: {args.rounds} x {args.changes} new q22 values per estimator")
    head = ("estimator", "CPU ms", "ratio", "wall ms", "ratio", "plot kB")
    print(" ".join(f"{h:>{w}}" for h, w in zip(head, (10, 8, 6, 8, 6, 8), strict=True)))
    for e, f in figures.items():
        cpu, wall = statistics.median(f["cpu"]), statistics.median(f["wall"])
        ratios = f"{cpu / base_cpu:6.2f} {wall:8.1f} {wall / base_wall:6.2f}"
        print(f"{e:>10} {cpu:8.1f} {ratios} {sizes[e] / 1e3:8.1f}")
    for e, s in sessions.items():
        s.stop()
        servers[e].stop()


if __name__ == "__main__":
    main()
