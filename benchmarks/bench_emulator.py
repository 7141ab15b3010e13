"""The emulator's timing: how late its samples run, with and without the real-time priority.

Runs ``rip-dash emulate``'s loop in this process for ``--seconds`` at 1 kHz with a host streaming
telemetry over TCP (another process that sends HELLO and a heartbeat every 20 ms and reads
everything),
alternating the normal scheduler and ``SCHED_FIFO`` ``--repeat`` times, and reports per run the
lateness of the samples (p50, p99, p99.9, max [µs]), the samples more than 1 ms late, the missed
deadlines (later than the default limit, once per stall), the pauses (stalls past 20 ms) and the
loop's CPU: its process time over wall time, and per sample [µs]. The ratio line compares the
two schedulers measured in the same run.

    PYTHONPATH=$PWD python benchmarks/bench_emulator.py --seconds 10 --repeat 2
"""

from __future__ import annotations

import argparse
import multiprocessing
import multiprocessing.sharedctypes
import multiprocessing.synchronize
import socket
import time

import numpy as np

from rip_dash.emulator.plant import PlantConfig
from rip_dash.emulator.rig import Emulator, EmulatorConfig
from rip_dash.link.protocol import Frame, FrameDecoder, Msg, encode_frame


def _host(
    port: str, stop: multiprocessing.synchronize.Event, frames: multiprocessing.sharedctypes.Synchronized
) -> None:
    decoder = FrameDecoder()
    host, p = port[len("tcp://") :].rsplit(":", 1)
    s = socket.create_connection((host, int(p)))
    s.settimeout(0.02)
    seq = 0
    s.sendall(encode_frame(Frame(Msg.HELLO, seq, 0)))
    while not stop.is_set():
        seq += 1
        s.sendall(encode_frame(Frame(Msg.HEARTBEAT, seq & 0xFFFF, 0)))
        end = time.monotonic() + 0.02
        while time.monotonic() < end:
            try:
                decoder.feed(s.recv(65536))
            except TimeoutError:
                break
    s.close()
    frames.value = decoder.frames


def run(seconds: float, realtime: bool) -> dict[str, float]:
    emu = Emulator(EmulatorConfig(plant=PlantConfig(), port="tcp://127.0.0.1:0", duration=seconds,
                                  realtime=realtime))  # fmt: skip
    lates: list[float] = []
    emu.lateness = lates
    stop, frames = multiprocessing.Event(), multiprocessing.Value("q", 0)
    th = multiprocessing.Process(target=_host, args=(emu.port, stop, frames), daemon=True)
    th.start()
    c0, w0 = time.process_time(), time.perf_counter()
    stats = emu.run()
    cpu_s, wall = time.process_time() - c0, time.perf_counter() - w0
    cpu = cpu_s / wall
    stop.set()
    th.join()
    a = np.array(lates) * 1e6
    p50, p99, p999, mx = np.percentile(a, [50, 99, 99.9, 100])
    return {"p50": p50, "p99": p99, "p99.9": p999, "max": mx, "over_1ms": float((a > 1000).sum()),
            "missed": stats.missed, "pauses": stats.pauses, "cpu": cpu, "frames": frames.value,
            "us_per_sample": cpu_s / max(stats.samples, 1) * 1e6,
            "granted": stats.realtime}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    rows: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    for _ in range(args.repeat):
        for rt in (False, True):
            r = run(args.seconds, rt)
            rows[rt].append(r)
            print(
                f"{'SCHED_FIFO' if rt else 'normal    '} granted={r['granted']!s:5} late p50 {r['p50']:6.0f} "
                f"p99 {r['p99']:7.0f} p99.9 {r['p99.9']:7.0f} max {r['max']:7.0f} us; >1 ms: "
                f"{r['over_1ms']:5.0f}; missed {r['missed']:.0f}, pauses {r['pauses']:.0f}; CPU "
                f"{100 * r['cpu']:4.1f} % ({r['us_per_sample']:.0f} us a sample); "
                f"telemetry frames {r['frames']:.0f}",
                flush=True,
            )
    med = {rt: float(np.median([r["p99"] for r in rows[rt]])) for rt in rows}
    print(f"p99 lateness, normal / SCHED_FIFO (medians of {args.repeat}): {med[False] / med[True]:.1f}x")


if __name__ == "__main__":
    main()
