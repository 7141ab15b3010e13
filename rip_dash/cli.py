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
``report``
    One self-contained HTML report of the designs, runs and sweeps, with the inputs that
    reproduce it (:mod:`rip_dash.cli_report`, :mod:`rip_dash.report`).
``serve``
    The browser dashboard (:mod:`rip_dash.ui`, imported only here).

Bad input of any kind prints one line ``rip-dash: error: <what is wrong>`` to
stderr and exits with status 2. The numba-compiled simulator is imported only
by ``simulate``, so ``design`` starts quickly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from rip_dash import __version__
from rip_dash.design import DesignSpec, default_design, design_all
from rip_dash.errors import RipDashError
from rip_dash.params import PARAM_INFO, PRESETS, PlantParams, load_preset, preset_info

if TYPE_CHECKING:
    from rip_dash.design import Designs
    from rip_dash.simulate import SimSpec

__all__ = ["main"]

PROG = "rip-dash"
EXIT_USAGE = 2

#: Long options that take a value; a following token such as ``-15,0.94`` is
#: then glued to them (``--pid-outer=-15,0.94``) so argparse does not take it
#: for an option.
_VALUE_OPTIONS: set[str] = set()
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


class UsageError(RipDashError):
    """Bad command-line input; its message is printed as one line."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises :class:`UsageError` instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


# --- value parsers (argparse ``type=``) ---------------------------------------


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _integer(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",")]


def _numbers(n: int, names: str) -> Callable[[str], tuple[float, ...]]:
    """Parser of exactly ``n`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        parts = _split(text)
        if len(parts) != n:
            raise argparse.ArgumentTypeError(
                f"expected {n} comma-separated numbers {names}, got {len(parts)} in {text!r}"
            )
        return tuple(_number(p) for p in parts)

    parse.__name__ = f"{n} numbers"
    return parse


def _complex(text: str) -> complex:
    try:
        value = complex(re.sub(r"i$", "j", text.replace(" ", "")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number such as -5 or -3+4j, got {text!r}") from None
    if not (math.isfinite(value.real) and math.isfinite(value.imag)):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _poles(text: str) -> tuple[complex, ...]:
    return tuple(_complex(p) for p in _split(text))


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


# --- parser -------------------------------------------------------------------


def _add(group: Any, *flags: str, **kwargs: Any) -> argparse.Action:
    action = group.add_argument(*flags, **kwargs)
    if action.nargs != 0:
        _VALUE_OPTIONS.update(f for f in action.option_strings if f.startswith("--"))
    return action


def _vec(v: Sequence[float]) -> str:
    return ",".join(f"{x:g}" for x in v)


def _add_design_options(p: argparse.ArgumentParser) -> None:
    d = DesignSpec()  # the defaults shown in --help
    g = p.add_argument_group("plant and design inputs (defaults: the paper's)")
    src = g.add_mutually_exclusive_group()
    _add(src, "--preset", metavar="NAME", help=f"built-in plant preset: {', '.join(PRESETS)} (default paper)")
    _add(
        src,
        "--params",
        metavar="FILE",
        help='plant from a JSON file: a preset file {"params": {...}} or a file written by '
        "'export --format json' (whose design and simulation inputs are restored too)",
    )
    _add(
        g,
        "--set",
        metavar="KEY=VALUE",
        action="append",
        type=_key_value,
        default=[],
        help="change one plant parameter (" + ", ".join(PARAM_INFO) + ") or design input "
        "(e.g. zeta, tp, energy_gain, catch_enter_deg); repeatable",
    )
    _add(
        g,
        "--omega0",
        metavar="W",
        type=_number,
        help=f"FSF: ITAE natural frequency [rad/s] (default {d.omega0:g})",
    )
    _add(
        g,
        "--poles",
        metavar="P1,P2,P3,P4",
        type=_poles,
        help="FSF: explicit poles instead of ITAE, e.g. -5,-6,-3+4j,-3-4j",
    )
    _add(
        g,
        "--q",
        metavar="Q11,Q22,Q33,Q44",
        type=_numbers(4, "(Q11,Q22,Q33,Q44)"),
        help=f"LQR: Q diagonal (default {_vec(d.q)})",
    )
    _add(g, "--r", dest="R", metavar="R", type=_number, help=f"LQR: input weight R > 0 (default {d.R:g})")
    _add(
        g,
        "--pid-inner",
        metavar="KI,ZA,ZB",
        type=_numbers(3, "(KI,ZA,ZB)"),
        help=f"PID C1 gain and zeros (default {_vec(d.pid_inner)})",
    )
    _add(
        g,
        "--pid-outer",
        metavar="KO,ZC",
        type=_numbers(2, "(KO,ZC)"),
        help=f"PID C2 gain and zero (default {_vec(d.pid_outer)})",
    )
    _add(g, "--ts", metavar="T", type=_number, help=f"PID sample time [s] (default {d.ts:g})")
    # the loop as a rig runs it: FSF/LQR sample period and the delay the discrete designs assume
    _add(
        g,
        "--ts-fb",
        dest="ts_fb",
        metavar="T",
        type=_number,
        help=f"FSF/LQR sample period [s]: discrete designs and the simulated loop (default {d.ts_fb:g})",
    )
    _add(
        g,
        "--delay-samples",
        dest="delay_samples",
        metavar="N",
        type=_integer,
        help="samples of delay the discrete designs are augmented for (0 to 4; default 0)",
    )


def _add_sim_options(p: argparse.ArgumentParser, title: str, omit: Sequence[str] = ()) -> None:
    """The simulation options; ``omit`` may leave out ``--controller`` and ``--seed``."""
    g = p.add_argument_group(title)
    if "--controller" not in omit:
        _add(g, "--controller", metavar="NAME", help="stabiliser: none, fsf, lqr or pid (default lqr)")
    _add(
        g, "--swingup", action=argparse.BooleanOptionalAction, default=None, help="energy swing-up and catch"
    )
    _add(g, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper)")
    _add(
        g,
        "--x0",
        metavar="TH,AL,THD,ALD",
        type=_numbers(4, "(TH,AL,THD,ALD)"),
        help="initial state [rad, rad, rad/s, rad/s]; alpha = 0 upright, pi hanging (default 0,0.0873,0,0)",
    )
    _add(
        g,
        "--duration",
        metavar="S",
        type=_number,
        help="simulated time [s] (default 5); at most 10^7 samples, duration / dt (about 0.5 GB)",
    )
    _add(g, "--dt", metavar="S", type=_number, help="FSF/LQR/swing-up sample period [s] (default 0.001)")
    _add(g, "--impulse-time", metavar="S", type=_number, help="time of a tap on the pendulum [s]")
    _add(g, "--impulse", metavar="RAD_S", type=_number, help="the tap, a step in alpha_dot [rad/s]")
    _add(
        g,
        "--quantize",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="quantised encoders (--counts)",
    )
    _add(
        g,
        "--noise",
        dest="noise_std",
        metavar="RAD",
        type=_number,
        help="std of angle measurement noise [rad]",
    )
    if "--seed" not in omit:
        _add(g, "--seed", metavar="N", type=_integer, help="seed of the measurement noise")
    # the loop as a rig runs it
    _add(
        g,
        "--delay",
        metavar="S",
        type=_number,
        help="delay from measuring to applying [s], a whole number of controller samples (default 0)",
    )
    _add(
        g,
        "--counts",
        metavar="N",
        type=_integer,
        help="encoder counts/rev used by --quantize (default: the preset's, 4096 or 2048 on qube-servo-2)",
    )
    _add(
        g,
        "--discrete",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="FSF/LQR: the discrete gains at --ts-fb instead of the continuous ones held at it",
    )


#: argparse dest of each simulation option -> SimSpec field.
_SIM_FIELDS = {
    "controller": "controller",
    "swingup": "swingup",
    "model": "model",
    "x0": "x0",
    "duration": "duration",
    "dt": "dt",
    "impulse_time": "impulse_time",
    "impulse": "impulse",
    "quantize": "quantize",
    "noise_std": "noise_std",
    "seed": "seed",
    "delay": "delay",
    "counts": "counts",
    "discrete": "discrete",
}
#: argparse dest of each design option -> DesignSpec field.
_DESIGN_FIELDS = {
    "omega0": "omega0",
    "poles": "poles",
    "q": "q",
    "R": "R",
    "pid_inner": "pid_inner",
    "pid_outer": "pid_outer",
    "ts": "ts",
    "ts_fb": "ts_fb",
    "delay_samples": "delay_samples",
}


def build_parser() -> argparse.ArgumentParser:
    """The ``rip-dash`` argument parser."""
    parser = _Parser(
        prog=PROG,
        allow_abbrev=False,
        description="Rotary inverted pendulum (Furuta pendulum): designs, simulation, export and dashboard "
        "(Kumar & Rao's paper, reproduced).",
        epilog="Vector options take comma-separated numbers, negative ones included: --pid-outer=-15,0.94 "
        "or --pid-outer -15,0.94. All numbers are SI units (rad, s, V).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("design", allow_abbrev=False, help="compute FSF, LQR, swing-up and PID designs")
    _add_design_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    p.set_defaults(func=_cmd_design)

    p = sub.add_parser("simulate", allow_abbrev=False, help="simulate the nonlinear closed loop")
    _add_design_options(p)
    _add_sim_options(p, "simulation")
    out = p.add_argument_group("output")
    _add(out, "--csv", metavar="PATH", help="write the trajectory as CSV to PATH ('-' for stdout)")
    out.add_argument("--json", action="store_true", help="print metrics and status as JSON")
    p.set_defaults(func=_cmd_simulate)
    _add_identify_command(sub)

    p = sub.add_parser("export", allow_abbrev=False, help="export gains and design inputs")
    _add(
        p,
        "--format",
        required=True,
        metavar="FMT",
        help="json, m (MATLAB/Octave), h (C header) or py (Python)",
    )
    _add(p, "-o", "--output", metavar="PATH", help="output file (default: stdout)")
    _add_design_options(p)
    _add_sim_options(p, "simulation inputs recorded in the export")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("serve", allow_abbrev=False, help="start the browser dashboard")
    _add(p, "--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1; 0.0.0.0 for all)")
    _add(p, "--port", type=_integer, default=8080, help="TCP port (default 8080)")
    _add(
        p,
        "--preset",
        metavar="NAME",
        default="paper",
        help=f"initial preset: {', '.join(PRESETS)} (default paper)",
    )
    p.add_argument("--shared", action="store_true", help="one shared set of controls for every browser tab")
    p.set_defaults(func=_cmd_serve)
    _add_sweep_commands(sub)
    from rip_dash.cli_report import add_report_command  # here: it builds on this module's option groups

    add_report_command(sub)
    return parser


def _glue_negative_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--opt -1,2`` into ``--opt=-1,2`` for options that take a value."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        if tok in _VALUE_OPTIONS and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


# --- building the inputs --------------------------------------------------------


@dataclass(frozen=True)
class _Inputs:
    """Preset name, plant, design spec and (optional) simulation base of a command."""

    preset: str
    params: PlantParams
    design: DesignSpec | None  # None: default_design of the preset (its swing-up scaled to it)
    sim: SimSpec | None


def _read_params_file(path: str) -> _Inputs:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot read {path!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path!r} is not a UTF-8 text file") from None
    except ValueError as exc:  # a NUL in the path
        raise UsageError(f"cannot read {path!r}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path!r} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except RecursionError:
        raise UsageError(f"{path!r} is nested too deeply to be a parameter file") from None
    if isinstance(data, dict) and "params" in data:
        from rip_dash.export import load_json  # imports the simulator

        try:
            state = load_json(text)
        except RipDashError as exc:
            raise UsageError(f"{path}: {exc}") from None
        has_sim = data.get("sim") is not None or data.get("model") is not None
        return _Inputs(state.preset, state.params, state.design, state.sim if has_sim else None)
    try:
        params = load_preset(path)  # a bare {name: value} mapping
    except RipDashError as exc:
        raise UsageError(f"{path}: {exc}") from None
    return _Inputs(Path(path).stem, params, None, None)


def _parse_set_value(key: str, text: str, default: Any) -> Any:
    """A ``--set`` value, shaped like the design input's default."""
    parts = _split(text)
    try:
        if key == "poles" or any("j" in p for p in parts):
            if text.lower() in ("none", "null", ""):
                return None
            return tuple(_complex(p) for p in parts)
        if isinstance(default, list | tuple) or len(parts) > 1:
            return tuple(_number(p) for p in parts)
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
        if isinstance(default, int):
            return _integer(text)
        return _number(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"--set {key}: {exc}") from None


def _inputs(args: argparse.Namespace) -> _Inputs:
    """Plant and design inputs from ``--preset/--params``, ``--set`` and the design options."""
    if args.params is not None:
        base = _read_params_file(args.params)
    else:
        name = args.preset if args.preset is not None else "paper"
        base = _Inputs(name, load_preset(name), None, None)
    design_defaults = (base.design or DesignSpec()).to_dict()  # the shapes of the design inputs
    param_changes: dict[str, float] = {}
    design_changes: dict[str, Any] = {}
    for key, text in args.set:
        if key in PARAM_INFO:
            try:
                param_changes[key] = _number(text)
            except argparse.ArgumentTypeError as exc:
                raise UsageError(f"--set {key}: {exc}") from None
        elif key in design_defaults:
            design_changes[key] = _parse_set_value(key, text, design_defaults[key])
        else:
            raise UsageError(
                f"unknown --set key {key!r}; plant parameters: {', '.join(PARAM_INFO)}; "
                f"design inputs: {', '.join(design_defaults)}"
            )
    for dest, fld in _DESIGN_FIELDS.items():
        value = getattr(args, dest)
        if value is not None:
            design_changes[fld] = value
    params = base.params.replace(**param_changes) if param_changes else base.params
    # a preset's own design defaults (docs/model.md §8.4); --set changes the plant, not them
    design = default_design(base.params) if base.design is None else base.design
    design = design.replace(**design_changes) if design_changes else design
    return _Inputs(base.preset, params, design, base.sim)


def _sim_spec(args: argparse.Namespace, base: SimSpec | None, preset: str) -> SimSpec:
    """The scenario: ``base`` (or the defaults, with a built-in preset's encoder counts) and the options."""
    from rip_dash.simulate import SimSpec  # numba kernel: only when needed

    changes = {
        fld: getattr(args, dest) for dest, fld in _SIM_FIELDS.items() if getattr(args, dest, None) is not None
    }
    if base is None:
        base = SimSpec(counts=preset_info(preset).encoder_counts) if preset in PRESETS else SimSpec()
    spec = base
    return spec.replace(**changes) if changes else spec


# --- output helpers ---------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy array or scalar
        return _jsonable(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def _print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def _fmt_vec(v: Any) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


def _fmt_poles(poles: Any) -> str:
    out = []
    for p in poles:
        p = complex(p)
        if abs(p.imag) < 1e-12 * max(1.0, abs(p.real)):
            out.append(f"{p.real:.4f}")
        elif p.imag > 0:
            out.append(f"{p.real:.4f} +/- {p.imag:.4f}j")
    return ", ".join(out)


def _fmt(x: float, spec: str = ".4g", unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:{spec}}" + (f" {unit}" if unit else "")


def _design_summary(inp: _Inputs, d: Designs) -> str:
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
        f"  K     = {_fmt_vec(d.fsf.K)}",
        f"  poles = {_fmt_poles(d.fsf.poles)}",
        f"LQR (Q = diag({', '.join(f'{q:g}' for q in s.q)}), R = {s.R:g})",
        f"  K     = {_fmt_vec(d.lqr.K)}",
        f"  poles = {_fmt_poles(d.lqr.poles)}",
        f"swing-up PD position loop (zeta = {s.zeta:g}, tp = {s.tp:g} s)",
        f"  Kp = {d.swingup.Kp:.4f} V/rad, Kd = {d.swingup.Kd:.4f} V s/rad",
        *_discrete_summary(d),
        f"discrete PID cascade (Ts = {pid.ts:g} s)",
        f"  C1(z) = {pid.Ki:g} (z - {pid.za:g})(z - {pid.zb:g}) / (z (z - 1)) on alpha,"
        f" C2(z) = {pid.Ko:g} (z - {pid.zc:g}) / z on theta",
        f"  closed loop: {pid.stability.upper() if pid.stability == 'unstable' else pid.stability},"
        f" largest |z| = {max_z:.4f}",
        f"  outer loop: gain margin {_fmt(pid.gain_margin_db, '.2f', 'dB')},"
        f" phase margin {_fmt(pid.phase_margin_deg, '.2f', 'deg')}",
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
        lines.append(f"  {name:5}{_fmt_vec(cont.K):<44}{_fmt_vec(disc.K):<56}{rho:.4f}")
    return lines


# --- commands -----------------------------------------------------------------------


def _cmd_design(args: argparse.Namespace) -> int:
    inp = _inputs(args)
    designs = design_all(inp.params, inp.design)
    if args.json:
        from rip_dash.export import export_text

        sys.stdout.write(export_text("json", designs, inp.sim, inp.preset))
    else:
        sys.stdout.write(_design_summary(inp, designs))
    return 0


_CSV_CHUNK = 50_000  # rows formatted at a time: a 10^7-sample run is never one string in memory


def _csv_chunks(result: Any) -> Iterator[str]:
    from rip_dash.simulate import MODE_NAMES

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
        f"peak |V| = {_fmt(metrics.peak_voltage, '.3f', 'V')},"
        f" catch time = {_fmt(metrics.catch_time, '.3f', 's')}",
        f"{'':8}{'rise [s]':>10}{'settle [s]':>12}{'overshoot [%]':>15}"
        f"{'ss error [deg]':>16}{'peak [deg]':>12}",
    ]
    for name in ("alpha", "theta"):
        m = getattr(metrics, name)
        lines.append(
            f"{name:8}{_fmt(m.rise_time, '.4f'):>10}{_fmt(m.settling_time, '.4f'):>12}"
            f"{_fmt(m.overshoot, '.2f'):>15}{_fmt(m.ss_error, '.4f'):>16}{_fmt(m.peak, '.3f'):>12}"
        )
    return "\n".join(lines) + "\n"


def _cmd_simulate(args: argparse.Namespace) -> int:
    if args.json and args.csv == "-":
        raise UsageError("--csv - and --json both write to stdout; give --csv a file name")
    inp = _inputs(args)
    spec = _sim_spec(args, inp.sim, inp.preset)
    from rip_dash.metrics import table1
    from rip_dash.simulate import simulate, simulate_plant

    if spec.controller == "none":  # the plant alone: no design, so any legal plant (eta = 0 too)
        result = simulate_plant(inp.params, spec)
    else:
        result = simulate(design_all(inp.params, inp.design), spec)
    metrics = table1(result)
    if args.csv is not None:
        _write_csv(result, args.csv)
    if args.json:
        _print_json(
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


def _cmd_export(args: argparse.Namespace) -> int:
    from rip_dash.export import default_filename, export_text

    filename = default_filename(args.format)  # checks the format first
    inp = _inputs(args)
    sim = _sim_spec(args, inp.sim, inp.preset)  # the export records the model and simulation inputs
    designs = design_all(inp.params, inp.design)
    text = export_text(args.format, designs, sim, inp.preset)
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


# --- identify: fit plant parameters to a recording (rip_dash.identify; numba imported only when run) ----


def _add_identify_command(sub: Any) -> None:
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
    _add(p, "--fit", required=True, metavar="NAMES", help="parameters to fit, e.g. Jeq,eta,Beq,Bp")
    src = p.add_mutually_exclusive_group()
    _add(
        src,
        "--preset",
        metavar="NAME",
        help=f"start from a built-in preset: {', '.join(PRESETS)} (default paper)",
    )
    _add(src, "--params", metavar="FILE", help="start from a preset or export JSON file (e.g. an earlier -o)")
    _add(p, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper, or the file's)")
    _add(
        p,
        "--fit-x0",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="fit the initial state too (default), or hold it at its estimate from the first 20 ms",
    )
    _add(
        p,
        "--horizon",
        metavar="S",
        type=_number,
        help="restart the replay every S seconds from a fitted state (default: the whole recording, or "
        "3/lambda when the pendulum is ever upright, lambda its unstable pole)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the result as JSON (fitted, params, rmse, ci95)"
    )
    _add(p, "-o", "--output", metavar="PATH", help="write the fitted plant as a preset file (for --params)")
    p.set_defaults(func=_cmd_identify)


def _identify_base(args: argparse.Namespace) -> tuple[str, PlantParams, int, str | None]:
    """Label, plant, encoder counts and model (None: not stated) the fit starts from."""
    from rip_dash.params import DEFAULT_ENCODER_COUNTS, preset_info

    if args.params is not None:
        inp = _read_params_file(args.params)
        try:
            counts = preset_info(args.params).encoder_counts
        except RipDashError:
            counts = DEFAULT_ENCODER_COUNTS
        return args.params, inp.params, counts, inp.sim.model if inp.sim is not None else None
    name = args.preset if args.preset is not None else "paper"
    info = preset_info(name)
    return name, info.params, info.encoder_counts, None


def _identify_summary(res: Any, label: str) -> str:
    from rip_dash.params import PARAM_INFO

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
        preset = res.to_preset(Path(args.output).stem, base_label=label, encoder_counts=counts)
        text = json.dumps(_jsonable(preset), indent=2, allow_nan=False) + "\n"
        try:
            Path(args.output).write_text(text, encoding="utf-8")
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
            raise UsageError(
                f"cannot write {args.output!r}: {getattr(exc, 'strerror', None) or exc}"
            ) from None
        print(f"wrote {args.output}", file=sys.stderr)
    if args.json:
        _print_json(res.to_dict())
    else:
        sys.stdout.write(_identify_summary(res, label))
    return 0


def _check_host(host: str) -> None:
    """Raise :class:`UsageError` unless this machine can listen on ``host``.

    viser retries an unusable host on 1000 ports and then waits forever; a bind to
    port 0 here turns that into one line.
    """
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(address)
    except (OSError, UnicodeError) as exc:  # gaierror is an OSError; UnicodeError: an IDNA label
        reason = getattr(exc, "strerror", None) or str(exc)
        raise UsageError(f"cannot listen on --host {host!r}: {reason}") from None


def _cmd_serve(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be in [0, 65535], got {args.port}")
    _check_host(args.host)
    load_preset(args.preset)  # fail here, in one line, on an unknown preset
    try:
        from rip_dash.ui import serve  # viser: only for the dashboard
    except ImportError as exc:
        raise UsageError(f"the dashboard is not available: {exc}") from None
    try:
        serve(host=args.host, port=args.port, preset=args.preset, shared=args.shared)
    except KeyboardInterrupt:
        pass
    return 0


# --- sweeps: robustness, roa, qmap (rip_dash.sweep; numba and dask imported only when run) ----------


def _add_sweep_scenario(p: argparse.ArgumentParser, swingup: bool) -> None:
    g = p.add_argument_group("scenario of every run (stabiliser on from t = 0 unless --swingup)")
    if swingup:
        _add(g, "--swingup", action="store_true", help="energy swing-up and catch before balancing")
        _add(
            g,
            "--x0",
            metavar="TH,AL,THD,ALD",
            type=_numbers(4, "(TH,AL,THD,ALD)"),
            help="initial state [rad, rad, rad/s, rad/s] (default 0,0.0873,0,0)",
        )
        _add(g, "--noise", dest="noise_std", metavar="RAD", type=_number, help="std of angle noise [rad]")
        _add(g, "--delay", metavar="S", type=_number, help="measurement-to-actuation delay [s] (default 0)")
    _add(g, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper)")
    _add(g, "--duration", metavar="S", type=_number, help="simulated time of each run [s] (default 5)")
    _add(g, "--dt", metavar="S", type=_number, help="FSF/LQR sample period [s] (default 0.001)")


def _add_sweep_engine(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the runs go")
    _add(g, "--workers", metavar="K", type=_integer, help="threads or processes (default: every core)")
    _add(g, "--chunk-size", metavar="N", type=_integer, help="runs per chunk (default 256 locally)")
    _add(g, "--backend", metavar="NAME", default="local", help="local (numba threads, default) or processes")
    _add(g, "--dask", metavar="ADDR", help="run on Dask: 'local' (a LocalCluster) or tcp://HOST:PORT")


def _add_sweep_commands(sub: Any) -> None:
    p = sub.add_parser(
        "robustness", allow_abbrev=False, help="Monte Carlo: nominal gains on perturbed plants"
    )
    _add_design_options(p)
    g = p.add_argument_group("Monte Carlo")
    _add(
        g,
        "--controllers",
        metavar="NAMES",
        default="fsf,lqr,pid",
        help="comma-separated (default fsf,lqr,pid)",
    )
    _add(g, "--samples", metavar="N", type=_integer, default=500, help="perturbed plants (default 500)")
    _add(g, "--tolerance", metavar="PCT", type=_number, default=20.0, help="+-%% of nominal (default 20)")
    _add(g, "--seed", metavar="S", type=_integer, default=0, help="seed of the samples (default 0)")
    _add(g, "--vary", metavar="NAMES", help="comma-separated plant parameters drawn (default all but g)")
    _add(g, "--worst", metavar="K", type=_integer, default=5, help="worst samples listed (default 5)")
    _add_sweep_scenario(p, swingup=True)
    _add_sweep_engine(p)
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by controller")
    p.set_defaults(func=_with_engine(_robustness))

    p = sub.add_parser("roa", allow_abbrev=False, help="region of attraction of one stabiliser")
    _add_design_options(p)
    g = p.add_argument_group("grid (theta = 0 at the start)")
    _add(g, "--controller", metavar="NAME", required=True, help="fsf, lqr or pid")
    _add(
        g, "--alpha-deg", metavar="LO:HI:N", default="-40:40:21", help="alpha0 axis [deg] (default -40:40:21)"
    )
    _add(
        g,
        "--alpha-dot-deg",
        metavar="LO:HI:N",
        default="-400:400:21",
        help="alpha_dot0 axis [deg/s] (default -400:400:21)",
    )
    _add(g, "--theta-dot-deg", metavar="V", type=_number, default=0.0, help="theta_dot0 [deg/s] (default 0)")
    _add_sweep_scenario(p, swingup=False)
    _add_sweep_engine(p)
    out = p.add_argument_group("output").add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print axes, success[i][j] and area as JSON")
    _add(out, "--csv", metavar="PATH", help="write alpha_deg,alpha_dot_deg,success,settling_time rows")
    p.set_defaults(func=_with_engine(_roa))

    p = sub.add_parser("qmap", allow_abbrev=False, help="a metric of the LQR over two log-spaced weights")
    _add_design_options(p)
    g = p.add_argument_group("landscape")
    _add(g, "--weights", metavar="W1,W2", default="q11,q22", help="two of q11..q44, R (default q11,q22)")
    _add(
        g, "--x", metavar="LO:HI:N", default="0.1:100:9", help="first weight, log-spaced (default 0.1:100:9)"
    )
    _add(
        g, "--y", metavar="LO:HI:N", default="0.1:100:9", help="second weight, log-spaced (default 0.1:100:9)"
    )
    _add(
        g,
        "--metric",
        metavar="NAME",
        default="settling_time",
        help="settling_time, peak_voltage, roa_area or success_rate (default settling_time)",
    )
    _add(g, "--samples", metavar="N", type=_integer, default=100, help="success_rate: samples (default 100)")
    _add(g, "--tolerance", metavar="PCT", type=_number, default=20.0, help="success_rate: +-%% (default 20)")
    _add_sweep_scenario(p, swingup=False)
    _add_sweep_engine(p)
    out = p.add_argument_group("output").add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the axes and values[i][j] as JSON")
    _add(out, "--csv", metavar="PATH", help="write x,y,value rows")
    p.set_defaults(func=_with_engine(_qmap))


def _sweep_spec(args: argparse.Namespace, base: SimSpec | None) -> SimSpec:
    from rip_dash.simulate import SimSpec

    names = ("swingup", "x0", "noise_std", "delay", "model", "duration", "dt")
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
        from rip_dash.sweep_dask import connect

        dask, _ = connect(dask, 1)  # first of all: an unreachable scheduler fails before any design
    return {
        "backend": args.backend,
        "workers": args.workers,
        "chunk_size": args.chunk_size,
        "dask": dask,
        "progress": progress,
    }


def _with_engine(command: Callable[[argparse.Namespace, dict[str, Any]], int]) -> Callable[..., int]:
    """``command(args, engine)`` as a command: the sweep options made first, a client closed last."""

    def run(args: argparse.Namespace) -> int:
        engine = _sweep_options(args)
        try:
            return command(args, engine)
        finally:
            if engine["dask"] is not None and not isinstance(engine["dask"], str):
                engine["dask"].close()

    return run


def _names(text: str) -> tuple[str, ...]:
    return tuple(n for n in _split(text) if n)


def _robustness(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.robustness import robustness

    if args.tolerance < 0:
        raise UsageError(f"--tolerance must be >= 0 %, got {args.tolerance:g}")
    if args.samples < 1:
        raise UsageError(f"--samples must be at least 1, got {args.samples}")
    inp = _inputs(args)
    spec = _sweep_spec(args, inp.sim)
    designs = design_all(inp.params, inp.design)
    vary = _names(args.vary) if args.vary is not None else None
    result = robustness(
        designs,
        spec,
        _names(args.controllers),
        samples=args.samples,
        tolerance=args.tolerance,
        seed=args.seed,
        vary=vary,
        worst=args.worst,
        **engine,
    )
    if args.json:
        _print_json(result)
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
            f"{_fmt(st['median'], '.3f'):>14} / {_fmt(st['p95'], '.3f'):<9}"
            f"{_fmt(pv['median'], '.2f'):>14} / {_fmt(pv['p95'], '.2f'):<9}"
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
    from rip_dash.roa import parse_grid, region_of_attraction
    from rip_dash.robustness import check_controllers

    (controller,) = check_controllers((args.controller,))
    alpha, alpha_dot = parse_grid(args.alpha_deg), parse_grid(args.alpha_dot_deg)
    inp = _inputs(args)
    spec = _sweep_spec(args, inp.sim)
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
        _print_json(roa.to_dict())
    elif args.csv is None or args.csv != "-":
        print(
            f"{controller}: {roa.fraction * 100:.1f} % of {roa.success.size} starts recovered, "
            f"basin area {roa.area:.4g} deg*deg/s (theta_dot0 = {args.theta_dot_deg:g} deg/s)"
        )
    return 0


def _qmap(args: argparse.Namespace, engine: dict[str, Any]) -> int:
    from rip_dash.qmap import q_landscape
    from rip_dash.roa import parse_grid

    x, y = parse_grid(args.x), parse_grid(args.y)
    weights = _names(args.weights)
    if len(weights) != 2:
        raise UsageError(f"--weights takes two names, got {args.weights!r}")
    inp = _inputs(args)
    spec = _sweep_spec(args, inp.sim)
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
        _print_json(qm.to_dict())
    return 0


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
        args = parser.parse_args(_glue_negative_values(argv))
        args.argv = tuple(argv)  # the command line, which the report shows
        if args.command is None:
            raise UsageError(
                "choose a command: design, simulate, export, identify, robustness, roa, qmap, report or "
                "serve (see rip-dash --help)"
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
