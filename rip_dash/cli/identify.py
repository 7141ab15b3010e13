"""``rip-dash identify``: fit plant parameters to a recording (:mod:`rip_dash.identify`;
numba is imported only when it runs).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rip_dash.cli.options import (
    UsageError,
    add_option,
    number,
    read_params_file,
)
from rip_dash.cli.output import (
    print_json,
)
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PARAM_INFO, PRESETS, PlantParams, preset_info

if TYPE_CHECKING:
    pass

__all__ = ["add_identify_command"]


def add_identify_command(sub: Any) -> None:
    p = sub.add_parser(
        "identify",
        allow_abbrev=False,
        help="fit plant parameters to a recording (CSV with columns t, theta, alpha, u)",
        description="Fit plant parameters by least squares to a recording: a CSV whose header names t [s], "
        "theta [rad], alpha [rad, 0 upright] and u [V] (or V); other columns are ignored, so a "
        "'simulate --csv' file is a recording. The model is driven open loop by the recorded voltage "
        "(held between samples) from the recorded initial state (fitted too, unless --no-fit-x0).",
    )
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording")
    add_option(p, "--fit", required=True, metavar="NAMES", help="parameters to fit, e.g. Jeq,eta,Beq,Bp")
    src = p.add_mutually_exclusive_group()
    add_option(
        src,
        "--preset",
        metavar="NAME",
        help=f"start from a built-in preset: {', '.join(PRESETS)} (default paper)",
    )
    add_option(
        src, "--params", metavar="FILE", help="start from a preset or export JSON file (e.g. an earlier -o)"
    )
    add_option(
        p, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper, or the file's)"
    )
    add_option(
        p,
        "--fit-x0",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="fit the initial state too (default), or hold it at its estimate from the first 20 ms",
    )
    add_option(
        p,
        "--horizon",
        metavar="S",
        type=number,
        help="restart the replay every S seconds from a fitted state (default: the whole recording, or "
        "3/lambda when the pendulum is ever upright, lambda its unstable pole)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the result as JSON (fitted, params, rmse, ci95)"
    )
    add_option(
        p, "-o", "--output", metavar="PATH", help="write the fitted plant as a preset file (for --params)"
    )
    p.set_defaults(func=_cmd_identify)


def _identify_base(args: argparse.Namespace) -> tuple[str, PlantParams, int, str | None]:
    """Label, plant, encoder counts and model (None: not stated) the fit starts from."""
    from rip_dash.plant.params import DEFAULT_ENCODER_COUNTS

    if args.params is not None:
        inp = read_params_file(args.params)
        try:
            counts = preset_info(args.params).encoder_counts
        except RipDashError:
            counts = DEFAULT_ENCODER_COUNTS
        return args.params, inp.params, counts, inp.sim.model if inp.sim is not None else None
    name = args.preset if args.preset is not None else "paper"
    info = preset_info(name)
    return name, info.params, info.encoder_counts, None


def _identify_summary(res: Any, label: str) -> str:

    lines = [
        f"rip-dash identify: {res.recording}, {res.samples} samples over {res.duration:g} s;"
        f" {res.model!r} model, starting from {label!r}",
        f"fitted {len(res.names)} parameter(s) in {res.iterations} iterations"
        f" ({res.evaluations} model runs, {res.elapsed:.2f} s): {res.message}",
        f"  {'name':6}{'start':>13}{'fitted':>13}   {'95 % interval':<34}unit",
    ]
    for name, value in res.fitted.items():
        lo, hi = res.ci95[name]
        rel = (hi - lo) / 2 / abs(value) * 100 if value != 0 and math.isfinite(hi - lo) else math.inf
        start = res.to_dict()["base"][name]  # an absent lp or Jp: the uniform rod's
        interval = f"[{lo:.6g}, {hi:.6g}] (+-{rel:.2g} %)" if math.isfinite(rel) else "not determined"
        lines.append(f"  {name:6}{start:>13.6g}{value:>13.6g}   {interval:<34}{PARAM_INFO[name][0]}")
    x0 = ", ".join(f"{v:.5g}" for v in res.x0)
    how = "fitted" if res.x0_fitted else "estimated"
    lines.append(f"initial state [theta, alpha, theta_dot, alpha_dot] ({how}): [{x0}]")
    if res.segments > 1:
        lines.append(
            f"replayed in {res.segments} segments of {res.duration / res.segments:.3g} s (--horizon)"
        )
    lines.append(f"RMSE: theta {res.rmse_theta:.4g} rad, alpha {res.rmse_alpha:.4g} rad")
    lines += [f"warning: {w}" for w in res.warnings]
    return "\n".join(lines) + "\n"


def _cmd_identify(args: argparse.Namespace) -> int:
    from rip_dash.identify import check_fit_names, identify
    from rip_dash.recording import read_recording

    names = check_fit_names(args.fit)  # a bad name fails before the file is read
    label, base, counts, file_model = _identify_base(args)
    model = args.model if args.model is not None else (file_model or "paper")
    recording = read_recording(args.recording)
    res = identify(recording, names, base, model=model, fit_x0=args.fit_x0, horizon=args.horizon)
    if args.output is not None:
        text = res.to_preset_json(Path(args.output).stem, base_label=label, encoder_counts=counts)
        try:
            Path(args.output).write_text(text, encoding="utf-8")
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
            raise UsageError(
                f"cannot write {args.output!r}: {getattr(exc, 'strerror', None) or exc}"
            ) from None
        print(f"wrote {args.output}", file=sys.stderr)
    if args.json:
        print_json(res.to_dict())
    else:
        sys.stdout.write(_identify_summary(res, label))
    return 0
