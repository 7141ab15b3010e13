"""``rip-dash emulate``: a rig emulator behind the link protocol (:mod:`rip_dash.emulator`).

It runs the plant of a preset or a parameter file in real time at the device's sample period, with
the firmware's own device code behind docs/protocol.md, on a pseudo-terminal or a TCP port, and
prints one line ``serving PORT`` (flushed) once it serves. SIGTERM or SIGINT ends it: the log is
flushed, a one-line summary goes to stderr, and it exits 0.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import Any

from rip_dash.cli.options import (
    UsageError,
    add_option,
    integer,
    number,
    numbers,
    read_params_file,
)
from rip_dash.plant.params import PRESETS

__all__ = ["add_emulate_command"]


def add_emulate_command(sub: Any) -> None:
    """Register ``emulate`` on the command line's subparsers."""
    p = sub.add_parser(
        "emulate",
        allow_abbrev=False,
        help="emulate a rig: the plant in real time behind the link protocol, on a pty or a TCP port",
        description="Run the plant in real time (rip_dash's own integrator, with the preset's friction, "
        "encoder quantisation, noise and delay) at the device's sample period, with the firmware's "
        "device code behind the link protocol (docs/protocol.md). Prints 'serving PORT' once it serves; "
        "SIGTERM or Ctrl-C ends it (exit 0).",
    )
    src = p.add_mutually_exclusive_group()
    add_option(src, "--preset", metavar="NAME", help=f"plant preset: {', '.join(PRESETS)} (default paper)")
    add_option(src, "--params", metavar="FILE", help="plant from a preset or export JSON file")
    add_option(
        p, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper, or the file's)"
    )
    add_option(
        p, "--port", default="pty", help="pty (a pseudo-terminal) or tcp://127.0.0.1:PORT, 0 any free port "
        "(default pty)",
    )  # fmt: skip
    add_option(p, "--log", metavar="FILE.csv", help="log every sample (a CSV that rip-dash identify reads)")
    add_option(p, "--seed", metavar="N", type=integer, default=0, help="seed of the noise and the corruption")
    add_option(
        p, "--corrupt", metavar="P", type=number, default=0.0,
        help="flip each byte in both directions with probability P (default 0)",
    )  # fmt: skip
    add_option(
        p, "--x0", metavar="TH,AL,THD,ALD", type=numbers(4, "(TH,AL,THD,ALD)"),
        help="initial state [rad, rad, rad/s, rad/s]; alpha = 0 upright (default: hanging at rest, 0,pi,0,0)",
    )  # fmt: skip
    add_option(
        p, "--duration", metavar="S", type=number, help="stop after S seconds (default: run until stopped)"
    )
    add_option(p, "--ts", metavar="S", type=number, default=0.001, help="sample period [s] (default 0.001)")
    add_option(
        p,
        "--counts",
        metavar="N",
        type=integer,
        help="encoder counts/rev (default: the preset's, 4096 or 2048)",
    )
    add_option(
        p, "--noise", metavar="RAD", type=number, default=0.0, help="std of angle noise [rad] (default 0)"
    )
    add_option(
        p, "--delay", metavar="S", type=number, default=0.0,
        help="delay from the device's command to the motor [s], whole samples (default 0)",
    )  # fmt: skip
    add_option(p, "--substeps", metavar="N", type=integer, default=1, help="RK4 steps per sample (default 1)")
    add_option(
        p, "--watchdog-ms", dest="watchdog_ms", metavar="MS", type=integer, default=100,
        help="the device's heartbeat watchdog [ms] (default 100)",
    )  # fmt: skip
    add_option(
        p, "--theta-limit", dest="theta_limit", metavar="RAD", type=number, default=None,
        help="the device's arm-angle limit [rad] (default 2 pi, one turn)",
    )  # fmt: skip
    add_option(
        p,
        "--late-limit",
        dest="late_limit",
        metavar="S",
        type=number,
        default=None,
        help="a sample later than S [s] is a missed deadline (armed: an OVERRUN fault); default 0.25 "
        "or one period",
    )
    add_option(
        p,
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="run the loop at a real-time priority where the system allows it (default: yes)",
    )
    p.set_defaults(func=_cmd_emulate)


def _plant_config(args: argparse.Namespace) -> Any:
    from rip_dash.emulator.plant import PlantConfig
    from rip_dash.plant.params import DEFAULT_ENCODER_COUNTS, load_preset, preset_info

    model = "paper"
    if args.params is not None:
        inp = read_params_file(args.params)
        params = inp.params
        try:
            counts = preset_info(args.params).encoder_counts  # a preset file's encoder_counts
        except ValueError:
            counts = DEFAULT_ENCODER_COUNTS
        if inp.sim is not None:  # an export: its scenario's model and counts
            model, counts = inp.sim.model, inp.sim.counts
    else:
        name = args.preset if args.preset is not None else "paper"
        params, counts = load_preset(name), preset_info(name).encoder_counts
    counts = args.counts if args.counts is not None else counts
    delay = args.delay / args.ts if args.ts > 0 else 0.0  # a bad --ts: PlantConfig says so
    if not (abs(delay - round(delay)) < 1e-6 and delay >= 0):
        raise UsageError(f"--delay must be whole samples of --ts {args.ts:g} s, got {args.delay:g}")
    return PlantConfig(
        params=params,
        model=args.model if args.model is not None else model,
        ts=args.ts,
        substeps=args.substeps,
        counts_theta=counts,
        counts_alpha=counts,
        noise_std=args.noise,
        delay=round(delay),
        seed=args.seed,
        x0=args.x0 if args.x0 is not None else (0.0, math.pi, 0.0, 0.0),
    )


def _cmd_emulate(args: argparse.Namespace) -> int:
    from rip_dash.emulator.rig import DEFAULT_THETA_LIMIT, Emulator, EmulatorConfig

    config = EmulatorConfig(
        plant=_plant_config(args),
        port=args.port,
        log=args.log,
        corrupt=args.corrupt,
        seed=args.seed,
        duration=args.duration,
        watchdog_ms=args.watchdog_ms,
        theta_limit=DEFAULT_THETA_LIMIT if args.theta_limit is None else args.theta_limit,
        late_limit=args.late_limit,
        realtime=args.realtime,
    )
    stopping: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        stopping.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        emulator = Emulator(config)
        print(f"serving {emulator.port}", flush=True)
        stats = emulator.run(stop=lambda: bool(stopping))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    c = stats.device
    print(
        f"rip-dash emulate: {stats.samples} samples ({stats.samples * config.plant.ts:.3f} s), "
        f"{stats.missed} missed deadlines, {stats.pauses} pauses (latest {stats.worst_late * 1e3:.2f} ms"
        f"{', real-time priority' if stats.realtime else ''}), {stats.hosts} host(s), "
        f"{stats.bytes_in} bytes in, {stats.bytes_out} out, {stats.flipped} flipped; device: "
        f"{c.frames} frames, {c.crc_errors} CRC errors, {c.bad_frames} bad frames, {c.lost} lost, "
        f"{c.naks} NAKs",
        file=sys.stderr,
        flush=True,
    )
    return 0
