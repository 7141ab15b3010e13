"""``rip-dash robustness``, ``roa`` and ``qmap``: sweeps of many runs (:mod:`rip_dash.sweeps.engine`;
numba and dask are imported only when they run).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from rip_dash.cli.options import (
    ESTIMATOR_FIELDS,
    UsageError,
    add_design_options,
    add_estimator_options,
    add_option,
    integer,
    number,
    numbers,
    read_inputs,
    split_list,
)
from rip_dash.cli.output import (
    fmt_value,
    print_json,
)
from rip_dash.controllers import STABILISERS
from rip_dash.design import design_all

if TYPE_CHECKING:
    from rip_dash.sim.simulate import SimSpec

__all__ = ["SIZE_LIMITS", "add_sweep_commands", "add_sweep_engine", "with_engine"]


def _add_sweep_scenario(p: argparse.ArgumentParser, swingup: bool) -> None:
    g = p.add_argument_group("scenario of every run (stabiliser on from t = 0 unless --swingup)")
    if swingup:
        add_option(g, "--swingup", action="store_true", help="energy swing-up and catch before balancing")
        add_option(
            g,
            "--x0",
            metavar="TH,AL,THD,ALD",
            type=numbers(4, "(TH,AL,THD,ALD)"),
            help="initial state [rad, rad, rad/s, rad/s] (default 0,0.0873,0,0)",
        )
        add_option(
            g, "--noise", dest="noise_std", metavar="RAD", type=number, help="std of angle noise [rad]"
        )
        add_option(
            g, "--delay", metavar="S", type=number, help="measurement-to-actuation delay [s] (default 0)"
        )
    add_option(g, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper)")
    add_option(g, "--duration", metavar="S", type=number, help="simulated time of each run [s] (default 5)")
    add_option(g, "--dt", metavar="S", type=number, help="FSF/LQR sample period [s] (default 0.001)")
    add_estimator_options(p)


#: The size limits of :mod:`rip_dash.sweeps.limits`, as the --help text says them.
SIZE_LIMITS = (
    "Sizes are checked before any work starts (exit 2 with the estimate): locally at most 10^7 runs "
    "(~200 B of results each) and 1 h of estimated work (~0.42 ms per 5 s run at dt = 1 ms per core, "
    "from benchmarks/bench_sweep.py, scaled by duration/dt); with --dask at most 10^9 runs, reduced "
    "chunk by chunk; a map at most 10^7 cells; a Q landscape at most 10^5 cells (each designed here)."
)


def add_sweep_engine(p: argparse.ArgumentParser, limits: str = SIZE_LIMITS) -> None:
    """Add the "where the runs go" options (``--workers``, ``--chunk-size``, ``--backend``,
    ``--dask``) to ``p``, the group described by ``limits``."""
    g = p.add_argument_group("where the runs go", limits)
    add_option(g, "--workers", metavar="K", type=integer, help="threads or processes (default: every core)")
    add_option(g, "--chunk-size", metavar="N", type=integer, help="runs per chunk (default 256 locally)")
    add_option(
        g, "--backend", metavar="NAME", default="local", help="local (numba threads, default) or processes"
    )
    add_option(g, "--dask", metavar="ADDR", help="run on Dask: 'local' (a LocalCluster) or tcp://HOST:PORT")


def add_sweep_commands(sub: Any) -> None:
    p = sub.add_parser(
        "robustness", allow_abbrev=False, help="Monte Carlo: nominal gains on perturbed plants"
    )
    add_design_options(p)
    g = p.add_argument_group("Monte Carlo")
    add_option(
        g,
        "--controllers",
        metavar="NAMES",
        default=",".join(STABILISERS),
        help=f"comma-separated (default {','.join(STABILISERS)})",
    )
    add_option(g, "--samples", metavar="N", type=integer, default=500, help="perturbed plants (default 500)")
    add_option(
        g, "--tolerance", metavar="PCT", type=number, default=20.0, help="+-%% of nominal (default 20)"
    )
    add_option(g, "--seed", metavar="S", type=integer, default=0, help="seed of the samples (default 0)")
    add_option(
        g, "--vary", metavar="NAMES", help="comma-separated plant parameters drawn (default all but g)"
    )
    add_option(g, "--worst", metavar="K", type=integer, default=5, help="worst samples listed (default 5)")
    _add_sweep_scenario(p, swingup=True)
    add_sweep_engine(p)
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by controller")
    p.set_defaults(func=with_engine(_robustness))

    p = sub.add_parser("roa", allow_abbrev=False, help="region of attraction of one stabiliser")
    add_design_options(p)
    g = p.add_argument_group("grid (theta = 0 at the start)")
    add_option(
        g,
        "--controller",
        metavar="NAME",
        required=True,
        help=", ".join(STABILISERS[:-1]) + f" or {STABILISERS[-1]}",
    )
    add_option(
        g, "--alpha-deg", metavar="LO:HI:N", default="-40:40:21", help="alpha0 axis [deg] (default -40:40:21)"
    )
    add_option(
        g,
        "--alpha-dot-deg",
        metavar="LO:HI:N",
        default="-400:400:21",
        help="alpha_dot0 axis [deg/s] (default -400:400:21)",
    )
    add_option(
        g, "--theta-dot-deg", metavar="V", type=number, default=0.0, help="theta_dot0 [deg/s] (default 0)"
    )
    _add_sweep_scenario(p, swingup=False)
    add_sweep_engine(p)
    out = p.add_argument_group("output").add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print axes, success[i][j] and area as JSON")
    add_option(out, "--csv", metavar="PATH", help="write alpha_deg,alpha_dot_deg,success,settling_time rows")
    p.set_defaults(func=with_engine(_roa))

    p = sub.add_parser("qmap", allow_abbrev=False, help="a metric of the LQR over two log-spaced weights")
    add_design_options(p)
    g = p.add_argument_group("landscape")
    add_option(
        g, "--weights", metavar="W1,W2", default="q11,q22", help="two of q11..q44, R (default q11,q22)"
    )
    add_option(
        g, "--x", metavar="LO:HI:N", default="0.1:100:9", help="first weight, log-spaced (default 0.1:100:9)"
    )
    add_option(
        g, "--y", metavar="LO:HI:N", default="0.1:100:9", help="second weight, log-spaced (default 0.1:100:9)"
    )
    add_option(
        g,
        "--metric",
        metavar="NAME",
        default="settling_time",
        help="settling_time, peak_voltage, roa_area or success_rate (default settling_time)",
    )
    add_option(
        g, "--samples", metavar="N", type=integer, default=100, help="success_rate: samples (default 100)"
    )
    add_option(
        g, "--tolerance", metavar="PCT", type=number, default=20.0, help="success_rate: +-%% (default 20)"
    )
    _add_sweep_scenario(p, swingup=False)
    add_sweep_engine(p)
    out = p.add_argument_group("output").add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the axes and values[i][j] as JSON")
    add_option(out, "--csv", metavar="PATH", help="write x,y,value rows")
    p.set_defaults(func=with_engine(_qmap))


def _sweep_spec(args: argparse.Namespace, base: SimSpec | None) -> SimSpec:
    from rip_dash.sim.simulate import SimSpec

    names = ("swingup", "x0", "noise_std", "delay", "model", "duration", "dt", *ESTIMATOR_FIELDS)
    changes = {k: getattr(args, k) for k in names if getattr(args, k, None) not in (None, False)}
    spec = base if base is not None else SimSpec()
    return spec.replace(**changes) if changes else spec


def _sweep_options(args: argparse.Namespace) -> dict[str, Any]:
    """run_sweep options and a tqdm progress bar on stderr (shown on a terminal only)."""
    bar: list[Any] = []

    def progress(p: Any) -> None:
        if not bar:
            from tqdm import tqdm

            bar.append(tqdm(total=p.total, unit="run", file=sys.stderr, disable=None, leave=False))
        bar[0].update(p.chunk.stop - p.chunk.start)
        if p.done == p.total:
            bar[0].close()

    dask = args.dask
    if dask is not None and dask != "local":
        from rip_dash.sweeps.dask_engine import connect

        dask, _ = connect(dask, 1)  # first of all: an unreachable scheduler fails before any design
    return {
        "backend": args.backend,
        "workers": args.workers,
        "chunk_size": args.chunk_size,
        "dask": dask,
        "progress": progress,
    }


def with_engine(command: Callable[[argparse.Namespace, dict[str, Any]], int]) -> Callable[..., int]:
    """``command(args, engine)`` as a command: the sweep options (:func:`add_sweep_engine`) made
    first (an unreachable scheduler fails before anything else), a Dask client closed last."""

    def run(args: argparse.Namespace) -> int:
        engine = _sweep_options(args)
        try:
            return command(args, engine)
        finally:
            if engine["dask"] is not None and not isinstance(engine["dask"], str):
                engine["dask"].close()

    return run


def _names(text: str) -> tuple[str, ...]:
    return tuple(n for n in split_list(text) if n)


def _robustness(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.sweeps.limits import check_options
    from rip_dash.sweeps.robustness import check_controllers, robustness

    if args.tolerance < 0:
        raise UsageError(f"--tolerance must be >= 0 %, got {args.tolerance:g}")
    if args.samples < 1:
        raise UsageError(f"--samples must be at least 1, got {args.samples}")
    controllers = check_controllers(_names(args.controllers))
    inp = read_inputs(args)
    spec = _sweep_spec(args, inp.sim)
    check_options(args.samples * len(controllers), spec.duration, spec.dt, engine)  # before any work
    designs = design_all(inp.params, inp.design)
    vary = _names(args.vary) if args.vary is not None else None
    result = robustness(
        designs,
        spec,
        controllers,
        samples=args.samples,
        tolerance=args.tolerance,
        seed=args.seed,
        vary=vary,
        worst=args.worst,
        **engine,
    )
    if args.json:
        print_json(result)
        return 0
    lines = [
        f"{args.samples} plants within +-{args.tolerance:g} % of {inp.preset!r} (seed {args.seed}), "
        f"{spec.duration:g} s each; success: |alpha| < 1 deg and |alpha_dot| < 10 deg/s at the end",
        f"{'controller':<11}{'success':>10}{'settling median/p95 [s]':>26}{'peak |V| median/p95 [V]':>26}",
    ]
    for name, r in result.items():
        st, pv = r["settling_time"], r["peak_voltage"]
        lines.append(
            f"{name:<11}{r['success_rate'] * 100:>9.1f}%"
            f"{fmt_value(st['median'], '.3f'):>14} / {fmt_value(st['p95'], '.3f'):<9}"
            f"{fmt_value(pv['median'], '.2f'):>14} / {fmt_value(pv['p95'], '.2f'):<9}"
        )
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _write_rows(path: str, header: str, rows: Iterator[str]) -> None:
    if path == "-":
        sys.stdout.write(header + "\n" + "".join(row + "\n" for row in rows))
        return
    try:
        with open(path, "w", encoding="utf-8") as f:
            f.write(header + "\n")
            for row in rows:
                f.write(row + "\n")
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot write {path!r}: {getattr(exc, 'strerror', None) or exc}") from None


def _roa(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.sweeps.roa import check_region, parse_grid, region_of_attraction
    from rip_dash.sweeps.robustness import check_controllers

    (controller,) = check_controllers((args.controller,))
    alpha, alpha_dot = parse_grid(args.alpha_deg), parse_grid(args.alpha_dot_deg)
    inp = read_inputs(args)
    spec = _sweep_spec(args, inp.sim)
    check_region(float(alpha.n) * float(alpha_dot.n), spec, engine)  # before the grid is made
    designs = design_all(inp.params, inp.design)
    roa = region_of_attraction(
        designs,
        controller,
        alpha,
        alpha_dot,
        theta_dot_deg=args.theta_dot_deg,
        spec=spec,
        **engine,
    )
    if args.csv is not None:
        _write_rows(
            args.csv,
            "alpha_deg,alpha_dot_deg,success,settling_time",
            (
                f"{a:.17g},{b:.17g},{int(roa.success[i, j])},{roa.settling_time[i, j]:.6g}"
                for i, a in enumerate(roa.alpha_deg)
                for j, b in enumerate(roa.alpha_dot_deg)
            ),
        )
    if args.json:
        print_json(roa.to_dict())
    elif args.csv is None or args.csv != "-":
        print(
            f"{controller}: {roa.fraction * 100:.1f} % of {roa.success.size} starts recovered, "
            f"basin area {roa.area:.4g} deg*deg/s (theta_dot0 = {args.theta_dot_deg:g} deg/s)"
        )
    return 0


def _qmap(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.sweeps.qmap import check_landscape, q_landscape
    from rip_dash.sweeps.roa import parse_grid

    x, y = parse_grid(args.x), parse_grid(args.y)
    weights = _names(args.weights)
    if len(weights) != 2:
        raise UsageError(f"--weights takes two names, got {args.weights!r}")
    inp = read_inputs(args)
    spec = _sweep_spec(args, inp.sim)
    check_landscape(float(x.n) * float(y.n), args.metric, spec, engine, {"samples": args.samples})
    qm = q_landscape(
        inp.params,
        x,
        y,
        metric=args.metric,
        weights=weights,
        design=inp.design,
        spec=spec,
        samples=args.samples,
        tolerance=args.tolerance,
        **engine,
    )
    if args.csv is not None:
        _write_rows(
            args.csv,
            f"{weights[0]},{weights[1]},{args.metric}",
            (
                f"{a:.6g},{b:.6g},{qm.values[i, j]:.6g}"
                for i, a in enumerate(qm.x)
                for j, b in enumerate(qm.y)
            ),
        )
    if args.json or args.csv is None:
        print_json(qm.to_dict())
    return 0
