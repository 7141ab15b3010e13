"""The MATLAB / Octave script export (``.m``)."""

from __future__ import annotations

from typing import Any

from rip_dash.export.compensator_text import m_lines
from rip_dash.export.payload import (
    GAIN_UNITS,
    header_lines,
    num,
)
from rip_dash.plant.params import PARAM_INFO

__all__ = ["export_m"]


def _m_value(v: Any) -> str | None:
    """MATLAB literal of a JSON-ready value, or None if it has none."""
    if v is None:
        return "[]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return num(v)
    if isinstance(v, str):  # one line, quotes doubled
        return "'" + " ".join(v.split()).replace("'", "''") + "'"
    if isinstance(v, list):
        if all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            return "[" + ", ".join(num(x) for x in v) + "]"
        if all(isinstance(x, list) and len(x) == 2 for x in v):  # [re, im] pairs
            return "[" + "; ".join(f"complex({num(a)}, {num(b)})" for a, b in v) + "]"
    return None


def _m_matrix(rows: list[list[float]]) -> str:
    return "[" + "; ".join(", ".join(num(x) for x in row) for row in rows) + "]"


def _m_poles(pairs: list[list[float]]) -> str:
    return "[" + "; ".join(f"complex({num(a)}, {num(b)})" for a, b in pairs) + "]"


def export_m(p: dict[str, Any]) -> str:
    out = [*header_lines(p, "%"), "% Every number is in SI units.", ""]
    out.append("% --- plant parameters")
    for name, value in p["params"].items():
        unit, desc = PARAM_INFO[name][:2] if name in PARAM_INFO else ("", "")
        out.append(f"{name} = {num(value)};  % {desc} [{unit}]")
    out += ["", "% --- linearisation at upright, x' = A x + B u"]
    out.append(f"A = {_m_matrix(p['A'])};")
    out.append(f"B = {_m_matrix(p['B'])};  % [rad/(s^2 V)]")
    out += ["", "% --- state feedback, u = -K x"]
    out.append(f"K_fsf = {_m_matrix([p['fsf']['K']])};  % {GAIN_UNITS}")
    out.append(f"poles_fsf = {_m_poles(p['fsf']['poles'])};  % eig(A - B K_fsf) [1/s]")
    out.append(f"K_lqr = {_m_matrix([p['lqr']['K']])};  % {GAIN_UNITS}")
    out.append(f"poles_lqr = {_m_poles(p['lqr']['poles'])};  % eig(A - B K_lqr) [1/s]")
    out += _m_loop(p)
    out += ["", "% --- swing-up inner PD position loop"]
    out.append(f"Kp_swing = {num(p['swingup']['Kp'])};  % [V/rad]")
    out.append(f"Kd_swing = {num(p['swingup']['Kd'])};  % [V s/rad]")
    out += ["", "% --- discrete PID cascade"]
    pid = p["pid"]
    out.append(f"Ts = {num(pid['ts'])};  % sample time [s]")
    out.append(f"Ki = {num(pid['Ki'])};  % C1 gain on alpha [V/rad]")
    out.append(f"za = {num(pid['za'])};  % C1 zero")
    out.append(f"zb = {num(pid['zb'])};  % C1 zero")
    out.append(f"Ko = {num(pid['Ko'])};  % C2 gain on theta [V/rad]")
    out.append(f"zc = {num(pid['zc'])};  % C2 zero")
    out.append(f"poles_pid = {_m_poles(pid['closed_loop_poles'])};  % closed-loop poles in z")
    out += ["", "% --- inputs the gains were designed from"]
    for struct, values in (("design_inputs", p["design"]), ("sim_inputs", p["sim"] or {})):
        for key, value in values.items():
            lit = _m_value(value)
            if lit is not None:
                out.append(f"{struct}.{key} = {lit};")
    out.append(f"model = {_m_value(p['model'])};  % nonlinear model simulated")
    out.append(f"preset = {_m_value(p['preset'])};")
    if p.get("compensator") is not None:
        out += m_lines(p["compensator"])
    return "\n".join(out) + "\n"


def _m_loop(p: dict[str, Any]) -> list[str]:
    """The sample period, the discrete gains, the encoder factor and the self-test, in MATLAB."""
    loop = p["loop"]
    out = ["", "% --- the loop: sample period, delay, discrete gains u = -K_d x_d, encoder"]
    out.append(f"ts_fb = {num(loop['sample_period_s'])};  % FSF/LQR sample period [s]")
    out.append(f"delay_samples = {loop['delay_assumed']['discrete_samples']};  % assumed by K_*_d [samples]")
    if p.get("discrete") is not None:
        disc = p["discrete"]
        units = (
            "[" + ", ".join(["V/rad", "V/rad", "V s/rad", "V s/rad"] + ["V/V"] * disc["delay_samples"]) + "]"
        )
        out.append(f"% x_d = [{', '.join(disc['state'])}]")
        out.append(f"K_fsf_d = {_m_matrix([disc['fsf']['K']])};  % {units}")
        out.append(f"poles_fsf_d = {_m_poles(disc['fsf']['poles_z'])};  % in z")
        out.append(f"K_lqr_d = {_m_matrix([disc['lqr']['K']])};  % {units}")
        out.append(f"poles_lqr_d = {_m_poles(disc['lqr']['poles_z'])};  % in z")
    out.append(f"encoder_counts = {loop['encoder_counts']};  % [counts/rev]")
    out.append(f"counts_to_rad = {num(loop['counts_to_rad'])};  % 2 pi / counts [rad/count]")
    st = p["selftest"]
    out.append(f"x_test = {_m_matrix([st['x']])};  % [rad, rad, rad/s, rad/s]")
    out.append(f"u_past_test = {_m_matrix([st['u_past']]) if st['u_past'] else '[]'};  % [V], oldest first")
    for name, u in st["u"].items():
        out.append(f"u_test_{name} = {num(u)};  % -K x_test [V]")
    out.append(f"selftest_tol = {num(st['tolerance_V'])};  % [V]")
    return out
