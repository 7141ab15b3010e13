"""What the Lab tab adds to a tab's connect: GUI elements and the time to build a session.

Builds ``--sessions`` sessions on a bare viser server (no browser), in a subprocess per
source tree, alternating the trees ``--rounds`` times in the same run, and prints each tree's
median build time and GUI elements per session, and the ratio to the first (the baseline,
e.g. ``--trees /work/main .``). With ``--lab NAME`` the second tree's sessions start in a lab.

    PYTHONPATH=$PWD python benchmarks/bench_lab_connect.py --trees /work/main . --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

_CHILD = r"""
import json, sys, time
import viser
from viser import _gui_api
count = {"n": 0}
for name in dir(_gui_api.GuiApi):
    if name.startswith("add_"):
        orig = getattr(_gui_api.GuiApi, name)
        def wrap(self, *a, _orig=orig, **k):
            count["n"] += 1
            return _orig(self, *a, **k)
        setattr(_gui_api.GuiApi, name, wrap)
from rip_dash.ui.session import Session
from rip_dash.sim.simulate import warm_up
warm_up()
lab = sys.argv[2] if len(sys.argv) > 2 and sys.argv[2] else None
kwargs = {}
if lab:
    from rip_dash.ui.lab.lab_panel import LabOptions
    from rip_dash.ui.lab.run import load_source
    from rip_dash.ui.lab.store import MemoryStore
    store = MemoryStore()
    kwargs["lab"] = LabOptions(start=load_source(lab), store=lambda: store)
server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
times = []
for i in range(int(sys.argv[1]) + 1):
    count["n"] = 0
    t = time.perf_counter()
    s = Session(server.gui, server.scene, **kwargs)
    dt = time.perf_counter() - t
    s.wait_idle(30)
    s.stop()
    server.gui.reset()
    if i:
        times.append(dt)
print("RESULT " + json.dumps({"times": times, "elements": count["n"]}), flush=True)
server.stop()
"""


def _run(tree: str, sessions: int, lab: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(sessions), lab],
        env=env,
        cwd=Path(tree).resolve(),  # python -c puts the working folder first on the path
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    line = next(x for x in out.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", nargs="+", default=["/work/main", "."])
    ap.add_argument("--sessions", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--lab", default="", help="the last tree's sessions start in this lab")
    args = ap.parse_args()
    times: dict[str, list[float]] = {t: [] for t in args.trees}
    elements: dict[str, int] = {}
    for _ in range(args.rounds):
        for tree in args.trees:
            lab = args.lab if tree == args.trees[-1] else ""
            result = _run(tree, args.sessions, lab)
            times[tree] += result["times"]
            elements[tree] = result["elements"]
    base = statistics.median(times[args.trees[0]])
    for tree in args.trees:
        med = statistics.median(times[tree])
        print(
            f"{tree:>20}: session build median {med * 1e3:7.1f} ms ({med / base:.2f}x), "
            f"{elements[tree]} GUI elements"
        )


if __name__ == "__main__":
    main()
