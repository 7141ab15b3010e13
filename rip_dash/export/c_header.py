"""The C header export (``.h``), with ``rip_u`` and the boot-time ``rip_selftest()``."""

from __future__ import annotations

import re
from typing import Any

from rip_dash.export.payload import (
    GAIN_UNITS,
    ExportError,
    header_lines,
    num,
)
from rip_dash.plant.params import PARAM_INFO

__all__ = ["export_h"]


def _c_name(*parts: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", "_".join(parts)).upper()


def _c_array(v: list[Any]) -> str:
    return "{" + ", ".join(num(x) for x in v) + "}"


def export_h(p: dict[str, Any]) -> str:
    out = ["/*"]
    out += [line.replace("*/", "* /").replace("/*", "/ *") for line in header_lines(p, " *")]
    out += [" * Every number is in SI units.", " */", "#ifndef RIP_GAINS_H", "#define RIP_GAINS_H", ""]
    seen: set[str] = set()

    def decl(name: str, dims: str, value: str, comment: str) -> None:
        if name in seen:
            raise ExportError(f"C export: two values map to the symbol {name}")
        seen.add(name)
        out.append(f"static const double {name}{dims} = {value};  /* {comment} */")

    out.append("/* plant parameters */")
    for key, value in p["params"].items():
        unit, desc = PARAM_INFO[key][:2] if key in PARAM_INFO else ("", key)
        decl(_c_name("RIP_PARAM", key), "", num(value), f"{key}: {desc} [{unit}]")
    out += ["", "/* linearisation at upright, x' = A x + B u */"]
    decl("RIP_A", "[4][4]", "{" + ", ".join(_c_array(r) for r in p["A"]) + "}", "row-major")
    decl("RIP_B", "[4]", _c_array([r[0] for r in p["B"]]), "column [rad/(s^2 V)]")
    out += ["", "/* state feedback, u = -K x */"]
    decl("RIP_K_FSF", "[4]", _c_array(p["fsf"]["K"]), f"full state feedback {GAIN_UNITS}")
    decl("RIP_K_LQR", "[4]", _c_array(p["lqr"]["K"]), f"LQR {GAIN_UNITS}")
    for tag in ("fsf", "lqr"):
        poles = p[tag]["poles"]
        n = len(poles)
        decl(_c_name("RIP_POLES", tag, "RE"), f"[{n}]", _c_array([a for a, _ in poles]), "real parts [1/s]")
        decl(
            _c_name("RIP_POLES", tag, "IM"),
            f"[{n}]",
            _c_array([b for _, b in poles]),
            "imaginary parts [1/s]",
        )
    out += ["", "/* the loop: sample period, delay, discrete gains u = -K_d x_d, encoder, self-test data */"]
    _h_loop(p, decl)
    out += ["", "/* swing-up inner PD position loop */"]
    decl("RIP_KP_SWING", "", num(p["swingup"]["Kp"]), "[V/rad]")
    decl("RIP_KD_SWING", "", num(p["swingup"]["Kd"]), "[V s/rad]")
    out += ["", "/* discrete PID cascade */"]
    pid = p["pid"]
    decl("RIP_PID_TS", "", num(pid["ts"]), "sample time [s]")
    decl("RIP_PID_KI", "", num(pid["Ki"]), "C1 gain on alpha [V/rad]")
    decl("RIP_PID_ZA", "", num(pid["za"]), "C1 zero")
    decl("RIP_PID_ZB", "", num(pid["zb"]), "C1 zero")
    decl("RIP_PID_KO", "", num(pid["Ko"]), "C2 gain on theta [V/rad]")
    decl("RIP_PID_ZC", "", num(pid["zc"]), "C2 zero")
    cl = pid["closed_loop_poles"]
    decl("RIP_PID_POLES_RE", f"[{len(cl)}]", _c_array([a for a, _ in cl]), "closed-loop poles in z, real")
    decl("RIP_PID_POLES_IM", f"[{len(cl)}]", _c_array([b for _, b in cl]), "closed-loop poles in z, imag")
    out += ["", "/* numeric design and simulation inputs */"]
    for prefix, values in (("RIP_DESIGN", p["design"]), ("RIP_SIM", p["sim"] or {})):
        for key, value in values.items():
            name = _c_name(prefix, key)
            if isinstance(value, bool):
                decl(name, "", "1.0" if value else "0.0", f"{key} (boolean)")
            elif isinstance(value, int | float):
                decl(name, "", num(value), key)
            elif (
                isinstance(value, list)
                and value
                and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
            ):
                decl(name, f"[{len(value)}]", _c_array(value), key)
    out += _h_selftest(p)
    out += ["", "#endif /* RIP_GAINS_H */"]
    return "\n".join(out) + "\n"


def _h_loop(p: dict[str, Any], decl: Any) -> None:
    """Sample period, delay, discrete gains, encoder factor and self-test data, as C constants."""
    loop, st = p["loop"], p["selftest"]
    decl("RIP_TS_FB", "", num(loop["sample_period_s"]), "FSF/LQR sample period [s]")
    delay = loop["delay_assumed"]["discrete_samples"]
    decl("RIP_DELAY_SAMPLES", "", num(float(delay)), "delay assumed by RIP_K_*_D [samples of RIP_TS_FB]")
    if p.get("discrete") is not None:
        disc = p["discrete"]
        n = len(disc["fsf"]["K"])
        decl("RIP_N_K_D", "", num(float(n)), "entries of a discrete gain: 4 + delay")
        what = f"x_d = [{', '.join(disc['state'])}]"
        decl("RIP_K_FSF_D", f"[{n}]", _c_array(disc["fsf"]["K"]), f"discrete FSF on {what}")
        decl("RIP_K_LQR_D", f"[{n}]", _c_array(disc["lqr"]["K"]), f"discrete LQR on {what}")
    decl("RIP_ENCODER_COUNTS", "", num(float(loop["encoder_counts"])), "[counts/rev]")
    decl("RIP_COUNTS_TO_RAD", "", num(loop["counts_to_rad"]), "angle = counts * this [rad/count]")
    x_test = st["x"] + st["u_past"]
    decl(
        "RIP_SELFTEST_X",
        f"[{len(x_test)}]",
        _c_array(x_test),
        "x_test [rad, rad, rad/s, rad/s], then u_past [V]",
    )
    for name, u in st["u"].items():
        decl(_c_name("RIP_SELFTEST_U", name), "", num(u), f"-K x_test for {name} [V]")
    decl("RIP_SELFTEST_TOL", "", num(st["tolerance_V"]), "[V]")


_H_SELFTEST = """
/* u = -K x for a gain of n entries [V], unsaturated: the reference control law. */
static inline double rip_u(const double *K, const double *x, int n)
{
    double u = 0.0;
    int i;
    for (i = 0; i < n; ++i) u -= K[i] * x[i];
    return u;
}

/* The law the self-test checks: the firmware may define its own before including this
 * header, e.g. #define RIP_U(K, x, n) my_control_law(K, x, n), returning -K x in volts. */
#ifndef RIP_U
#define RIP_U(K, x, n) rip_u((K), (x), (n))
#endif

static inline int rip_selftest_one(const double *K, int n, double expected)
{
    double err = RIP_U(K, RIP_SELFTEST_X, n) - expected;
    return (err < 0.0 ? -err : err) <= RIP_SELFTEST_TOL ? 0 : 1;
}

/* Boot-time check: 0 when RIP_U reproduces u_test = -K x_test for every gain within
 * RIP_SELFTEST_TOL; otherwise bit 0 (FSF), 1 (LQR), 2 (discrete FSF), 3 (discrete LQR) is set
 * for each gain that does not. */
static inline int rip_selftest(void)
{
    int fail = 0;
    fail |= rip_selftest_one(RIP_K_FSF, 4, RIP_SELFTEST_U_FSF) << 0;
    fail |= rip_selftest_one(RIP_K_LQR, 4, RIP_SELFTEST_U_LQR) << 1;
@DISCRETE@    return fail;
}
"""


def _h_selftest(p: dict[str, Any]) -> list[str]:
    discrete = ""
    if p.get("discrete") is not None:
        n = len(p["discrete"]["fsf"]["K"])
        discrete = (
            f"    fail |= rip_selftest_one(RIP_K_FSF_D, {n}, RIP_SELFTEST_U_FSF_DISCRETE) << 2;\n"
            f"    fail |= rip_selftest_one(RIP_K_LQR_D, {n}, RIP_SELFTEST_U_LQR_DISCRETE) << 3;\n"
        )
    return _H_SELFTEST.replace("@DISCRETE@", discrete).split("\n")
