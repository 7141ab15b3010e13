"""``rip-dash design`` and ``rip-dash export``: the designs of one plant, as a summary or a file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rip_dash import __version__
from rip_dash.cli.options import (
    Inputs,
    UsageError,
    estimator_spec,
    number,
    read_inputs,
    sim_spec,
)
from rip_dash.cli.output import (
    fmt_poles,
    fmt_value,
    fmt_vec,
)
from rip_dash.design import design_all
from rip_dash.plant.params import DEFAULT_ENCODER_COUNTS, PRESETS, preset_info

if TYPE_CHECKING:
    from rip_dash.design import Designs, Estimator, EstimatorSpec

__all__ = ["add_firmware_options", "cmd_design", "cmd_export"]


def add_firmware_options(p: argparse.ArgumentParser) -> None:
    """The options of ``export --format c|arduino`` (the controller is ``--controller``)."""
    g = p.add_argument_group("firmware (--format c or arduino)")
    g.add_argument("--float32", action="store_true", help="single-precision arithmetic (arduino: always)")
    g.add_argument(
        "--theta-limit-deg", type=number, default=90.0, metavar="DEG",
        help="arm-angle limit: beyond it 0 V and FAULT until rip_init (default 90)",
    )  # fmt: skip
    g.add_argument("--force", action="store_true", help="export a controller the scenario does not balance")
    g.add_argument(
        "--link", action="store_true",
        help="arduino: the rig-link firmware (docs/protocol.md: host-armed, 250000 baud, ts >= 2 ms)",
    )  # fmt: skip


def _design_summary(inp: Inputs, d: Designs) -> str:
    s = d.spec
    plant = ", ".join(f"{k} = {v:g}" for k, v in d.params.to_dict().items())
    fsf_how = f"ITAE poles at omega0 = {s.omega0:g} rad/s" if s.poles is None else "user poles"
    pid = d.pid
    max_z = max(abs(complex(z)) for z in pid.closed_loop_poles)
    lines = [
        f"rip-dash {__version__}: designs for preset {inp.preset!r}",
        f"plant: {plant}",
        "state x = [theta, alpha, theta_dot, alpha_dot]; u = -K x [V]",
        "",
        f"FSF ({fsf_how}, Ackermann)",
        f"  K     = {fmt_vec(d.fsf.K)}",
        f"  poles = {fmt_poles(d.fsf.poles)}",
        f"LQR (Q = diag({', '.join(f'{q:g}' for q in s.q)}), R = {s.R:g})",
        f"  K     = {fmt_vec(d.lqr.K)}",
        f"  poles = {fmt_poles(d.lqr.poles)}",
        f"swing-up PD position loop (zeta = {s.zeta:g}, tp = {s.tp:g} s)",
        f"  Kp = {d.swingup.Kp:.4f} V/rad, Kd = {d.swingup.Kd:.4f} V s/rad",
        *_discrete_summary(d),
        f"discrete PID cascade (Ts = {pid.ts:g} s)",
        f"  C1(z) = {pid.Ki:g} (z - {pid.za:g})(z - {pid.zb:g}) / (z (z - 1)) on alpha,"
        f" C2(z) = {pid.Ko:g} (z - {pid.zc:g}) / z on theta",
        f"  closed loop: {pid.stability.upper() if pid.stability == 'unstable' else pid.stability},"
        f" largest |z| = {max_z:.4f}",
        f"  outer loop: gain margin {fmt_value(pid.gain_margin_db, '.2f', 'dB')},"
        f" phase margin {fmt_value(pid.phase_margin_deg, '.2f', 'deg')}",
    ]
    return "\n".join(lines) + "\n"


def _discrete_summary(d: Designs) -> list[str]:
    """The continuous and the discrete FSF/LQR gains side by side."""
    dd = d.discrete
    if dd is None:
        return []
    state = "theta, alpha, theta_dot, alpha_dot" + "".join(f", u[k-{dd.delay - i}]" for i in range(dd.delay))
    lines = [
        f"state feedback at ts_fb = {dd.ts:g} s, continuous (held at ts_fb) and discrete (ZOH model, "
        f"{dd.delay} sample(s) of delay assumed): u = -K [{state}]",
        f"  {'':5}{'continuous K':<44}{'discrete K':<56}max |z|",
    ]
    for name, cont, disc in (("FSF", d.fsf, dd.fsf), ("LQR", d.lqr, dd.lqr)):
        rho = max(abs(complex(z)) for z in disc.poles)
        lines.append(f"  {name:5}{fmt_vec(cont.K):<44}{fmt_vec(disc.K):<56}{rho:.4f}")
    return lines


def _estimators(inp: Inputs, d: Designs, spec: EstimatorSpec) -> tuple[int, float, dict[str, Estimator]]:
    """The estimator for each state-feedback design at ``ts_fb``, with the encoder counts and noise used.

    The counts are the scenario's (a ``--params`` export) or the preset's; the noise is the
    scenario's (0 without one). The estimator of a discrete design is the same (it reads the
    continuous closed-loop poles: :func:`rip_dash.design.compensator.compensator`).
    """
    from rip_dash.controllers import STATE_FEEDBACK
    from rip_dash.design import estimator
    from rip_dash.design.compensator import closed_loop_poles_s

    if inp.sim is not None:
        counts, noise = inp.sim.counts, inp.sim.noise_std
    else:
        counts = preset_info(inp.preset).encoder_counts if inp.preset in PRESETS else DEFAULT_ENCODER_COUNTS
        noise = 0.0
    ests = {}
    for name in STATE_FEEDBACK:
        poles = closed_loop_poles_s(d, name)
        ests[name] = estimator(spec, d.A, d.B, d.spec.ts_fb, poles, counts=counts, noise_std=noise)
    return counts, noise, ests


def _estimator_summary(spec: EstimatorSpec, counts: int, noise: float, ests: dict[str, Estimator]) -> str:
    first = next(iter(ests.values()))
    lines = [
        f"estimator {spec.name!r} at ts_fb = {first.ts:g} s ({counts} counts/rev, noise {noise:g} rad)",
    ]
    if first.R is not None:
        lines.append(f"  Q = {first.Q:g} V^2 (input disturbance), R = {first.R[0, 0]:.4g} I rad^2 per angle")
    for name, est in ests.items():
        lines.append(f"  {name.upper():5}poles (z) = {fmt_poles(est.poles) or 'none: the exact state'}")
    return "\n".join(lines) + "\n"


def cmd_design(args: argparse.Namespace) -> int:
    inp = read_inputs(args)
    spec = estimator_spec(args)
    designs = design_all(inp.params, inp.design)
    est = None if spec is None else _estimators(inp, designs, spec)
    if args.json:
        from rip_dash.export import export_text

        text = export_text("json", designs, inp.sim, inp.preset)
        if est is not None:
            import json

            counts, noise, ests = est
            data = json.loads(text)
            data["estimator"] = {
                "name": spec.name,
                "counts": counts,
                "noise_std": noise,
                **{name: e.to_dict() for name, e in ests.items()},
            }
            text = json.dumps(data, indent=2, allow_nan=False) + "\n"
        sys.stdout.write(text)
    else:
        sys.stdout.write(_design_summary(inp, designs))
        if est is not None:
            sys.stdout.write(_estimator_summary(spec, *est))
    return 0


def _export_firmware(args: argparse.Namespace) -> int:
    from rip_dash.export import write_firmware

    if args.output is None or args.output == "-":
        raise UsageError(f"--format {args.format} writes a folder: give it with -o DIR")
    inp = read_inputs(args)
    sim = sim_spec(args, inp.sim, inp.preset)
    designs = design_all(inp.params, inp.design)
    written = write_firmware(
        args.format, designs, sim, Path(args.output), controller=sim.controller, preset=inp.preset,
        f32=args.float32, theta_limit_deg=args.theta_limit_deg, force=args.force,
        estimator=estimator_spec(args), link=args.link,
    )  # fmt: skip
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from rip_dash.export import FIRMWARE_FORMATS, default_filename, export_text

    if args.format in FIRMWARE_FORMATS:
        return _export_firmware(args)
    filename = default_filename(args.format)  # checks the format first
    inp = read_inputs(args)
    sim = sim_spec(args, inp.sim, inp.preset)  # the export records the model and simulation inputs
    designs = design_all(inp.params, inp.design)
    comp = None
    if args.format in ("m", "py") and sim.controller != "none":  # the compensator the firmware runs
        from rip_dash.firmware.adapter import firmware_compensator

        comp = firmware_compensator(designs, sim, sim.controller, estimator_spec(args))
    text = export_text(args.format, designs, sim, inp.preset, comp=comp)
    if args.output is None or args.output == "-":
        sys.stdout.write(text)
        return 0
    target = Path(args.output)
    try:
        if target.is_dir():
            target = target / filename
        target.write_text(text, encoding="utf-8")
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise UsageError(f"cannot write {str(target)!r}: {getattr(exc, 'strerror', None) or exc}") from None
    print(f"wrote {target}", file=sys.stderr)
    return 0
