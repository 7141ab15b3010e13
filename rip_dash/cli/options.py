"""Options and inputs shared by the ``rip-dash`` commands: value parsers, the design and
simulation option groups, and the plant/design/scenario they describe.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from rip_dash.controllers import STABILISERS
from rip_dash.design import DesignSpec, default_design
from rip_dash.design.estimator_spec import ESTIMATORS, EstimatorSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PARAM_INFO, PRESETS, PlantParams, load_preset, preset_info

if TYPE_CHECKING:
    from rip_dash.sim.simulate import SimSpec


__all__ = [
    "CLASS_DB_HELP",
    "DESIGN_FIELDS",
    "ESTIMATOR_FIELDS",
    "SIM_FIELDS",
    "VALUE_OPTIONS",
    "Inputs",
    "Parser",
    "UsageError",
    "add_design_options",
    "add_estimator_options",
    "add_option",
    "add_sim_options",
    "complex_number",
    "estimator_spec",
    "glue_negative_values",
    "integer",
    "key_value",
    "number",
    "numbers",
    "pole_list",
    "read_inputs",
    "read_params_file",
    "sim_spec",
    "split_list",
    "vec_text",
]


#: Long options that take a value; a following token such as ``-15,0.94`` is
#: then glued to them (``--pid-outer=-15,0.94``) so argparse does not take it
#: for an option.
VALUE_OPTIONS: set[str] = set()
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


class UsageError(RipDashError):
    """Bad command-line input; its message is printed as one line."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises :class:`UsageError` instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


# --- value parsers (argparse ``type=``) ---------------------------------------


def number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


#: ``--class-db``'s default, as ``--help`` shows it (rip_dash.lab.classdb.default_class_db,
#: written out so that building the parser imports no sqlite3).
CLASS_DB_HELP = "$XDG_DATA_HOME/rip-dash/class.sqlite, else ~/.local/share/rip-dash/class.sqlite"


def integer(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def split_list(text: str) -> list[str]:
    return [part.strip() for part in text.split(",")]


def numbers(n: int, names: str) -> Callable[[str], tuple[float, ...]]:
    """Parser of exactly ``n`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        parts = split_list(text)
        if len(parts) != n:
            raise argparse.ArgumentTypeError(
                f"expected {n} comma-separated numbers {names}, got {len(parts)} in {text!r}"
            )
        return tuple(number(p) for p in parts)

    parse.__name__ = f"{n} numbers"
    return parse


def complex_number(text: str) -> complex:
    try:
        value = complex(re.sub(r"i$", "j", text.replace(" ", "")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number such as -5 or -3+4j, got {text!r}") from None
    if not (math.isfinite(value.real) and math.isfinite(value.imag)):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def pole_list(text: str) -> tuple[complex, ...]:
    return tuple(complex_number(p) for p in split_list(text))


def key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


# --- parser -------------------------------------------------------------------


def add_option(group: Any, *flags: str, **kwargs: Any) -> argparse.Action:
    action = group.add_argument(*flags, **kwargs)
    if action.nargs != 0:
        VALUE_OPTIONS.update(f for f in action.option_strings if f.startswith("--"))
    return action


def vec_text(v: Sequence[float]) -> str:
    return ",".join(f"{x:g}" for x in v)


def add_design_options(p: argparse.ArgumentParser) -> None:
    d = DesignSpec()  # the defaults shown in --help
    g = p.add_argument_group("plant and design inputs (defaults: the paper's)")
    src = g.add_mutually_exclusive_group()
    add_option(
        src, "--preset", metavar="NAME", help=f"built-in plant preset: {', '.join(PRESETS)} (default paper)"
    )
    add_option(
        src,
        "--params",
        metavar="FILE",
        help='plant from a JSON file: a preset file {"params": {...}} or a file written by '
        "'export --format json' (whose design and simulation inputs are restored too)",
    )
    add_option(
        g,
        "--set",
        metavar="KEY=VALUE",
        action="append",
        type=key_value,
        default=[],
        help="change one plant parameter (" + ", ".join(PARAM_INFO) + ") or design input "
        "(e.g. zeta, tp, energy_gain, catch_enter_deg); repeatable",
    )
    add_option(
        g,
        "--omega0",
        metavar="W",
        type=number,
        help=f"FSF: ITAE natural frequency [rad/s] (default {d.omega0:g})",
    )
    add_option(
        g,
        "--poles",
        metavar="P1,P2,P3,P4",
        type=pole_list,
        help="FSF: explicit poles instead of ITAE, e.g. -5,-6,-3+4j,-3-4j",
    )
    add_option(
        g,
        "--q",
        metavar="Q11,Q22,Q33,Q44",
        type=numbers(4, "(Q11,Q22,Q33,Q44)"),
        help=f"LQR: Q diagonal (default {vec_text(d.q)})",
    )
    add_option(
        g, "--r", dest="R", metavar="R", type=number, help=f"LQR: input weight R > 0 (default {d.R:g})"
    )
    add_option(
        g,
        "--pid-inner",
        metavar="KI,ZA,ZB",
        type=numbers(3, "(KI,ZA,ZB)"),
        help=f"PID C1 gain and zeros (default {vec_text(d.pid_inner)})",
    )
    add_option(
        g,
        "--pid-outer",
        metavar="KO,ZC",
        type=numbers(2, "(KO,ZC)"),
        help=f"PID C2 gain and zero (default {vec_text(d.pid_outer)})",
    )
    add_option(g, "--ts", metavar="T", type=number, help=f"PID sample time [s] (default {d.ts:g})")
    # the loop as a rig runs it: FSF/LQR sample period and the delay the discrete designs assume
    add_option(
        g,
        "--ts-fb",
        dest="ts_fb",
        metavar="T",
        type=number,
        help=f"FSF/LQR sample period [s]: discrete designs and the simulated loop (default {d.ts_fb:g})",
    )
    add_option(
        g,
        "--delay-samples",
        dest="delay_samples",
        metavar="N",
        type=integer,
        help="samples of delay the discrete designs are augmented for (0 to 4; default 0)",
    )


def add_estimator_options(p: argparse.ArgumentParser) -> None:
    """The estimator of the FSF/LQR state from the measured angles (``--estimator`` and its inputs)."""
    e = EstimatorSpec()  # the defaults shown in --help
    g = p.add_argument_group("estimator of the state from the measured angles (FSF/LQR)")
    add_option(
        g,
        "--estimator",
        metavar="NAME",
        help=f"{_or(ESTIMATORS)}: the exact state (simulation only), the filtered derivative, "
        "a Luenberger observer or the steady-state Kalman filter",
    )
    add_option(
        g,
        "--filter-hz",
        dest="filter_hz",
        metavar="F",
        type=number,
        help=f"derivative: filter cutoff [Hz] (default {e.filter_hz:g})",
    )
    add_option(
        g,
        "--observer-speed",
        dest="observer_speed",
        metavar="S",
        type=number,
        help=f"observer: poles S times faster than the closed loop's (default {e.observer_speed:g})",
    )
    add_option(
        g,
        "--process-noise",
        dest="process_noise",
        metavar="V2",
        type=number,
        help=f"kalman: variance of the input disturbance [V^2] (default {e.process_noise:g})",
    )


#: argparse dest of each estimator option -> EstimatorSpec field (``--estimator`` is ``name``).
ESTIMATOR_FIELDS = {
    "estimator": "name",
    "filter_hz": "filter_hz",
    "observer_speed": "observer_speed",
    "process_noise": "process_noise",
}


def estimator_spec(args: argparse.Namespace) -> EstimatorSpec | None:
    """The ``--estimator`` options as an :class:`EstimatorSpec`; None when none was asked for.

    Raises
    ------
    UsageError
        An estimator input (``--filter-hz`` ...) without ``--estimator``.
    EstimatorError
        An unknown name or an input out of range.
    """
    changes = {
        fld: getattr(args, dest)
        for dest, fld in ESTIMATOR_FIELDS.items()
        if getattr(args, dest, None) is not None
    }
    if "name" not in changes:
        if changes:
            flag = "--" + next(iter(changes)).replace("_", "-")
            raise UsageError(f"{flag} needs --estimator NAME ({', '.join(ESTIMATORS)})")
        return None
    return EstimatorSpec(**changes)


def _or(names: Sequence[str]) -> str:
    """``'fsf, lqr or pid'``."""
    return ", ".join(names[:-1]) + f" or {names[-1]}" if len(names) > 1 else "".join(names)


def add_sim_options(p: argparse.ArgumentParser, title: str, omit: Sequence[str] = ()) -> None:
    """The simulation options; ``omit`` may leave out ``--controller`` and ``--seed``."""
    g = p.add_argument_group(title)
    if "--controller" not in omit:
        add_option(
            g, "--controller", metavar="NAME", help=f"stabiliser: none, {_or(STABILISERS)} (default lqr)"
        )
    add_option(
        g, "--swingup", action=argparse.BooleanOptionalAction, default=None, help="energy swing-up and catch"
    )
    add_option(g, "--model", metavar="NAME", help="nonlinear model: paper or full (default paper)")
    add_option(
        g,
        "--x0",
        metavar="TH,AL,THD,ALD",
        type=numbers(4, "(TH,AL,THD,ALD)"),
        help="initial state [rad, rad, rad/s, rad/s]; alpha = 0 upright, pi hanging (default 0,0.0873,0,0)",
    )
    add_option(
        g,
        "--duration",
        metavar="S",
        type=number,
        help="simulated time [s] (default 5); at most 10^7 samples, duration / dt (about 0.5 GB)",
    )
    add_option(g, "--dt", metavar="S", type=number, help="FSF/LQR/swing-up sample period [s] (default 0.001)")
    add_option(g, "--impulse-time", metavar="S", type=number, help="time of a tap on the pendulum [s]")
    add_option(g, "--impulse", metavar="RAD_S", type=number, help="the tap, a step in alpha_dot [rad/s]")
    add_option(
        g,
        "--quantize",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="quantised encoders (--counts)",
    )
    add_option(
        g,
        "--noise",
        dest="noise_std",
        metavar="RAD",
        type=number,
        help="std of angle measurement noise [rad]",
    )
    if "--seed" not in omit:
        add_option(g, "--seed", metavar="N", type=integer, help="seed of the measurement noise")
    # the loop as a rig runs it
    add_option(
        g,
        "--delay",
        metavar="S",
        type=number,
        help="delay from measuring to applying [s], a whole number of controller samples (default 0)",
    )
    add_option(
        g,
        "--counts",
        metavar="N",
        type=integer,
        help="encoder counts/rev used by --quantize (default: the preset's, 4096 or 2048 on qube-servo-2)",
    )
    add_option(
        g,
        "--discrete",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="FSF/LQR: the discrete gains at --ts-fb instead of the continuous ones held at it",
    )


#: argparse dest of each simulation option -> SimSpec field.
SIM_FIELDS = {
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
#: argparse dest of each estimator option -> SimSpec field (``rip-dash simulate``).
SIM_ESTIMATOR_FIELDS = {name: name for name in ESTIMATOR_FIELDS}
#: argparse dest of each design option -> DesignSpec field.
DESIGN_FIELDS = {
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


def glue_negative_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--opt -1,2`` into ``--opt=-1,2`` for options that take a value."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        if tok in VALUE_OPTIONS and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


# --- building the inputs --------------------------------------------------------


@dataclass(frozen=True)
class Inputs:
    """Preset name, plant, design spec and (optional) simulation base of a command."""

    preset: str
    params: PlantParams
    design: DesignSpec | None  # None: default_design of the preset (its swing-up scaled to it)
    sim: SimSpec | None


def read_params_file(path: str) -> Inputs:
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
        # a preset file (identify -o) has no design: its plant's own defaults, as for a bare mapping
        design = state.design if data.get("design") is not None else None
        return Inputs(state.preset, state.params, design, state.sim if has_sim else None)
    try:
        params = load_preset(path)  # a bare {name: value} mapping
    except RipDashError as exc:
        raise UsageError(f"{path}: {exc}") from None
    return Inputs(Path(path).stem, params, None, None)


def _parse_set_value(key: str, text: str, default: Any) -> Any:
    """A ``--set`` value, shaped like the design input's default."""
    parts = split_list(text)
    try:
        if key == "poles" or any("j" in p for p in parts):
            if text.lower() in ("none", "null", ""):
                return None
            return tuple(complex_number(p) for p in parts)
        if isinstance(default, list | tuple) or len(parts) > 1:
            return tuple(number(p) for p in parts)
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
        if isinstance(default, int):
            return integer(text)
        return number(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"--set {key}: {exc}") from None


def read_inputs(args: argparse.Namespace) -> Inputs:
    """Plant and design inputs from ``--preset/--params``, ``--set`` and the design options."""
    if args.params is not None:
        base = read_params_file(args.params)
    else:
        name = args.preset if args.preset is not None else "paper"
        base = Inputs(name, load_preset(name), None, None)
    design_defaults = (base.design or DesignSpec()).to_dict()  # the shapes of the design inputs
    param_changes: dict[str, float] = {}
    design_changes: dict[str, Any] = {}
    for key, text in args.set:
        if key in PARAM_INFO:
            try:
                param_changes[key] = number(text)
            except argparse.ArgumentTypeError as exc:
                raise UsageError(f"--set {key}: {exc}") from None
        elif key in design_defaults:
            design_changes[key] = _parse_set_value(key, text, design_defaults[key])
        else:
            raise UsageError(
                f"unknown --set key {key!r}; plant parameters: {', '.join(PARAM_INFO)}; "
                f"design inputs: {', '.join(design_defaults)}"
            )
    for dest, fld in DESIGN_FIELDS.items():
        value = getattr(args, dest)
        if value is not None:
            design_changes[fld] = value
    params = base.params.replace(**param_changes) if param_changes else base.params
    # a preset's own design defaults (docs/model.md §8.4); --set changes the plant, not them
    design = default_design(base.params) if base.design is None else base.design
    design = design.replace(**design_changes) if design_changes else design
    return Inputs(base.preset, params, design, base.sim)


def sim_spec(args: argparse.Namespace, base: SimSpec | None, preset: str) -> SimSpec:
    """The scenario: ``base`` (or the defaults, with a built-in preset's encoder counts,
    estimator and derivative cutoff) and the options (``--estimator`` and its inputs among them,
    where the command has them)."""
    from rip_dash.sim.simulate import SimSpec  # numba kernel: only when needed

    changes = {
        fld: getattr(args, dest)
        for dest, fld in (SIM_FIELDS | SIM_ESTIMATOR_FIELDS).items()
        if getattr(args, dest, None) is not None
    }
    if base is None:
        if preset in PRESETS:
            info = preset_info(preset)
            base = SimSpec(counts=info.encoder_counts, estimator=info.estimator, filter_hz=info.filter_hz)
        else:
            base = SimSpec()
    spec = base
    return spec.replace(**changes) if changes else spec
