"""Start-up time of the ``rip-dash`` command line: each command in fresh processes.

Run: ``python benchmarks/bench_startup.py [--repeat N] [--against DIR]`` from the checkout
root. Each command runs as ``python -m rip_dash ...`` with this checkout first on
``PYTHONPATH`` (so the editable install's copy is not the one timed), once to warm up
(which fills numba's on-disk cache), then ``N`` times, the commands interleaved round by
round so load from other processes hits them alike (after the warm-up, the script waits for
the ahead-of-time kernel build it may have started, ``rip_dash.sim.kernel_aot``). Prints, per
command, the median, the smallest and the largest wall time and the median CPU time (user +
system of the child process, which load from other processes inflates much less than wall time), then the
references measured in the same rounds: a bare interpreter (``python -c pass``: the floor every command pays)
and ``import control`` alone (python-control, which the hot paths no longer import). The
same figures are printed as JSON on the last line.

``--against DIR`` times the same commands with another checkout first on ``PYTHONPATH``
(e.g. the commit before these changes, ``git worktree add /tmp/before <commit>``),
interleaved with this one's, and adds the ratio of the medians.

Why it exists: the commands do about a millisecond of numerics and used to spend 1.7-4 s
importing python-control (matplotlib.pyplot, scipy.signal) and numba. The targets, whole
process, numba's cache warm: ``design --json`` and ``export --format h`` <= 1.0 s,
``simulate --controller lqr --duration 10`` (and its usual options) <= 1.2 s.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Command lines after ``python -m rip_dash`` (``{tmp}``: a scratch directory) and their
#: target wall time [s] (None: no target, only "fast").
COMMANDS: list[tuple[str, float | None]] = [
    ("design --json", 1.0),
    ("simulate --controller lqr --duration 10", 1.2),
    ("simulate --controller lqr --swingup --x0 0,3.14159,0,0 --duration 10 --csv {tmp}/run.csv", 1.2),
    (
        "simulate --controller lqr --discrete --ts-fb 0.01 --delay-samples 1 --delay 0.01 --duration 10"
        " --json",
        1.2,
    ),
    ("simulate --controller pid --preset paper-pid --model full --duration 10 --json", 1.2),
    ("export --format h", 1.0),
    ("--help", None),
    ("design --q 1,2", None),  # a bad argument: one line and exit status 2
]
REFERENCES: list[tuple[str, list[str]]] = [
    ("python -c pass", ["-c", "pass"]),
    ("import control", ["-c", "import control"]),
]


def run_once(argv: list[str], pythonpath: str, cwd: str) -> tuple[float, float]:
    """Wall and CPU time [s] of one fresh ``python argv`` run in ``cwd`` (its output discarded).

    ``cwd`` must not be a checkout: ``python -m`` puts it first on ``sys.path``, before
    ``PYTHONPATH``.
    """
    env = dict(os.environ, PYTHONPATH=pythonpath + os.pathsep + os.environ.get("PYTHONPATH", ""))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        cwd=cwd,
        check=False,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode not in (0, 2):  # 2: the bad argument, on purpose
        raise SystemExit(f"{argv} failed ({proc.returncode}): {proc.stderr.decode()[-500:]}")
    return wall, cpu


def wait_for_aot_build(timeout: float = 600.0) -> None:
    """Wait until the ahead-of-time kernel build a warm-up run may have started has finished.

    (``rip_dash.sim.kernel_aot``: a run that needed numba starts it at exit; the timed runs then
    use its module, as a user's do from the second run on.)
    """
    sys.path.insert(0, str(ROOT))
    from rip_dash.sim import kernel_aot

    lock = kernel_aot.cache_dir() / kernel_aot.LOCK
    time.sleep(2.0)  # the detached build takes its lock within a moment
    start = time.monotonic()
    while lock.exists() and time.monotonic() - start < timeout:
        time.sleep(1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10, help="fresh processes per command (default 10)")
    ap.add_argument("--against", metavar="DIR", help="another checkout to time alongside this one")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this": str(ROOT)}
        if args.against:
            trees["against"] = str(Path(args.against).resolve())
        jobs: list[tuple[str, str, list[str], float | None]] = []
        for tree in trees:
            for name, target in COMMANDS:
                jobs.append((tree, name, ["-m", "rip_dash", *shlex.split(name.format(tmp=tmp))], target))
        for name, argv in REFERENCES:
            jobs.append(("ref", name, argv, None))
        for tree, _, argv, _ in jobs:  # warm-up: numba's on-disk cache, the OS file cache
            run_once(argv, trees.get(tree, str(ROOT)), tmp)
        wait_for_aot_build()
        walls: dict[tuple[str, str], list[float]] = {(t, n): [] for t, n, _, _ in jobs}
        cpus: dict[tuple[str, str], list[float]] = {(t, n): [] for t, n, _, _ in jobs}
        for _ in range(args.repeat):
            for tree, name, argv, _ in jobs:
                wall, cpu = run_once(argv, trees.get(tree, str(ROOT)), tmp)
                walls[tree, name].append(wall)
                cpus[tree, name].append(cpu)

    rows = []
    for tree, name, _, target in jobs:
        w, c = walls[tree, name], cpus[tree, name]
        rows.append(
            {
                "tree": tree,
                "command": name,
                "median_s": statistics.median(w),
                "min_s": min(w),
                "max_s": max(w),
                "cpu_median_s": statistics.median(c),
                "target_s": target,
            }
        )
    by = {(r["tree"], r["command"]): r for r in rows}
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"fresh processes, {args.repeat} runs each after one warm-up, interleaved [s]; load average {load}")
    print()
    header = "| command | median | min | max | CPU median | target |"
    if args.against:
        header += " against: median | this / against |"
    print(header)
    print("|" + " --- |" * (header.count("|") - 1))
    for r in rows:
        if r["tree"] == "against":
            continue
        target = "" if r["target_s"] is None else f"<= {r['target_s']:g}"
        times = f"{r['median_s']:.3f} | {r['min_s']:.3f} | {r['max_s']:.3f} | {r['cpu_median_s']:.3f}"
        line = f"| {r['command']} | {times} | {target} |"
        if args.against:
            other = by.get(("against", r["command"]))
            if other is None:
                line += " | |"
            else:
                line += f" {other['median_s']:.3f} | {r['median_s'] / other['median_s']:.2f} |"
        print(line)
    floor = by["ref", "python -c pass"]["median_s"]
    ctl = by["ref", "import control"]["median_s"]
    print(
        f"\nimport control alone: {ctl:.3f} s median ({ctl - floor:.3f} s over the bare interpreter's "
        f"{floor:.3f} s)"
    )
    print(json.dumps({"repeat": args.repeat, "loadavg": os.getloadavg(), "rows": rows}))


if __name__ == "__main__":
    main()
