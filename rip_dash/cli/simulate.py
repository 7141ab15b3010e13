"""``rip-dash simulate``: one nonlinear closed-loop run, its metrics and its trajectory as CSV."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from rip_dash.cli.options import (
    UsageError,
    read_inputs,
    sim_spec,
)
from rip_dash.cli.output import (
    fmt_value,
    print_json,
)
from rip_dash.design import design_all

if TYPE_CHECKING:
    pass

__all__ = ["cmd_simulate"]


_CSV_CHUNK = 50_000  # rows formatted at a time: a 10^7-sample run is never one string in memory


def _csv_chunks(result: Any) -> Iterator[str]:
    from rip_dash.sim.simulate import MODE_NAMES

    yield "t,theta,alpha,theta_dot,alpha_dot,u,mode\n"
    for k0 in range(0, result.t.size, _CSV_CHUNK):
        part = slice(k0, k0 + _CSV_CHUNK)
        t, x, u = result.t[part].tolist(), result.x[part].tolist(), result.u[part].tolist()
        names = [MODE_NAMES[m] for m in result.mode[part].tolist()]
        yield "".join(
            f"{tk:.6f},{th:.10g},{al:.10g},{thd:.10g},{ald:.10g},{uk:.10g},{name}\n"
            for tk, (th, al, thd, ald), uk, name in zip(t, x, u, names, strict=True)
        )


def _write_csv(result: Any, target: str) -> None:
    if target == "-":
        for chunk in _csv_chunks(result):
            sys.stdout.write(chunk)
        return
    try:
        with open(target, "w", encoding="utf-8") as f:
            for chunk in _csv_chunks(result):
                f.write(chunk)
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise UsageError(f"cannot write {target!r}: {getattr(exc, 'strerror', None) or exc}") from None


def _metrics_summary(result: Any, metrics: Any) -> str:
    spec = result.spec
    lines = [
        f"simulated {spec.duration:g} s of the {spec.model!r} model, controller {spec.controller!r}"
        + (" with swing-up" if spec.swingup else "")
        + f": {result.status}, {result.message}",
        f"peak |V| = {fmt_value(metrics.peak_voltage, '.3f', 'V')},"
        f" catch time = {fmt_value(metrics.catch_time, '.3f', 's')}",
        f"{'':8}{'rise [s]':>10}{'settle [s]':>12}{'overshoot [%]':>15}"
        f"{'ss error [deg]':>16}{'peak [deg]':>12}",
    ]
    for name in ("alpha", "theta"):
        m = getattr(metrics, name)
        lines.append(
            f"{name:8}{fmt_value(m.rise_time, '.4f'):>10}{fmt_value(m.settling_time, '.4f'):>12}"
            f"{fmt_value(m.overshoot, '.2f'):>15}{fmt_value(m.ss_error, '.4f'):>16}"
            f"{fmt_value(m.peak, '.3f'):>12}"
        )
    return "\n".join(lines) + "\n"


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.json and args.csv == "-":
        raise UsageError("--csv - and --json both write to stdout; give --csv a file name")
    inp = read_inputs(args)
    spec = sim_spec(args, inp.sim, inp.preset)
    from rip_dash.results.metrics import table1
    from rip_dash.sim.simulate import simulate, simulate_plant

    if spec.controller == "none":  # the plant alone: no design, so any legal plant (eta = 0 too)
        result = simulate_plant(inp.params, spec)
    else:
        result = simulate(design_all(inp.params, inp.design), spec)
    metrics = table1(result)
    if args.csv is not None:
        _write_csv(result, args.csv)
    if args.json:
        print_json(
            {
                "status": result.status,
                "message": result.message,
                "balanced": result.balanced,
                "catch_times": list(result.catch_times),
                "metrics": metrics.to_dict(),
                "samples": int(result.t.size),
                "final_time": float(result.t[-1]) if result.t.size else None,
                "final_state": result.x[-1] if result.t.size else None,
                "preset": inp.preset,
                "params": inp.params.to_dict(),
                "design": inp.design.to_dict(),
                "sim": spec.to_dict(),
            }
        )
    elif args.csv != "-":
        sys.stdout.write(_metrics_summary(result, metrics))
    return 0
