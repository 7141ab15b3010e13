"""The ``rip-dash`` command line (also ``python -m rip_dash``).

Commands
--------
``design``
    Every design of the paper for one plant; ``--json`` prints one JSON object
    (the same as ``export --format json``), otherwise a readable summary.
``simulate``
    One nonlinear closed-loop run: metrics and status (``--json``), and the
    trajectory as CSV (``--csv PATH`` or ``--csv -`` for stdout).
``export``
    Gains and design inputs as JSON, a MATLAB/Octave script, a C header or a
    Python module (:mod:`rip_dash.export`).
``identify``
    Fit plant parameters to a recording of the rig (:mod:`rip_dash.identify`): the fitted
    values with 95 % intervals and the RMSE (``--json``), and a preset file (``-o``).
``robustness``, ``roa``, ``qmap``
    Sweeps: Monte Carlo robustness of the nominal gains, the region of attraction of a
    stabiliser, a metric of the LQR over two weights (:mod:`rip_dash.sweeps.engine`).
``report``
    One self-contained HTML report of the designs, runs and sweeps, with the inputs that
    reproduce it (:mod:`rip_dash.report.build`).
``compare``
    The LQR for several Q (and R) side by side (:mod:`~rip_dash.cli.compare`).
``lab``
    Guided labs: ``list``, ``check`` and ``grade`` (:mod:`~rip_dash.cli.lab`, :mod:`rip_dash.lab`).
``rig``
    A rig over the serial link: ``info``, ``record`` and ``run`` (:mod:`~rip_dash.cli.rig`).
``emulate``
    A rig emulator: the plant in real time behind the link protocol (:mod:`rip_dash.emulator`).
``serve``
    The browser dashboard (:mod:`rip_dash.ui`, imported only here).

Bad input of any kind prints one line ``rip-dash: error: <what is wrong>`` to
stderr and exits with status 2.

Start-up time is most of a command's time (``benchmarks/bench_startup.py``), so each
command imports only what it uses: ``--help`` and a bad argument import neither scipy nor
numba nor the designs (:mod:`rip_dash.design` loads its parts on first use); ``design``
adds scipy.linalg but not numba, which only ``simulate`` and the scenario that ``export``
records need. No command imports python-control or matplotlib, and only the report, the
sweeps and ``serve`` import plotly, dask, tqdm or viser
(``tests/test_cli.py`` checks the hot ones).

One module per command (:mod:`~rip_dash.cli.design` with ``export``, :mod:`~rip_dash.cli.simulate`,
:mod:`~rip_dash.cli.identify`, :mod:`~rip_dash.cli.serve`, :mod:`~rip_dash.cli.sweeps`,
:mod:`~rip_dash.cli.report`); the option
groups and inputs they share are in :mod:`~rip_dash.cli.options`.
"""

from __future__ import annotations

import argparse
import os
import sys

from rip_dash import __version__
from rip_dash.cli.compare import add_compare_command
from rip_dash.cli.design import add_firmware_options, cmd_design, cmd_export
from rip_dash.cli.emulate import add_emulate_command
from rip_dash.cli.identify import add_identify_command
from rip_dash.cli.lab import add_lab_command
from rip_dash.cli.options import (
    Parser,
    UsageError,
    add_design_options,
    add_estimator_options,
    add_option,
    add_sim_options,
    glue_negative_values,
    integer,
)
from rip_dash.cli.report import add_report_command
from rip_dash.cli.rig import add_rig_command
from rip_dash.cli.serve import add_class_options, cmd_serve
from rip_dash.cli.simulate import cmd_simulate
from rip_dash.cli.sweeps import add_sweep_commands
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PRESETS

__all__ = ["build_parser", "main"]


PROG = "rip-dash"
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """The ``rip-dash`` argument parser."""
    parser = Parser(
        prog=PROG,
        allow_abbrev=False,
        description="Rotary inverted pendulum (Furuta pendulum): designs, simulation, export and dashboard "
        "(Kumar & Rao's paper, reproduced).",
        epilog="Vector options take comma-separated numbers, negative ones included: --pid-outer=-15,0.94 "
        "or --pid-outer -15,0.94. All numbers are SI units (rad, s, V).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    p = sub.add_parser("design", allow_abbrev=False, help="compute FSF, LQR, swing-up and PID designs")
    add_design_options(p)
    add_estimator_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("simulate", allow_abbrev=False, help="simulate the nonlinear closed loop")
    add_design_options(p)
    add_sim_options(p, "simulation")
    add_estimator_options(p)
    out = p.add_argument_group("output")
    add_option(out, "--csv", metavar="PATH", help="write the trajectory as CSV to PATH ('-' for stdout)")
    out.add_argument("--json", action="store_true", help="print metrics and status as JSON")
    p.set_defaults(func=cmd_simulate)
    add_identify_command(sub)

    p = sub.add_parser("export", allow_abbrev=False, help="export gains and design inputs")
    add_option(
        p,
        "--format",
        required=True,
        metavar="FMT",
        help="json, m (MATLAB/Octave), h (C header), py (Python); c (C99 controller) or arduino (sketch) "
        "write a folder -o DIR",
    )
    add_option(
        p, "-o", "--output", metavar="PATH", help="output file (default: stdout); a folder for c, arduino"
    )
    add_firmware_options(p)
    add_design_options(p)
    add_estimator_options(p)
    add_sim_options(p, "simulation inputs recorded in the export")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("serve", allow_abbrev=False, help="start the browser dashboard")
    add_option(
        p, "--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1; 0.0.0.0 for all)"
    )
    add_option(p, "--port", type=integer, default=8080, help="TCP port (default 8080)")
    add_option(
        p,
        "--preset",
        metavar="NAME",
        default="paper",
        help=f"initial preset: {', '.join(PRESETS)} (default paper)",
    )
    p.add_argument("--shared", action="store_true", help="one shared set of controls for every browser tab")
    add_option(
        p,
        "--workers",
        type=integer,
        metavar="N",
        default=None,
        help="worker processes, each serving some of the tabs (default: the number of cores)",
    )
    add_option(
        p, "--lab", metavar="FILE|NAME", default=None, help="every tab starts in this lab (rip-dash lab list)"
    )
    add_class_options(p)
    p.set_defaults(func=cmd_serve)
    add_sweep_commands(sub)
    add_report_command(sub)
    add_compare_command(sub)
    add_lab_command(sub)
    add_rig_command(sub)
    add_emulate_command(sub)
    return parser


# --- entry point ----------------------------------------------------------------------


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    """Run ``rip-dash`` with ``argv`` (default ``sys.argv[1:]``).

    Parameters
    ----------
    argv : list of str, optional
        Arguments after the program name.

    Returns
    -------
    int
        Exit status: 0 on success, 2 on bad input (after printing one line
        ``rip-dash: error: ...`` to stderr).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(glue_negative_values(argv))
        args.argv = tuple(argv)  # the command line, which the report shows
        if args.command is None:
            raise UsageError(
                "choose a command: design, simulate, export, identify, robustness, roa, qmap, report, "
                "compare, lab, rig, emulate or serve (see rip-dash --help)"
            )
        return int(args.func(args))
    except SystemExit as exc:  # --help and --version
        return exc.code if isinstance(exc.code, int) else 0
    except BrokenPipeError:  # e.g. `rip-dash simulate --csv - | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except RipDashError as exc:  # UsageError, ParamError, DesignError, SimError, ExportError
        return _fail(_one_line(exc))
    except KeyboardInterrupt:
        return 130
