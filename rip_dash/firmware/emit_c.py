"""The C99 controller of a :class:`~rip_dash.firmware.spec.FirmwareSpec`: ``rip_controller.h`` and ``.c``.

The step is written out (no loops, no tables): each product of a nonzero coefficient and a
state or measurement, summed left to right in the order of :mod:`rip_dash.firmware.reference`
(a zero coefficient's term is left out; adding ``0 * x`` changes no bit of a finite sum), so
the double build reproduces the reference and the code has no branch that depends on the
data beyond the mode's. The self-test's inputs are computed by integer arithmetic (the same in
C and Python, :func:`selftest_counts`), its expected outputs are embedded.
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash import __version__
from rip_dash.firmware.reference import Reference
from rip_dash.firmware.spec import FirmwareSpec

__all__ = [
    "SELFTEST_N",
    "SELFTEST_TOL_F32",
    "SELFTEST_TOL_F64",
    "c_files",
    "selftest_counts",
    "selftest_expected",
]

#: Samples of the self-test sequence.
SELFTEST_N = 50
#: Agreement rip_selftest() asks for [V], per build: the expected outputs are stored as
#: floats (6e-8 relative), the float32 build errs by about 1e-6 V on this sequence; any wiring
#: mistake of the test set changes an output by more than 0.05 V or a mode.
SELFTEST_TOL_F64 = 1e-4
SELFTEST_TOL_F32 = 2e-3


def selftest_counts(spec: FirmwareSpec) -> np.ndarray:
    """The self-test input, ``(SELFTEST_N, 2)`` int counts ``[theta, alpha]``.

    In tenths of a degree ``t, a`` at sample ``k``, each turned into counts by
    ``(d10 * counts_per_rev) / 3600`` rounded towards zero (64-bit integers, as in the C):

    * ``k < 20`` (balance, within 1 deg): ``t = (7 k mod 20) - 10``, ``a = (3 k mod 16) - 8``;
    * ``20 <= k < 34``: alpha leaves the catch window and turns past 180 deg,
      ``a = 140 (k - 19) + 30`` (wrapped at k = 33: the state shift), ``t = 20``;
    * ``34 <= k < 48``: it comes back, ``a = 1990 - 142 (k - 33)``, caught at k = 47 (0.2 deg).

    No sample is at 90 deg, where the swing-up's ``sign(alpha_dot cos alpha)`` would be
    decided by rounding (a float32 build would differ from the reference there);
    * ``k = 48``: the arm beyond the limit, ``t = 10 (limit in deg) + 50``: FAULT, 0 V;
    * ``k = 49``: back inside, ``t = 0``: still FAULT (latched), 0 V.
    """
    lim10 = int(math.floor(math.degrees(spec.theta_limit) * 10.0)) + 50
    out = np.zeros((SELFTEST_N, 2), dtype=np.int64)
    for k in range(SELFTEST_N):
        if k < 20:
            t, a = (7 * k) % 20 - 10, (3 * k) % 16 - 8
        elif k < 34:
            t, a = 20, 140 * (k - 19) + 30
        elif k < 48:
            t, a = 20, 1990 - 142 * (k - 33)
        else:
            t, a = (lim10 if k == 48 else 0), 0
        out[k] = [_d10_counts(t, spec.counts_theta), _d10_counts(a, spec.counts_alpha)]
    return out


def _d10_counts(d10: int, cpr: int) -> int:
    q = abs(d10) * cpr // 3600  # C's division truncates towards zero
    return q if d10 >= 0 else -q


def selftest_expected(spec: FirmwareSpec) -> tuple[np.ndarray, np.ndarray]:
    """The reference's voltages [V] and modes on :func:`selftest_counts`."""
    ref = Reference(spec)
    u, m = [], []
    for ct, ca in selftest_counts(spec):
        u.append(ref.step(int(ct), int(ca)))
        m.append(ref.mode)
    return np.array(u), np.array(m)


def _lit(v: float, f32: bool) -> str:
    text = repr(float(v))
    if "e" not in text and "." not in text:
        text += ".0"
    return text + ("f" if f32 else "")


def _sum(terms: list[tuple[float, str]], f32: bool) -> str:
    """``c0 * v0 + c1 * v1 + ...`` over the nonzero coefficients, left to right; ``0`` if none."""
    out = ""
    for c, v in terms:  # a - b * x is a + (-b) * x to the last bit: negation is exact
        if c == 0.0:
            continue
        if not out:
            out = f"{_lit(c, f32)} * {v}"
        else:
            out += f" {'-' if c < 0 else '+'} {_lit(abs(c), f32)} * {v}"
    return out or _lit(0.0, f32)


#: The swing-up constants as the header defines them: (field, macro, unit, meaning).
SWING_MACROS = (
    ("c", "RIP_SW_C", "kg m^2", "c = Jp + m lp^2, the pendulum's inertia about its pivot"),
    ("b", "RIP_SW_B", "kg m^2", "b = m lp r, the arm-pendulum coupling"),
    ("mr2", "RIP_SW_MR2", "kg m^2", "m r^2"),
    ("d", "RIP_SW_D", "N m", "d = m g lp"),
    ("mu", "RIP_SW_MU", "rad/(s^2 J)", "energy gain"),
    ("Er", "RIP_SW_ER", "J", "energy target (0: upright at rest)"),
    ("amax", "RIP_SW_AMAX", "rad/s^2", "arm acceleration limit"),
    ("kc", "RIP_SW_KC", "1/s^2", "arm centring on theta"),
    ("kd", "RIP_SW_KD", "1/s", "arm centring on theta_dot"),
    ("a_m", "RIP_SW_AM", "rad/(s^2 V)", "servo model theta'' = a_m V - b_m theta'"),
    ("b_m", "RIP_SW_BM", "1/s", "servo model's damping"),
)


def _swing_defines(spec: FirmwareSpec, f32: bool) -> list[str]:
    su = spec.swingup
    if su is None:
        return []
    out = [
        "/* The energy swing-up (E = 1/2 c al'^2 - b cos(al) th' al' + 1/2 m r^2 th'^2 + d (cos al - 1)) */"
    ]
    for fld, macro, unit, what in SWING_MACROS:
        out.append(f"#define {macro} ({_lit(getattr(su, fld), f32)}) /* [{unit}] {what} */")
    return out


def _matrix_comment(spec: FirmwareSpec) -> list[str]:
    """The compensator's matrices, row by row, as a comment (the code has them written out)."""
    out = ["/* The compensator (rows: the states x_c in the header's order; y = [theta, alpha] [rad]):"]
    for name, m in (("Ac", spec.Ac), ("Bc", spec.Bc), ("Ec", spec.Ec[:, None]), ("Cc", spec.Cc),
                    ("Dc", spec.Dc), ("Ce", spec.Ce), ("De", spec.De)):  # fmt: skip
        for i, row in enumerate(m):
            out.append(f" * {name if i == 0 else '':2} [" + ", ".join(f"{v: .10g}" for v in row) + "]")
    return [*out, " */"]


def _row(coef: np.ndarray, names: list[str]) -> list[tuple[float, str]]:
    return [(float(c), n) for c, n in zip(coef, names, strict=True)]


def _header(spec: FirmwareSpec, f32: bool, provenance: list[str]) -> str:
    real = "float" if f32 else "double"
    nc = spec.nc
    su = spec.swingup
    lines = [
        "/* rip_controller.h: the complete controller exported by rip-dash " + __version__ + ".",
        *[" * " + p for p in provenance],
        " *",
        " * Call rip_init() once, then rip_step() once every RIP_TS seconds with the two encoders'",
        " * signed counts; apply the voltage it returns at once. Count 0 of the pendulum encoder is the",
        " * pendulum UPRIGHT (alpha = 0); on a rig that boots hanging, start its count at",
        " * RIP_ALPHA_COUNTS_PER_REV / 2. Count 0 of the arm encoder is theta = 0.",
        " * Sign convention: positive V accelerates the arm towards +theta; alpha > 0 is the",
        " * pendulum's top leaning towards -theta (at upright, +V accelerates alpha towards +).",
        " * Angles [rad]: theta = counts * 2 pi / RIP_THETA_COUNTS_PER_REV (not wrapped), alpha the",
        " * same, wrapped to (-pi, pi]. Measurement y = [theta, alpha] [rad].",
        f" * Compensator, RIP_NC = {nc} states x_c (units of each state below):",
        " *   x_c[k+1] = Ac x_c[k] + Bc y[k] + Ec u[k]  (u: the commanded, saturated voltage [V])",
        " *   u_balance = Cc x_c[k] + Dc y[k] [V]",
        " *   x_hat = Ce x_c[k] + De y[k] = [theta, alpha, theta_dot, alpha_dot] [rad, rad, rad/s, rad/s],",
        " *   the state estimate the swing-up's energy law reads.",
        " * State order of x_c: " + ", ".join(spec_state_names(spec)) + ".",
        " * Modes: OFF 0 V; SWING energy swing-up; BALANCE the compensator; FAULT 0 V, latched until",
        " * rip_init (|theta| > RIP_THETA_LIMIT, or a non-number). Balance is entered within",
        " * RIP_CATCH_ENTER of upright and left beyond RIP_CATCH_EXIT. Output saturated at +-RIP_VMAX.",
        *[" * " + n for n in spec.notes],
        " * C99, no allocation, no library beyond <math.h> and <stdint.h>; each step takes the same",
        " * operations whatever the data (apart from the mode).",
        " */",
        "#ifndef RIP_CONTROLLER_H",
        "#define RIP_CONTROLLER_H",
        "",
        "#include <stdint.h>",
        "",
        f"typedef {real} rip_real; /* the arithmetic of this build ({'--float32' if f32 else 'double'}) */",
        "",
        f"#define RIP_TS {_lit(spec.ts, False)} /* sample period [s] */",
        f"#define RIP_NC {nc} /* compensator states */",
        f"#define RIP_THETA_COUNTS_PER_REV {spec.counts_theta}L /* arm encoder [counts/rev] */",
        f"#define RIP_ALPHA_COUNTS_PER_REV {spec.counts_alpha}L /* pendulum encoder [counts/rev] */",
        f"#define RIP_VMAX {_lit(spec.vmax, f32)} /* saturation [V] */",
        f"#define RIP_THETA_LIMIT {_lit(spec.theta_limit, f32)} /* arm-angle limit [rad]"
        f" ({math.degrees(spec.theta_limit):g} deg) */",
        f"#define RIP_CATCH_ENTER {_lit(spec.catch_enter, f32)} /* catch window, in [rad]"
        f" ({math.degrees(spec.catch_enter):g} deg) */",
        f"#define RIP_CATCH_EXIT {_lit(spec.catch_exit, f32)} /* catch window, out [rad]"
        f" ({math.degrees(spec.catch_exit):g} deg) */",
        f"#define RIP_SWINGUP {0 if su is None else 1} /* 1: energy swing-up outside the window */",
        "#define RIP_MODE_OFF 0",
        "#define RIP_MODE_SWING 1",
        "#define RIP_MODE_BALANCE 2",
        "#define RIP_MODE_FAULT 3",
        f"#define RIP_SELFTEST_N {SELFTEST_N} /* samples of the self-test sequence */",
        *_swing_defines(spec, f32),
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "typedef struct {",
        "    rip_real x[RIP_NC]; /* compensator state x_c */",
        "    int32_t turns;      /* whole turns added to wrap alpha at the last sample */",
        "    uint8_t mode;       /* RIP_MODE_* */",
        "    uint8_t started;    /* 0 until the first rip_step after rip_init */",
        "} rip_controller_t;",
        "",
        "void rip_init(rip_controller_t *c);",
        "/* The voltage [V] to apply now; call once every RIP_TS seconds. */",
        "float rip_step(rip_controller_t *c, int32_t theta_counts, int32_t alpha_counts);",
        "/* rip_step in this build's precision (the tests compare it with rip-dash's reference). */",
        "rip_real rip_step_real(rip_controller_t *c, int32_t theta_counts, int32_t alpha_counts);",
        "int rip_mode(const rip_controller_t *c);",
        "/* 0 when rip_step reproduces, on the documented sequence, the voltages and modes rip-dash",
        " * computed for these constants; else 1 + the first sample that differs. Uses its own state. */",
        "int rip_selftest(void);",
        "/* The self-test's input at sample k (0 <= k < RIP_SELFTEST_N) [counts]. */",
        "void rip_selftest_input(int k, int32_t *theta_counts, int32_t *alpha_counts);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "#endif /* RIP_CONTROLLER_H */",
        "",
    ]
    return "\n".join(lines)


def spec_state_names(spec: FirmwareSpec) -> list[str]:
    """The documented names (with units) of the compensator's states, x0 ... x(nc-1)."""
    names = getattr(spec, "state_names", None)
    if names:
        return list(names)
    return [f"x{i}" for i in range(spec.nc)]


def _math(f32: bool) -> dict[str, str]:
    if f32:
        return {"floor": "floorf", "fabs": "fabsf", "cos": "cosf"}
    return {"floor": "floor", "fabs": "fabs", "cos": "cos"}


def _swing_code(spec: FirmwareSpec, f32: bool) -> list[str]:
    su = spec.swingup
    if su is None:
        return ["    us = 0;"]
    xs = [f"c->x[{j}]" for j in range(spec.nc)]
    out = []
    for i, name in enumerate(("th", "al", "vth", "val")):
        terms = _row(spec.Ce[i], xs) + _row(spec.De[i], ["y0", "y1"])
        out.append(f"    xh_{name} = {_sum(terms, f32)};")
    cos = _math(f32)["cos"]
    h, one = _lit(0.5, f32), _lit(1.0, f32)
    out += [
        f"    cal = {cos}(xh_al);",
        f"    e = {h} * RIP_SW_C * xh_val * xh_val - RIP_SW_B * cal * xh_vth * xh_val"
        f" + {h} * RIP_SW_MR2 * xh_vth * xh_vth + RIP_SW_D * (cal - {one}); /* [J] */",
        f"    acc = RIP_SW_MU * (RIP_SW_ER - e) * (xh_val * cal >= 0 ? {one} : -{one}); /* [rad/s^2] */",
        "    if (acc < -RIP_SW_AMAX) acc = -RIP_SW_AMAX;",
        "    if (acc > RIP_SW_AMAX) acc = RIP_SW_AMAX;",
        "    acc = acc - RIP_SW_KC * xh_th - RIP_SW_KD * xh_vth;",
        "    us = (acc + RIP_SW_BM * xh_vth) / RIP_SW_AM; /* the servo model inverted [V] */",
    ]
    return out


def _step_code(spec: FirmwareSpec, f32: bool) -> list[str]:
    m = _math(f32)
    nc = spec.nc
    L = lambda v: _lit(v, f32)  # noqa: E731
    xs = [f"c->x[{j}]" for j in range(nc)]
    init = [f"        c->x[{i}] = {_sum(_row(spec.x0_gain[i], ['y0', 'y1']), f32)};" for i in range(nc)]
    shift = [
        f"        c->x[{i}] = c->x[{i}] + {L(w)} * shift;" for i, w in enumerate(spec.wrap_gain) if w != 0
    ]
    reset = [f"            c->x[{i}] = 0;" for i, r in enumerate(spec.reset) if r]
    reset += [f"            c->x[{i}] = c->x[{j}];" for i, j in enumerate(spec.catch_copy) if j >= 0]
    nxt = [
        f"    n[{i}] = {_sum(_row(spec.Ac[i], xs) + _row(spec.Bc[i], ['y0', 'y1']), f32)}"
        + (f" + {L(spec.Ec[i])} * u;" if spec.Ec[i] != 0 else ";")
        for i in range(nc)
    ]
    exit_mode = "RIP_MODE_SWING" if spec.swingup is not None else "RIP_MODE_OFF"
    enter = "RIP_CATCH_ENTER" if spec.swingup is not None else "RIP_CATCH_EXIT"
    return [
        "rip_real rip_step_real(rip_controller_t *c, int32_t theta_counts, int32_t alpha_counts)",
        "{",
        "    rip_real y0, y1, a, fl, shift, ul, us, u, n[RIP_NC];",
        "    rip_real xh_th, xh_al, xh_vth, xh_val, cal, e, acc;",
        "    int32_t m = 0;",
        "    int i;",
        "    (void)xh_th; (void)xh_al; (void)xh_vth; (void)xh_val; (void)cal; (void)e; (void)acc;",
        "    if (c->mode == RIP_MODE_FAULT) return 0;",
        "    y0 = (rip_real)theta_counts * RIP_THETA_RAD_PER_COUNT;",
        "    a = (rip_real)alpha_counts * RIP_ALPHA_RAD_PER_COUNT;",
        "    y1 = a;",
        "    if (!(-RIP_PI < a && a <= RIP_PI)) { /* wrap to (-pi, pi], as rip_dash.sim.angles.wrap */",
        f"        fl = {m['floor']}((RIP_PI - a) / RIP_TURN);",
        "        m = (int32_t)fl;",
        "        y1 = a + RIP_TURN * fl;",
        "    }",
        f"    if ({m['fabs']}(y0) > RIP_THETA_LIMIT) {{ c->mode = RIP_MODE_FAULT; return 0; }}",
        "    if (!c->started) { /* the state at rest at the first measurement */",
        *init,
        "        c->turns = m;",
        f"        c->mode = {m['fabs']}(y1) < {enter} ? RIP_MODE_BALANCE : {exit_mode};",
        "        c->started = 1;",
        "    } else if (m != c->turns) { /* alpha's wrap changed: states carrying alpha follow */",
        "        shift = RIP_TURN * (rip_real)(m - c->turns);",
        *shift,
        "        (void)shift;",
        "        c->turns = m;",
        "    }",
        "    if (c->mode == RIP_MODE_BALANCE) {",
        f"        if ({m['fabs']}(y1) > RIP_CATCH_EXIT) c->mode = {exit_mode};",
        f"    }} else if ({m['fabs']}(y1) < RIP_CATCH_ENTER) {{",
        "        c->mode = RIP_MODE_BALANCE; /* caught: the law's memory starts afresh */",
        *reset,
        "    }",
        f"    ul = {_sum(_row(spec.Cc[0], xs) + _row(spec.Dc[0], ['y0', 'y1']), f32)}; /* [V] */",
        *_swing_code(spec, f32),
        "    u = c->mode == RIP_MODE_BALANCE ? ul : (c->mode == RIP_MODE_SWING ? us : 0);",
        "    if (u != u) { c->mode = RIP_MODE_FAULT; return 0; } /* not a number */",
        "    if (u < -RIP_VMAX) u = -RIP_VMAX;",
        "    if (u > RIP_VMAX) u = RIP_VMAX;",
        *nxt,
        "    for (i = 0; i < RIP_NC; i++) c->x[i] = n[i];",
        "    return u;",
        "}",
    ]


def _selftest_code(spec: FirmwareSpec, f32: bool) -> list[str]:
    u, modes = selftest_expected(spec)
    lim10 = int(math.floor(math.degrees(spec.theta_limit) * 10.0)) + 50
    us = ",\n    ".join(
        ", ".join(_lit(np.float32(v), True) for v in u[i : i + 4]) for i in range(0, len(u), 4)
    )
    ms = "".join(str(int(v)) for v in modes)
    tol = SELFTEST_TOL_F32 if f32 else SELFTEST_TOL_F64
    return [
        "static int32_t rip_d10_counts(int32_t d10, int32_t cpr) /* tenths of a degree -> counts */",
        "{",
        "    int64_t q = ((int64_t)(d10 < 0 ? -d10 : d10) * cpr) / 3600;",
        "    return (int32_t)(d10 < 0 ? -q : q);",
        "}",
        "",
        "/* The documented sequence (rip_dash.firmware.emit_c.selftest_counts), in 0.1 deg:",
        " * k < 20 balance: t = (7k mod 20) - 10, a = (3k mod 16) - 8; 20 <= k < 34: t = 20,",
        " * a = 140 (k - 19) + 30 (out of the window, past 180 deg); 34 <= k < 48: t = 20,",
        " * a = 1990 - 142 (k - 33) (caught at k = 47); k = 48: t = the limit + 5 deg (FAULT);",
        " * k = 49: t = 0, still FAULT. Theta and alpha differ at every balance sample, so swapped",
        " * encoders, a flipped sign or a wrong counts-per-rev each change an output or a mode. */",
        "void rip_selftest_input(int k, int32_t *theta_counts, int32_t *alpha_counts)",
        "{",
        "    int32_t t, a;",
        "    if (k < 20) { t = (7 * k) % 20 - 10; a = (3 * k) % 16 - 8; }",
        "    else if (k < 34) { t = 20; a = 140 * (int32_t)(k - 19) + 30; }",
        "    else if (k < 48) { t = 20; a = 1990 - 142 * (int32_t)(k - 33); }",
        f"    else {{ t = k == 48 ? {lim10} : 0; a = 0; }}",
        "    *theta_counts = rip_d10_counts(t, RIP_THETA_COUNTS_PER_REV);",
        "    *alpha_counts = rip_d10_counts(a, RIP_ALPHA_COUNTS_PER_REV);",
        "}",
        "",
        "/* rip-dash's reference voltages [V] and modes on that sequence */",
        f"static const float rip_selftest_u[RIP_SELFTEST_N] = {{\n    {us}\n}};",
        f'static const char rip_selftest_mode[RIP_SELFTEST_N + 1] = "{ms}";',
        f"#define RIP_SELFTEST_TOL {_lit(tol, f32)} /* [V] */",
        "",
        "int rip_selftest(void)",
        "{",
        "    rip_controller_t c;",
        "    int32_t t, a;",
        "    rip_real u, d;",
        "    int k;",
        "    rip_init(&c);",
        "    for (k = 0; k < RIP_SELFTEST_N; k++) {",
        "        rip_selftest_input(k, &t, &a);",
        "        u = rip_step_real(&c, t, a);",
        "        d = u - (rip_real)rip_selftest_u[k];",
        "        if (d > RIP_SELFTEST_TOL || d < -RIP_SELFTEST_TOL || c.mode != rip_selftest_mode[k] - '0')",
        "            return 1 + k;",
        "    }",
        "    return 0;",
        "}",
    ]


def c_files(spec: FirmwareSpec, *, f32: bool = False, provenance: list[str] | None = None) -> dict[str, str]:
    """``{'rip_controller.h': text, 'rip_controller.c': text}`` for ``spec``.

    Parameters
    ----------
    spec : FirmwareSpec
        The controller.
    f32 : bool
        Single-precision arithmetic (``rip_real`` is ``float``), for FPUs without double.
    provenance : list of str, optional
        Comment lines for the header (preset, design inputs).
    """
    provenance = provenance or [f"controller {spec.name}"]
    L = lambda v: _lit(v, f32)  # noqa: E731
    c_lines = [
        "/* rip_controller.c: see rip_controller.h (generated by rip-dash " + __version__ + ") */",
        "#include <math.h>",
        "#include <stdint.h>",
        '#include "rip_controller.h"',
        "",
        f"#define RIP_PI {L(math.pi)}",
        f"#define RIP_TURN {L(2.0 * math.pi)} /* one turn [rad] */",
        f"#define RIP_THETA_RAD_PER_COUNT {L(spec.theta_step)} /* 2 pi / RIP_THETA_COUNTS_PER_REV [rad] */",
        f"#define RIP_ALPHA_RAD_PER_COUNT {L(spec.alpha_step)} /* 2 pi / RIP_ALPHA_COUNTS_PER_REV [rad] */",
        "",
        "void rip_init(rip_controller_t *c)",
        "{",
        "    int i;",
        "    for (i = 0; i < RIP_NC; i++) c->x[i] = 0;",
        "    c->turns = 0;",
        "    c->mode = RIP_MODE_OFF;",
        "    c->started = 0;",
        "}",
        "",
        "int rip_mode(const rip_controller_t *c) { return c->mode; }",
        "",
        *_matrix_comment(spec),
        *_step_code(spec, f32),
        "",
        "float rip_step(rip_controller_t *c, int32_t theta_counts, int32_t alpha_counts)",
        "{",
        "    return (float)rip_step_real(c, theta_counts, alpha_counts);",
        "}",
        "",
        *_selftest_code(spec, f32),
        "",
    ]
    return {"rip_controller.h": _header(spec, f32, provenance), "rip_controller.c": "\n".join(c_lines)}
