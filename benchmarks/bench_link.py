"""The rig link's figures: round trip, frames lost and the host's CPU while streaming.

Starts ``rip-dash emulate`` (the firmware's own C behind the protocol; ``--preset paper``, its
1 ms sample period: telemetry at 1 kHz) on a pty, opens it with :class:`RigLink` and streams for
``--minutes`` (default 10) with a subscriber that keeps every frame, as the dashboard's *Live rig*
tab does. Reports:

* the round trip, a command (here every HEARTBEAT, 50 a second) to the first telemetry frame
  that acknowledges it (``ack_seq``): p50, p99 and max [ms], and as a multiple of the sample
  period;
* frames lost (gaps in the device's ``seq``), CRC errors and bad frames, against the frames
  the device sent (its sample count over the window);
* the host's CPU share: the process time of this process (reader and heartbeat threads and the
  subscriber) over the wall time, as a share of one core. The baseline, measured in the same
  run just before the link opens, on the same port and stream, is a bare reader: pyserial, a
  ``HELLO``, then select-and-read of every byte for ``--baseline-s`` (default 10 s) with no
  decoding; the ratio is what the decoding, the bookkeeping and the heartbeats cost over it.

Usage::

    PYTHONPATH=$PWD python benchmarks/bench_link.py                 # 10 minutes
    PYTHONPATH=$PWD python benchmarks/bench_link.py --minutes 1 --port tcp
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from rip_dash.emulator import spawn
from rip_dash.link.client import RigLink


def _raw_share(port: str, seconds: float) -> tuple[float, int]:
    """CPU share of a bare reader of the port's stream over ``seconds``, and the bytes it read."""
    import select

    import serial

    from rip_dash.link.client import serial_url
    from rip_dash.link.protocol import Frame, Msg, encode_frame

    ser = serial.serial_for_url(serial_url(port), timeout=0)
    try:
        ser.write(encode_frame(Frame(int(Msg.HELLO), 0, 0)))
        n = 0
        w0, c0 = time.perf_counter(), time.process_time()
        while time.perf_counter() - w0 < seconds:
            if select.select([ser.fileno()], [], [], 0.05)[0]:
                n += len(ser.read(1 << 16))
        return (time.process_time() - c0) / (time.perf_counter() - w0), n
    finally:
        ser.close()


def measure(minutes: float, port: str, preset: str, baseline_s: float) -> dict[str, float]:
    """Stream for ``minutes`` and return the figures (module docstring)."""
    with spawn(preset=preset, port="pty" if port == "pty" else "tcp://127.0.0.1:0") as served:
        raw, raw_bytes = _raw_share(served, baseline_s)
        with RigLink(served) as link:
            frames: list = []
            link.subscribe(frames.append)
            link.wait_telemetry(after=link.telemetry_count + 200)  # settled
            s0, first = link.stats, link.latest
            w0, c0 = time.perf_counter(), time.process_time()
            rtts: list[float] = []
            end = w0 + 60.0 * minutes
            while time.perf_counter() < end:
                time.sleep(min(1.0, max(0.0, end - time.perf_counter())))
                rtts.extend(link.rtt_samples(clear=True))
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            s1, last = link.stats, link.latest
    assert first is not None and last is not None and link.info is not None
    sent = round((last.t - first.t) / link.info.ts)  # the device's samples over the window
    got = s1.telemetry - s0.telemetry
    r = np.array(rtts) * 1e3
    ts_ms = link.info.ts * 1e3
    return {
        "minutes": wall / 60.0,
        "sample_period_ms": ts_ms,
        "rtt_count": int(r.size),
        "rtt_p50_ms": float(np.percentile(r, 50)),
        "rtt_p99_ms": float(np.percentile(r, 99)),
        "rtt_max_ms": float(r.max()),
        "rtt_p50_samples": float(np.percentile(r, 50) / ts_ms),
        "rtt_p99_samples": float(np.percentile(r, 99) / ts_ms),
        "frames_sent": sent,
        "frames_received": got,
        "frames_lost": s1.lost - s0.lost,
        "crc_errors": s1.crc_errors - s0.crc_errors,
        "bad_frames": s1.bad_frames - s0.bad_frames,
        "device_overruns": last.overruns - first.overruns,
        "host_cpu_share": cpu / wall,
        "raw_reader_cpu_share": raw,
        "raw_reader_bytes_per_s": raw_bytes / baseline_s,
        "cpu_ratio_to_raw_reader": (cpu / wall) / raw if raw > 0 else float("inf"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="streaming time (default 10)")
    ap.add_argument("--port", choices=("pty", "tcp"), default="pty", help="the emulator's transport")
    ap.add_argument("--preset", default="paper", help="the emulated plant (default paper: 1 ms)")
    ap.add_argument("--baseline-s", type=float, default=10.0, help="bare reader baseline length [s]")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    res = measure(a.minutes, a.port, a.preset, a.baseline_s)
    if a.json:
        print(json.dumps(res, sort_keys=True))
        return 0
    minutes, ts = res["minutes"], res["sample_period_ms"]
    print(f"rig link over a {a.port}, preset {a.preset}, {minutes:.2f} min at {ts:g} ms")
    print(
        f"  round trip   p50 {res['rtt_p50_ms']:.3f} ms, p99 {res['rtt_p99_ms']:.3f} ms, max "
        f"{res['rtt_max_ms']:.3f} ms ({res['rtt_p50_samples']:.2f} / {res['rtt_p99_samples']:.2f} samples; "
        f"{res['rtt_count']} commands)"
    )
    print(
        f"  frames       {res['frames_received']} received of {res['frames_sent']} sent: "
        f"{res['frames_lost']} lost, {res['crc_errors']} CRC errors, {res['bad_frames']} bad; "
        f"{res['device_overruns']} device overruns"
    )
    print(
        f"  host CPU     {100 * res['host_cpu_share']:.2f} % of a core while streaming "
        f"(a bare reader of the same stream: {100 * res['raw_reader_cpu_share']:.2f} %, "
        f"{res['raw_reader_bytes_per_s']:.0f} B/s; ratio {res['cpu_ratio_to_raw_reader']:.2f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
