"""The data every export writes, as plain JSON-ready values, and the comment header the text
formats share (provenance, the loop's sample period and delay, conventions, units).
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash import __version__
from rip_dash.design import Designs
from rip_dash.errors import RipDashError

if TYPE_CHECKING:  # imported lazily: the simulator pulls in its numba kernel
    from rip_dash.sim.simulate import SimSpec

__all__ = [
    "EXPORT_FORMATS",
    "FORMAT_NAMES",
    "GAIN_UNITS",
    "SELFTEST_TOL",
    "SELFTEST_U_PAST",
    "SELFTEST_X",
    "SIGNS",
    "STATE",
    "STATE_UNITS",
    "ExportError",
    "check_format",
    "clean",
    "discrete_state",
    "encoder_counts",
    "feedback_gains",
    "header_lines",
    "loop_lines",
    "num",
    "pairs",
    "payload",
    "selftest_state",
]


#: Export formats, by file extension.
EXPORT_FORMATS: tuple[str, ...] = ("json", "m", "h", "py")

FORMAT_NAMES = {"json": "JSON", "m": "MATLAB/Octave script", "h": "C header", "py": "Python module"}
GAIN_UNITS = "[V/rad, V/rad, V s/rad, V s/rad]"
#: The self-test state ``x_test`` [rad, rad, rad/s, rad/s] and the past voltages [V] a
#: delay-augmented gain also reads (oldest first; as many as the design's delay).
SELFTEST_X = (0.1, -0.05, 0.3, -0.2)
SELFTEST_U_PAST = (0.5, -0.25, 0.125, -0.0625)
#: Agreement the self-test asks for [V]: single-precision firmware arithmetic errs by about
#: 1e-7 of the sum of |K_i x_i| (< 10 V here), a wrong sign or state order by far more than this.
SELFTEST_TOL = 1e-4
STATE = ["theta", "alpha", "theta_dot", "alpha_dot"]
STATE_UNITS = ["rad", "rad", "rad/s", "rad/s"]
SIGNS = (
    "u = -K x [V], saturated at +-Vmax; alpha = 0 upright, +-pi hanging (wrap alpha to (-pi, pi])); "
    "positive V accelerates the arm towards +theta and, at upright, alpha towards + as well "
    "(B[2], B[3] > 0): alpha > 0 is the pendulum's top leaning towards -theta, behind an arm "
    "turning towards +theta. Check both signs on the rig before closing the loop."
)


class ExportError(RipDashError):
    """An export request or a file to load is invalid (one-line message)."""


def check_format(fmt: str) -> str:
    if fmt not in EXPORT_FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; choose one of: {', '.join(EXPORT_FORMATS)}")
    return fmt


def clean(value: Any) -> Any:
    """Convert numpy values to plain Python ones, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, complex | np.complexfloating):
        return clean([value.real, value.imag])
    return value


def pairs(poles: Any) -> list[list[float]]:
    return [[float(p.real), float(p.imag)] for p in np.asarray(poles, dtype=complex).ravel()]


def payload(designs: Designs, sim: SimSpec | None, preset: str) -> dict[str, Any]:
    """Everything the exports contain, as one JSON-ready dict."""
    d = designs
    model = sim.model if sim is not None else None
    fsf: dict[str, Any] = {"K": d.fsf.K, "poles": pairs(d.fsf.poles)}
    if d.fsf.requested is not None:
        fsf["requested_poles"] = pairs(d.fsf.requested)
    su, pid = d.swingup, d.pid
    return clean(
        {
            **loop_payload(d, sim),
            "rip_dash_version": __version__,
            "preset": str(preset),
            "state": ["theta", "alpha", "theta_dot", "alpha_dot"],
            "control_law": "u = -K x [V]",
            "params": d.params.to_dict(),
            "model": model,
            "design": d.spec.to_dict(),
            "sim": None if sim is None else sim.to_dict(),
            "A": d.A,
            "B": np.asarray(d.B).reshape(-1, 1),
            "fsf": fsf,
            "lqr": {"K": d.lqr.K, "poles": pairs(d.lqr.poles)},
            "swingup": {"Kp": su.Kp, "Kd": su.Kd, "wn": su.wn, "poles": pairs(su.poles)},
            "pid": {
                "ts": pid.ts,
                "Ki": pid.Ki,
                "za": pid.za,
                "zb": pid.zb,
                "Ko": pid.Ko,
                "zc": pid.zc,
                "closed_loop_poles": pairs(pid.closed_loop_poles),
                "stable": pid.stable,
                "stability": pid.stability,
                "gain_margin_db": pid.gain_margin_db,
                "phase_margin_deg": pid.phase_margin_deg,
            },
            **discrete_payload(d),
        }
    )


def encoder_counts(sim: SimSpec | None) -> int:
    return sim.counts if sim is not None else 4096


def loop_payload(d: Designs, sim: SimSpec | None) -> dict[str, Any]:
    """The sample period, delays, conventions and encoder factor every export states."""
    ts, delay = d.spec.ts_fb, d.spec.delay_samples
    counts = encoder_counts(sim)
    return {
        "loop": {
            "sample_period_s": ts,
            "delay_assumed": {
                "continuous_samples": 0,
                "discrete_samples": delay,
                "discrete_s": delay * ts,
            },
            "simulated_delay_s": None if sim is None else sim.delay,
            "state": STATE,
            "state_units": STATE_UNITS,
            "input": "V [V]",
            "sign_convention": SIGNS,
            "units": "SI: rad, rad/s, s, V; gains V/rad, V s/rad (and V/V on past voltages)",
            "encoder_counts": counts,
            "counts_to_rad": 2.0 * math.pi / counts,
        }
    }


def discrete_state(delay: int) -> list[str]:
    return STATE + [f"u[k-{delay - i}]" for i in range(delay)]


def feedback_gains(d: Designs) -> dict[str, np.ndarray]:
    """Every state-feedback gain by export name: continuous ones, then the discrete ones if any."""
    out = {"fsf": np.asarray(d.fsf.K), "lqr": np.asarray(d.lqr.K)}
    if d.discrete is not None:
        out["fsf_discrete"] = np.asarray(d.discrete.fsf.K)
        out["lqr_discrete"] = np.asarray(d.discrete.lqr.K)
    return out


def selftest_state(n: int) -> list[float]:
    """x_test for a gain of n entries: the state, then n - 4 past voltages."""
    return [*SELFTEST_X, *SELFTEST_U_PAST[: n - 4]]


def discrete_payload(d: Designs) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if d.discrete is not None:
        dd = d.discrete
        out["discrete"] = {
            "ts": dd.ts,
            "delay_samples": dd.delay,
            "state": discrete_state(dd.delay),
            "law": "u[k] = -K [x[k], u[k-d], ..., u[k-1]] [V], applied from sample k + d on",
            "fsf": {
                "K": dd.fsf.K,
                "poles_z": pairs(dd.fsf.poles),
                "requested_poles_z": pairs(dd.fsf.requested),
            },
            "lqr": {"K": dd.lqr.K, "poles_z": pairs(dd.lqr.poles)},
        }
    gains = feedback_gains(d)
    out["selftest"] = {
        "x": list(SELFTEST_X),
        "u_past": list(SELFTEST_U_PAST[: max(K.size for K in gains.values()) - 4]),
        "tolerance_V": SELFTEST_TOL,
        "u": {name: float(-(K @ np.array(selftest_state(K.size)))) for name, K in gains.items()},
        "note": "u = -K x_test, unsaturated; a gain of 4 + d entries reads x, then the first d of u_past",
    }
    return out


def num(x: float) -> str:
    """Shortest round-trip literal of a finite float (valid C, MATLAB and Python)."""
    return repr(float(x))


def header_lines(p: dict[str, Any], comment: str) -> list[str]:
    how = (
        f"FSF: Ackermann, ITAE poles at omega0 = {p['design'].get('omega0')} rad/s"
        if p["design"].get("poles") is None
        else "FSF: Ackermann, user poles"
    )
    lines = [
        f"Rotary inverted pendulum gains, exported by rip-dash {p['rip_dash_version']}.",
        f"Preset: {p['preset']}; nonlinear model: {p['model'] or 'not chosen'}.",
        "State x = [theta, alpha, theta_dot, alpha_dot] [rad, rad, rad/s, rad/s],",
        "alpha = 0 upright; control law u = -K x [V], saturated at +-Vmax.",
        how + ".",
        f"LQR: Q = diag({p['design'].get('q')}), R = {p['design'].get('R')}.",
        "Swing-up inner PD loop (paper eq. 21-23): V = Kp (theta_i - theta) - Kd theta_dot.",
        "PID (paper section C), sample time Ts: V = -(C1 alpha + C2 theta) with",
        "C1(z) = Ki (z - za)(z - zb) / (z (z - 1)), C2(z) = Ko (z - zc) / z.",
        *loop_lines(p),
        "Design inputs: " + json.dumps(p["design"]),
    ]
    if p["sim"] is not None:
        lines.append("Simulation inputs: " + json.dumps(p["sim"]))
    # one physical line each, whatever a preset name contains
    return [f"{comment} {' '.join(line.split())}".rstrip() for line in lines]


def loop_lines(p: dict[str, Any]) -> list[str]:
    """Sample period, delays, state order, signs, units and encoder, in words."""
    loop, disc = p["loop"], p.get("discrete")
    ts, dly = loop["sample_period_s"], loop["delay_assumed"]
    lines = [
        f"Sample period of the FSF/LQR loop ts_fb = {ts!r} s (PID: its own Ts).",
        "Delay assumed: none by the continuous designs (K_fsf, K_lqr: designed in continuous time, "
        f"to be run every ts_fb); {dly['discrete_samples']} sample(s) = {dly['discrete_s']!r} s "
        "by the discrete designs (K_fsf_d, K_lqr_d: ZOH model at ts_fb).",
    ]
    if disc is not None and disc["delay_samples"] > 0:
        lines.append(
            "The discrete gains act on x_d = [" + ", ".join(disc["state"]) + "]: the state measured at "
            "sample k, then the voltages already commanded and not yet applied, oldest first [V]; "
            "u[k] is applied from sample k + d on."
        )
    sim = "none recorded" if loop["simulated_delay_s"] is None else f"{loop['simulated_delay_s']!r} s"
    lines += [
        f"Delay in the simulation inputs: {sim}.",
        "State order x = [theta, alpha, theta_dot, alpha_dot], units [rad, rad, rad/s, rad/s]; input V [V].",
        "Sign convention: " + loop["sign_convention"],
        f"Units: {loop['units']}.",
        f"Encoder: {loop['encoder_counts']} counts/rev, {loop['counts_to_rad']!r} rad per count.",
        f"Self-test: x_test = {p['selftest']['x']} (then u_past = {p['selftest']['u_past']} V for the "
        f"delay states), u_test = -K x_test (unsaturated) within {p['selftest']['tolerance_V']!r} V.",
    ]
    return lines
