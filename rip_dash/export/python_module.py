"""The Python module export (``.py``): plain values, and python-control objects when it is installed."""

from __future__ import annotations

from typing import Any

from rip_dash.export.compensator_text import py_text
from rip_dash.export.payload import (
    GAIN_UNITS,
    header_lines,
)
from rip_dash.plant.params import PARAM_INFO

__all__ = ["export_py"]


_PY_CONTROL_OBJECTS = """
# --- python-control objects (https://python-control.org), built from the values above
# when python-control is installed; without it this file defines the plain values only.
try:
    import control
    import numpy as np
except ImportError:
    HAVE_CONTROL = False
else:
    HAVE_CONTROL = True
    C = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]  # outputs theta, alpha [rad]
    D = [[0.0], [0.0]]
    _names = {
        "states": ["theta", "alpha", "theta_dot", "alpha_dot"],
        "outputs": ["theta", "alpha"],
    }
    # the plant linearised at upright, input V [V]
    sys_ol = control.ss(A, B, C, D, inputs=["V"], name="rip", **_names)
    G_theta = control.ss2tf(sys_ol[0, 0], name="G_theta")  # theta/V [rad/V]
    G_alpha = control.ss2tf(sys_ol[1, 0], name="G_alpha")  # alpha/V [rad/V]; common factor s: minreal
    # closed state-feedback loops u = -K x + d: input d [V] adds to the controller's voltage;
    # their poles are poles_fsf and poles_lqr
    _A, _B = np.array(A), np.array(B)
    sys_cl_fsf = control.ss(_A - _B @ np.array([K_fsf]), B, C, D, inputs=["d"], name="fsf", **_names)
    sys_cl_lqr = control.ss(_A - _B @ np.array([K_lqr]), B, C, D, inputs=["d"], name="lqr", **_names)
    # the discrete PID cascade at Ts: zero-order-hold plant, V = -(C1 alpha + C2 theta)
    sys_ol_d = control.c2d(sys_ol, Ts, method="zoh", name="rip_zoh")
    Gd_theta = control.ss2tf(sys_ol_d[0, 0], name="Gd_theta")  # theta/V in z
    Gd_alpha = control.ss2tf(sys_ol_d[1, 0], name="Gd_alpha")  # alpha/V in z; common factor z - 1
    _c1 = ([Ki, -Ki * (za + zb), Ki * za * zb], [1.0, -1.0, 0.0])  # Ki (z - za)(z - zb) / (z (z - 1))
    C1 = control.tf(*_c1, dt=Ts, inputs="alpha", outputs="u1", name="C1")
    C2 = control.tf([Ko, -Ko * zc], [1.0, 0.0], dt=Ts, inputs="theta", outputs="u2", name="C2")
    # [theta, alpha] -> C2 theta + C1 alpha, as one state-space block (MIMO tf2ss needs slycot)
    _K_pid = np.array([[1.0, 1.0]]) * control.append(control.tf2ss(C2), control.tf2ss(C1))
    # input r [V] adds to the PID's voltage; 7 poles: poles_pid but one of its two at z = 0
    # (the exported loop carries a spare delay state)
    sys_cl_pid = control.feedback(sys_ol_d, _K_pid, name="rip_pid")
"""


def export_py(p: dict[str, Any]) -> str:
    out = [
        '"""Rotary inverted pendulum gains exported by rip-dash: plain values and python-control objects."""',
        "",
        *header_lines(p, "#"),
        "# Every number is in SI units.",
        "",
    ]

    def var(name: str, value: Any, comment: str = "") -> None:
        out.append(f"{name} = {value!r}" + (f"  # {comment}" if comment else ""))

    var("rip_dash_version", p["rip_dash_version"])
    var("preset", p["preset"])
    var("model", p["model"], "nonlinear model")
    out += ["", "# plant parameters"]
    out.append("params = {")
    for key, value in p["params"].items():
        unit, desc = PARAM_INFO[key][:2] if key in PARAM_INFO else ("", "")
        out.append(f"    {key!r}: {value!r},  # {desc} [{unit}]")
    out.append("}")
    out += ["", "# linearisation at upright, x' = A x + B u"]
    var("A", p["A"])
    var("B", p["B"], "4 x 1 [rad/(s^2 V)]")
    out += ["", "# state feedback u = -K x; poles as [re, im] pairs [1/s]"]
    var("K_fsf", p["fsf"]["K"], GAIN_UNITS)
    var("poles_fsf", p["fsf"]["poles"])
    var("K_lqr", p["lqr"]["K"], GAIN_UNITS)
    var("poles_lqr", p["lqr"]["poles"])
    out += ["", "# the loop: sample period, delay, discrete gains u = -K_d x_d, encoder, self-test"]
    loop, st = p["loop"], p["selftest"]
    var("ts_fb", loop["sample_period_s"], "FSF/LQR sample period [s]")
    var("delay_samples", loop["delay_assumed"]["discrete_samples"], "assumed by K_*_d [samples]")
    if p.get("discrete") is not None:
        disc = p["discrete"]
        var("state_d", disc["state"], "what the discrete gains act on")
        var("K_fsf_d", disc["fsf"]["K"], "[V/rad, V/rad, V s/rad, V s/rad] then V/V on past voltages")
        var("poles_fsf_d", disc["fsf"]["poles_z"], "in z, [re, im]")
        var("K_lqr_d", disc["lqr"]["K"])
        var("poles_lqr_d", disc["lqr"]["poles_z"], "in z, [re, im]")
    var("encoder_counts", loop["encoder_counts"], "[counts/rev]")
    var("counts_to_rad", loop["counts_to_rad"], "2 pi / counts [rad/count]")
    var("sign_convention", loop["sign_convention"])
    var("x_test", st["x"], "[rad, rad, rad/s, rad/s]")
    var("u_past_test", st["u_past"], "[V], oldest first, for the delay states")
    var("u_test", st["u"], "-K x_test [V] per gain")
    var("selftest_tol", st["tolerance_V"], "[V]")
    out += ["", "# swing-up inner PD position loop"]
    var("Kp_swing", p["swingup"]["Kp"], "[V/rad]")
    var("Kd_swing", p["swingup"]["Kd"], "[V s/rad]")
    out += ["", "# discrete PID cascade"]
    pid = p["pid"]
    var("Ts", pid["ts"], "sample time [s]")
    var("Ki", pid["Ki"], "C1 gain on alpha [V/rad]")
    var("za", pid["za"], "C1 zero")
    var("zb", pid["zb"], "C1 zero")
    var("Ko", pid["Ko"], "C2 gain on theta [V/rad]")
    var("zc", pid["zc"], "C2 zero")
    var("poles_pid", pid["closed_loop_poles"], "closed-loop poles in z, [re, im]")
    out += ["", "# inputs the gains were designed from"]
    var("design", p["design"])
    var("sim", p["sim"])
    text = "\n".join(out) + "\n" + _PY_CONTROL_OBJECTS
    return text + py_text(p["compensator"]) if p.get("compensator") is not None else text
