"""``rip-dash rig``: a real rig (or ``rip-dash emulate``) over the rig link (docs/protocol.md).

``rig info``
    The device's INFO: firmware version, sample period, counts per rev, limits.
``rig record``
    An open-loop identification experiment (:mod:`rip_dash.link.experiments`) played by the
    device, recorded from its telemetry as a CSV that ``rip-dash identify`` reads.
``rig run``
    A controller designed for the device's own sample period, counts and Vmax
    (:func:`rip_dash.firmware.adapter.firmware_spec`), sent, armed, run and recorded, then
    disarmed.

A missing port, a device that does not answer within ``--timeout`` (2 s), a version mismatch
or a refusal prints one line and exits 2 (:class:`rip_dash.link.client.LinkError`). Only
:mod:`rip_dash.link` (and pyserial) are imported until a command runs; ``rig run`` adds the
designs and the simulator's constants.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import TYPE_CHECKING, Any

from rip_dash.cli.options import (
    UsageError,
    add_design_options,
    add_estimator_options,
    add_option,
    integer,
    number,
)

if TYPE_CHECKING:
    from rip_dash.firmware.spec import FirmwareSpec
    from rip_dash.link.client import DeviceInfo, Recorder, RigLink

__all__ = ["add_rig_command"]

#: Samples of rest kept in a recording before the experiment starts (the fit's first 20 ms).
PRE_SAMPLES = 50


def _port_options(p: argparse.ArgumentParser) -> None:
    add_option(
        p, "--port", required=True, metavar="DEV",
        help="the rig's port: a serial device (/dev/ttyACM0), a pty path or tcp://HOST:PORT",
    )  # fmt: skip
    add_option(
        p, "--timeout", type=number, default=2.0, metavar="S",
        help="seconds to wait for the device's answer (default 2)",
    )  # fmt: skip
    add_option(p, "--baudrate", type=integer, default=921600, metavar="BAUD", help="serial speed (921600)")


def add_rig_command(sub: Any) -> None:
    """Register ``rig info|record|run`` on the command line's subparsers."""
    rig = sub.add_parser("rig", allow_abbrev=False, help="talk to a rig (or rip-dash emulate) over the link")
    cmds = rig.add_subparsers(dest="rig_command", metavar="RIG_COMMAND", parser_class=type(rig))
    rig.set_defaults(func=_no_subcommand)

    p = cmds.add_parser("info", allow_abbrev=False, help="the device's firmware, sample period and limits")
    _port_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_info)

    p = cmds.add_parser(
        "record", allow_abbrev=False, help="play an open-loop experiment and record it (a CSV for identify)"
    )
    _port_options(p)
    add_option(p, "--experiment", required=True, metavar="NAME", help="steps, prbs or chirp")
    add_option(p, "--amplitude", required=True, type=number, metavar="V", help="largest voltage [V]")
    add_option(p, "--duration", required=True, type=number, metavar="S", help="length [s]")
    add_option(p, "--seed", type=integer, default=0, metavar="N", help="seed of steps and prbs (default 0)")
    add_option(p, "-o", "--output", required=True, metavar="PATH", help="the recording (CSV)")
    p.set_defaults(func=_cmd_record)

    p = cmds.add_parser(
        "run", allow_abbrev=False, help="send a controller, arm it, run and record, then disarm"
    )
    _port_options(p)
    add_design_options(p)
    add_estimator_options(p)
    g = p.add_argument_group("the run")
    add_option(g, "--controller", required=True, metavar="NAME", help="stabiliser: fsf, lqr or pid")
    add_option(
        g, "--swingup", action=argparse.BooleanOptionalAction, default=False,
        help="energy swing-up from hanging, then catch (default: balance only, armed near upright)",
    )  # fmt: skip
    add_option(
        g, "--discrete", action=argparse.BooleanOptionalAction, default=None,
        help="FSF/LQR: the discrete gains at the device's period instead of the continuous ones held",
    )  # fmt: skip
    add_option(g, "--duration", required=True, type=number, metavar="S", help="how long to run [s]")
    add_option(
        g, "--theta-limit-deg", type=number, default=90.0, metavar="DEG",
        help="the controller's arm-angle limit (the device keeps its own as well; default 90)",
    )  # fmt: skip
    add_option(g, "-o", "--output", metavar="PATH", help="write the run's telemetry as CSV")
    g.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    p.set_defaults(func=_cmd_run)


def _no_subcommand(args: argparse.Namespace) -> int:
    raise UsageError("choose a rig command: info, record or run (see rip-dash rig --help)")


def _duration(value: float, name: str = "--duration") -> float:
    if not (math.isfinite(value) and 0 < value <= 86400):
        raise UsageError(f"{name} must be in (0, 86400] s, not {value:g}")
    return value


def _open(args: argparse.Namespace) -> RigLink:
    from rip_dash.link.client import RigLink

    if not (math.isfinite(args.timeout) and 0 < args.timeout <= 60):
        raise UsageError(f"--timeout must be in (0, 60] s, not {args.timeout:g}")
    return RigLink(args.port, timeout=args.timeout, baudrate=args.baudrate)


def _ready(link: RigLink) -> None:
    """A latched fault is cleared (said on stderr); an armed rig is refused. Returns after 20
    samples of telemetry: the device arms only after 16 samples at rest, so a command that arms
    right after connecting to a device that just started would be refused."""
    from rip_dash.link.protocol import LinkMode
    from rip_dash.link.readings import fault_names

    tel = link.wait_telemetry(after=link.telemetry_count + 20)
    if tel.mode is LinkMode.FAULT:
        print(
            f"rip-dash rig: clearing the latched fault(s) {fault_names(tel.faults)} (DISARM)", file=sys.stderr
        )
        link.disarm()
    elif tel.mode is not LinkMode.OFF:
        mode = getattr(tel.mode, "name", tel.mode)
        raise UsageError(f"the rig is armed ({mode}): disarm it first (is another host running it?)")


def _info_text(info: DeviceInfo, port: str) -> str:
    return (
        f"rig at {port}: firmware {info.fw_major}.{info.fw_minor}, protocol version 1\n"
        f"  sample period   {info.ts_us} µs ({1e6 / info.ts_us:g} Hz)\n"
        f"  encoder counts  {info.counts_theta} (arm), {info.counts_alpha} (pendulum) per rev\n"
        f"  Vmax            {info.vmax:g} V\n"
        f"  arm limit       {math.degrees(info.theta_limit):g} deg\n"
        f"  watchdog        {info.watchdog_ms} ms\n"
        f"  controller      {'loaded' if info.controller_loaded else 'none'} (at most {info.max_nc} states)\n"
        f"  open-loop buffer {info.ol_capacity} samples\n"
    )


def _cmd_info(args: argparse.Namespace) -> int:
    with _open(args) as link:
        info = link.info
        assert info is not None
        if args.json:
            print(json.dumps(info.to_dict(), sort_keys=True))
        else:
            sys.stdout.write(_info_text(info, args.port))
    return 0


def _experiment_span(rec: Recorder) -> tuple[int, int]:
    """The samples of the experiment: PRE_SAMPLES before its first open-loop sample to its end."""
    from rip_dash.link.protocol import LinkMode

    mode = rec.arrays()["mode"]
    played = [k for k, m in enumerate(mode) if m == int(LinkMode.OPEN_LOOP)]
    if not played:
        raise UsageError("the rig played no open-loop sample (its telemetry never showed OPEN_LOOP)")
    return max(0, played[0] - PRE_SAMPLES), min(len(mode), played[-1] + 2)


def _cmd_record(args: argparse.Namespace) -> int:
    from rip_dash.link.experiments import experiment

    _duration(args.duration)
    with _open(args) as link:
        info = link.info
        assert info is not None
        volts = experiment(args.experiment, args.amplitude, args.duration, info.ts, args.seed)
        if args.amplitude > info.vmax:
            print(f"rip-dash rig: the device clamps to its Vmax of {info.vmax:g} V", file=sys.stderr)
        _ready(link)
        with link.recorder() as rec:
            link.wait_telemetry(after=link.telemetry_count + PRE_SAMPLES)
            link.play_open_loop(volts)
        start, stop = _experiment_span(rec)
        rows = rec.write_csv(args.output, start, stop)
        s = link.stats
    print(
        f"wrote {args.output}: {rows} samples ({args.experiment}, {args.amplitude:g} V, "
        f"{args.duration:g} s); link: {s.lost} frames lost, {s.crc_errors} CRC errors, {s.overruns} overruns",
        file=sys.stderr,
    )
    return 0


def _rig_spec(args: argparse.Namespace, info: DeviceInfo) -> FirmwareSpec:
    """The controller for the device: its sample period, counts and Vmax (the plant's Vmax)."""
    import dataclasses

    from rip_dash.cli.options import estimator_spec, read_inputs, sim_spec
    from rip_dash.design import design_all
    from rip_dash.firmware.adapter import firmware_spec

    inp = read_inputs(args)
    ts = info.ts
    asked = inp.design.ts if args.controller == "pid" else inp.design.ts_fb
    if not math.isclose(asked, ts, rel_tol=1e-9):  # said aloud: the dashboard's Live tab refuses instead
        print(
            f"rip-dash rig: the {args.controller} is designed for the device's sample period of "
            f"{ts * 1e3:g} ms, not the design's {asked * 1e3:g} ms",
            file=sys.stderr,
        )
    design = inp.design.replace(ts_fb=ts, **({"ts": ts} if args.controller == "pid" else {}))
    params = inp.params.replace(Vmax=info.vmax)
    scenario = argparse.Namespace(**vars(args))  # the run's duration is not the scenario's
    scenario.duration = None
    scenario.x0 = (0.0, math.pi, 0.0, 0.0) if args.swingup else None
    sim = sim_spec(scenario, inp.sim, inp.preset).replace(
        controller=args.controller, dt=ts, counts=info.counts_theta, quantize=True
    )
    spec = firmware_spec(
        design_all(params, design), sim, args.controller,
        estimator=estimator_spec(args), theta_limit_deg=args.theta_limit_deg,
    )  # fmt: skip
    if info.counts_alpha != spec.counts_alpha:
        spec = dataclasses.replace(spec, counts_alpha=info.counts_alpha)
    return spec


def _summary(rec: Recorder, start: int, spec: FirmwareSpec, link: RigLink) -> dict[str, Any]:
    import numpy as np

    from rip_dash.link.protocol import LinkMode

    a = rec.arrays(start)
    t = a["t"] - a["t"][0] if a["t"].size else a["t"]
    bal = a["mode"] == int(LinkMode.BALANCE)
    caught = float(t[np.argmax(bal)]) if bal.any() else None
    alpha = (a["alpha"] + np.pi) % (2 * np.pi) - np.pi
    last = t >= (t[-1] - 1.0) if t.size else bal
    s = link.stats
    return {
        "controller": spec.name,
        "samples": int(t.size),
        "caught_at": caught,
        "balanced": bool(t.size and bal[last].all()),
        "alpha_max_last_s_deg": float(np.degrees(np.abs(alpha[last]).max())) if t.size else None,
        "volts_max": float(np.abs(a["volts"]).max()) if t.size else 0.0,
        "final_mode": LinkMode(int(a["mode"][-1])).name if t.size else None,
        "faults": int(a["faults"].max()) if t.size else 0,
        "link": {"lost": s.lost, "crc_errors": s.crc_errors, "overruns": s.overruns,
                 "rtt_p50_ms": s.rtt_p50 * 1e3, "rtt_p99_ms": s.rtt_p99 * 1e3},
    }  # fmt: skip


def _run_for(link: RigLink, duration: float) -> int:
    """Wait ``duration`` [s] of device time, or until a fault; the faults seen (0: none)."""
    first = link.wait_telemetry()
    end = first.t + duration
    while True:
        tel = link.wait_telemetry()
        if tel.faults:
            return int(tel.faults)
        if tel.t >= end:
            return 0
        time.sleep(0.02)


def _cmd_run(args: argparse.Namespace) -> int:
    from rip_dash.link.readings import fault_names

    _duration(args.duration)
    with _open(args) as link:
        info = link.info
        assert info is not None
        spec = _rig_spec(args, info)
        _ready(link)
        link.send_controller(spec)
        with link.recorder() as rec:
            link.wait_telemetry()
            start = len(rec)
            link.arm()
            try:
                faults = _run_for(link, args.duration)
            finally:
                rec.stop()  # the run ends here: its last sample is still armed
                link.disarm()
        if args.output:
            rec.write_csv(args.output, max(0, start - PRE_SAMPLES))
        summary = _summary(rec, start, spec, link)
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        caught = summary["caught_at"]
        print(
            f"{spec.name} on the rig for {args.duration:g} s: "
            + (f"caught at t = {caught:.3f} s, " if caught is not None else "never balanced, ")
            + ("balanced to the end" if summary["balanced"] else f"ended in {summary['final_mode']}")
            + f"; peak |V| {summary['volts_max']:.2f} V; link: {summary['link']['lost']} frames lost, "
            f"{summary['link']['crc_errors']} CRC errors"
        )
    if faults:
        raise UsageError(f"the rig faulted ({fault_names(faults)}) and was disarmed")
    return 0
