"""What stored designs cost a change: server CPU and plot bytes per q22 change, 0 vs 4 vs 8 stored.

An in-process session (on a viser server of its own without clients, the tests' way) changes q22 back and
forth; each change is one recompute cycle (redesign, the LQR re-simulated, the page's views
written). Blocks of changes alternate between a session with no stored design, with the
paper's Q1–Q4 stored and with 8 stored, so that all see the same machine load; the report is
the median process CPU time [ms] and wall time per change of each, their ratio to none stored,
how often the stored designs were evaluated during the changes (0: they evaluate when stored
and when the plant or scenario changes, never on a design slider), and the bytes of the three
response plots' data per change (each stored design adds one column per plot).

    PYTHONPATH=$PWD python benchmarks/bench_stored.py [--changes 30] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import viser

from rip_dash.ui.session import Session


def _session(server: viser.ViserServer, stored: int) -> Session:
    s = Session(server.gui, server.scene)
    assert s.wait_idle(60)
    if stored:
        assert s.compare.store_paper()
        for i in range(stored - 4):
            s.apply_values({"omega0": 9.0 + i})
            assert s.wait_idle(60)
            assert s.compare.store(f"w{i}")
        assert s.wait_idle(60)
    return s


def _block(s: Session, changes: int) -> tuple[list[float], list[float], int, int]:
    cpu, wall = [], []
    evaluations = s.compare.shelf.evaluations
    for i in range(changes):
        value = 2.0 + (i % 2)
        c0, w0 = time.process_time(), time.perf_counter()
        s.apply_values({"q22": value})
        assert s.wait_idle(30)
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
    data = sum(sum(col.nbytes for col in p.data) for p in s.view.responses.plots.values())
    return cpu, wall, s.compare.shelf.evaluations - evaluations, data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=30, help="changes per block")
    ap.add_argument("--rounds", type=int, default=3, help="blocks per setting, interleaved")
    args = ap.parse_args()
    servers = {n: viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for n in (0, 4, 8)}
    sessions = {n: _session(server, n) for n, server in servers.items()}  # each its own scene
    figures: dict[int, dict[str, list[float]]] = {n: {"cpu": [], "wall": []} for n in sessions}
    evaluated: dict[int, int] = dict.fromkeys(sessions, 0)
    sizes: dict[int, int] = {}
    for _ in range(args.rounds):
        for n, s in sessions.items():
            cpu, wall, evals, size = _block(s, args.changes)
            figures[n]["cpu"] += cpu
            figures[n]["wall"] += wall
            evaluated[n] += evals
            sizes[n] = size
    base_cpu = statistics.median(figures[0]["cpu"])
    base_wall = statistics.median(figures[0]["wall"])
    print(f"{args.rounds} x {args.changes} q22 changes per setting, interleaved")
    head = ("stored", "CPU ms", "ratio", "wall ms", "ratio", "evaluated", "plot kB")
    print(" ".join(f"{h:>{w}}" for h, w in zip(head, (6, 8, 6, 8, 6, 9, 8), strict=True)))
    for n, f in figures.items():
        cpu, wall = statistics.median(f["cpu"]), statistics.median(f["wall"])
        print(
            f"{n:>6} {cpu:8.1f} {cpu / base_cpu:6.2f} {wall:8.1f} {wall / base_wall:6.2f} "
            f"{evaluated[n]:>9} {sizes[n] / 1e3:8.1f}"
        )
    for n, s in sessions.items():
        s.stop()
        servers[n].stop()


if __name__ == "__main__":
    main()
