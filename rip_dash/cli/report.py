"""``rip-dash report``: the HTML report (:mod:`rip_dash.report.build`) from the command line.

It takes the design and simulation options of ``rip-dash simulate`` (the same option
groups, :mod:`rip_dash.cli.options`; ``--controller`` and the noise ``--seed`` are left out:
the report runs every stabiliser, and ``--seed`` seeds the Monte Carlo, as in
``rip-dash robustness``), the sizes of its sweeps and where they run (``--workers``,
``--dask`` ...). An output path that cannot be written is refused before anything is
computed.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from rip_dash.cli.compare import add_weight_options, stored_designs
from rip_dash.cli.options import (
    UsageError,
    add_design_options,
    add_option,
    add_sim_options,
    integer,
    number,
    read_inputs,
    sim_spec,
)
from rip_dash.cli.sweeps import add_sweep_engine, with_engine

__all__ = ["REPORT_MAX_RUNS", "add_report_command"]

#: Runs of a report's Monte Carlo (samples x 3 stabilisers) and of its three maps: its
#: figures draw every one (about 50 B of HTML a point), and every row is kept.
REPORT_MAX_RUNS = 10**5
REPORT_LIMITS = (
    "Sizes are checked before any work starts (exit 2 with the estimate): at most 10^5 runs "
    "(samples x 3, and map cells x 3: the report draws every one) and 1 h of estimated work "
    "(~0.42 ms per 5 s run at dt = 1 ms per core, benchmarks/bench_sweep.py, scaled by duration/dt)."
)


def add_report_command(sub: Any) -> None:
    """Add the ``report`` command to the subparsers ``sub`` of :func:`rip_dash.cli.build_parser`."""
    from rip_dash.report.options import REPORT_FILENAME
    from rip_dash.report.options import (
        SweepOptions as d,  # its defaults are class attributes: nothing is built
    )

    p = sub.add_parser(
        "report",
        allow_abbrev=False,
        conflict_handler="resolve",  # --q and --r repeat here, as in compare, replacing the design options'
        help="one self-contained HTML report: plant, gains, poles, responses, Table 1, locus, Bode, "
        "robustness, region of attraction and the inputs that reproduce it",
    )
    add_option(
        p,
        "-o",
        "--output",
        metavar="PATH",
        default=REPORT_FILENAME,
        help=f"HTML file (default {REPORT_FILENAME})",
    )
    add_design_options(p)
    add_weight_options(
        p,
        "the design's Q diagonal; repeated: the report compares the LQR of each "
        "(gains, poles, Table 1, responses) and shows the first",
    )
    add_sim_options(
        p, "the scenario every controller runs (and the Monte Carlo's)", omit=("--controller", "--seed")
    )
    g = p.add_argument_group("robustness and region-of-attraction sweeps")
    add_option(
        g,
        "--samples",
        metavar="N",
        type=integer,
        default=d.samples,
        help=f"perturbed plants (default {d.samples})",
    )
    add_option(
        g,
        "--tolerance",
        metavar="PCT",
        type=number,
        default=d.tolerance,
        help=f"+-%% of nominal of every parameter but g (default {d.tolerance:g})",
    )
    add_option(
        g,
        "--seed",
        dest="mc_seed",
        metavar="S",
        type=integer,
        default=d.seed,
        help="seed of the samples (default 0)",
    )
    add_option(
        g,
        "--alpha-deg",
        metavar="LO:HI:N",
        default=d.alpha_deg,
        help=f"alpha0 axis of each map [deg] (default {d.alpha_deg})",
    )
    add_option(
        g,
        "--alpha-dot-deg",
        metavar="LO:HI:N",
        default=d.alpha_dot_deg,
        help=f"alpha_dot0 axis of each map [deg/s] (default {d.alpha_dot_deg})",
    )
    g.add_argument(
        "--no-sweeps", action="store_true", help="leave out the robustness and region of attraction"
    )
    add_sweep_engine(p, REPORT_LIMITS)
    p.set_defaults(func=with_engine(_report))


def _target(path: str) -> Path:
    """The file to write (a directory gets the default name), checked writable before any work."""
    from rip_dash.report.build import REPORT_FILENAME

    target = Path(path)
    try:
        if target.is_dir():
            target = target / REPORT_FILENAME
        parent = target.parent
        problem = None
        if not parent.is_dir():
            problem = f"no directory {str(parent)!r}"
        elif not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
            problem = "permission denied"
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        problem = str(getattr(exc, "strerror", None) or exc)
    if problem is not None:
        raise UsageError(f"cannot write {str(target)!r}: {problem}")
    return target


def _report(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.report.build import SweepOptions, build_report

    target = _target(args.output)
    if args.tolerance < 0:
        raise UsageError(f"--tolerance must be >= 0 %, got {args.tolerance:g}")
    if args.samples < 1:
        raise UsageError(f"--samples must be at least 1, got {args.samples}")
    sweeps: SweepOptions | bool = False
    if not args.no_sweeps:
        sweeps = SweepOptions(args.samples, args.tolerance, args.mc_seed, args.alpha_deg, args.alpha_dot_deg)
    stored: list[Any] = []
    if args.q is not None and len(args.q) > 1:  # several --q: the comparison (stored_designs keeps the 1st)
        _, stored = stored_designs(args)
    else:
        args.q = None if args.q is None else args.q[0]
        args.R = None if args.R is None else _one_r(args.R)
        stored = _stored_in(args.params)  # a report's saved inputs: its comparison again
    inp = read_inputs(args)
    sim = sim_spec(args, inp.sim, inp.preset)
    if not args.no_sweeps:
        _check_sizes(args, sim)
    command = shlex.join(["rip-dash", *getattr(args, "argv", ("report",))])
    text = build_report(
        inp.params,
        inp.design,
        sim,
        sweeps=sweeps,
        preset=inp.preset,
        command=command,
        engine=engine,
        stored=stored,
    )
    try:
        target.write_text(text, encoding="utf-8")
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot write {str(target)!r}: {getattr(exc, 'strerror', None) or exc}") from None
    print(f"wrote {target} ({len(text.encode('utf-8')) / 1e6:.1f} MB)", file=sys.stderr)
    return 0


def _stored_in(path: str | None) -> list[Any]:
    """The stored designs of a ``--params`` JSON export (none in a preset file or without one)."""
    if path is None:
        return []
    from rip_dash.export import load_json

    try:
        return list(load_json(Path(path).read_text(encoding="utf-8")).stored)
    except (OSError, UnicodeDecodeError):  # read_inputs reports the file it cannot read
        return []


def _one_r(rs: list[float]) -> float:
    if len(rs) != 1:
        raise UsageError(f"give one --r for the one --q, got {len(rs)}")
    return rs[0]


def _check_sizes(args: argparse.Namespace, sim: Any) -> None:
    """Refuse report sweeps beyond :data:`REPORT_MAX_RUNS` before any grid is made or run started."""
    from rip_dash.controllers import STABILISERS
    from rip_dash.sweeps.limits import check_sweep
    from rip_dash.sweeps.roa import parse_grid

    alpha, alpha_dot = parse_grid(args.alpha_deg), parse_grid(args.alpha_dot_deg)
    n = len(STABILISERS)
    for runs in (args.samples * n, float(alpha.n) * float(alpha_dot.n) * n):
        check_sweep(runs, sim.duration, sim.dt, max_runs=REPORT_MAX_RUNS, where="in a report")
