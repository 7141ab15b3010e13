"""The controller's discrete compensator in the MATLAB / Octave and Python exports (``--format m|py``).

The compensator is the one the firmware runs (:func:`rip_dash.firmware.adapter.firmware_compensator`,
the design core's :class:`~rip_dash.design.compensator.Compensator`), in its own convention::

    x_c[k+1] = Ac x_c[k] + Bc y[k] + Ec (v[k] - u[k])     y = [theta, alpha] [rad], alpha wrapped
    u[k]     = Cc x_c[k] + Dc y[k]                          to (-pi, pi]; v the voltage applied [V]
    x_hat[k] = Cx x_c[k] + Dx y[k]                          the state estimate (state feedback)

plus ``alpha_shift`` (added ``turns`` times when alpha's wrap jumps by ``2 pi turns``) and
``x0_gain`` (``x_c[0] = x0_gain y[0]``: the estimator at rest at the first measurement).
:func:`compensator_payload` is its JSON-ready form; :func:`m_lines` and :func:`py_text` write it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.export.payload import num

if TYPE_CHECKING:
    from rip_dash.design import Compensator

__all__ = ["compensator_payload", "m_lines", "py_text"]


def _matrix(a: np.ndarray | None) -> list[list[float]] | None:
    return None if a is None else [[float(v) for v in row] for row in np.atleast_2d(a)]


def compensator_payload(comp: Compensator) -> dict[str, Any]:
    """The compensator's matrices, names and estimator as plain floats and lists.

    Keys: ``controller, estimator, ts, discrete, delay, states, Ac, Bc, Cc, Dc, Ec`` (a
    column), ``Cx, Dx`` (None for the PID), ``alpha_shift`` and ``x0_gain`` (columns / (n, 2)),
    ``K`` (state feedback), and the estimator's ``L, M, poles_z, Q, R`` (None where it has none).
    """
    eye = np.eye(2)
    est = comp.design if comp.estimator is not None else None
    return {
        "controller": comp.controller,
        "estimator": comp.estimator,
        "ts": float(comp.ts),
        "discrete": bool(comp.discrete),
        "delay": int(comp.delay),
        "states": list(comp.states),
        "Ac": _matrix(comp.Ac),
        "Bc": _matrix(comp.Bc),
        "Cc": _matrix(comp.Cc),
        "Dc": _matrix(comp.Dc),
        "Ec": _matrix(np.asarray(comp.Ec)[:, None]),
        "Cx": _matrix(comp.Cx),
        "Dx": _matrix(comp.Dx),
        "alpha_shift": _matrix(np.asarray(comp.alpha_shift)[:, None]),
        "x0_gain": _matrix(np.column_stack([comp.initial_state(eye[j]) for j in range(2)])),
        "K": None if comp.K is None else [float(v) for v in comp.K],
        "L": _matrix(getattr(est, "L", None)),
        "M": _matrix(getattr(est, "M", None)),
        "poles_z": None if est is None else [[float(p.real), float(p.imag)] for p in est.poles],
        "Q": None if est is None or est.Q is None else float(est.Q),
        "R": _matrix(getattr(est, "R", None)),
    }


def _m(rows: list[list[float]] | None) -> str:
    if rows is None:
        return "[]"
    return "[" + "; ".join(", ".join(num(x) for x in row) for row in rows) + "]"


def _m_cell(names: list[str]) -> str:
    return "{" + ", ".join("'" + n.replace("'", "''") + "'" for n in names) + "}"


def m_lines(cp: dict[str, Any]) -> list[str]:
    """The MATLAB / Octave lines: the struct ``comp`` and, when ``ss`` exists, ``sys_comp``, ``sys_est``."""
    est = cp["estimator"] or "none (the PID's own memory)"
    out = [
        "",
        f"% --- the compensator the firmware runs: {cp['controller']} on estimator {est}, at comp.ts",
        "% x_c[k+1] = Ac x_c[k] + Bc y[k] + Ec (v[k] - u[k]),  u[k] = Cc x_c[k] + Dc y[k] [V],",
        "% y = [theta; alpha] [rad] (alpha wrapped to (-pi, pi]), v the voltage applied (saturated);",
        "% x_hat = Cx x_c + Dx y = [theta; alpha; theta_dot; alpha_dot]; on a wrap of alpha by 2 pi turns,",
        "% x_c = x_c + turns * alpha_shift; at the first sample x_c = x0_gain * y.",
        f"comp.controller = '{cp['controller']}';",
        f"comp.estimator = '{cp['estimator'] or ''}';",
        f"comp.ts = {num(cp['ts'])};  % sample time [s]",
        f"comp.delay = {cp['delay']};  % delay states [samples]",
        f"comp.states = {_m_cell(cp['states'])};",
    ]
    for key in ("Ac", "Bc", "Cc", "Dc", "Ec", "Cx", "Dx", "alpha_shift", "x0_gain", "L", "M", "R"):
        out.append(f"comp.{key} = {_m(cp[key])};")
    out.append(f"comp.K = {_m(None if cp['K'] is None else [cp['K']])};  % u = -K [x_hat; past V]")
    poles = cp["poles_z"]
    pz = "[]" if poles is None else "[" + "; ".join(f"complex({num(a)}, {num(b)})" for a, b in poles) + "]"
    out.append(f"comp.poles_z = {pz};  % the estimator's poles in z")
    out.append(f"comp.Q = {num(cp['Q']) if cp['Q'] is not None else '[]'};  % process noise [V^2]")
    out += [
        "if exist('OCTAVE_VERSION', 'builtin')",
        "  try",
        "    pkg load control",
        "  catch",
        "  end",
        "end",
        "if exist('ss')  % the Control System Toolbox, or Octave's control package",
        "  sys_comp = ss(comp.Ac, comp.Bc, comp.Cc, comp.Dc, comp.ts, 'StateName', comp.states, ...",
        "                'InputName', {'theta'; 'alpha'}, 'OutputName', {'V'});",
        "  if ~isempty(comp.Cx)  % the estimator, saturation-aware: inputs [theta; alpha; v]",
        "    sys_est = ss(comp.Ac - comp.Ec * comp.Cc, [comp.Bc - comp.Ec * comp.Dc, comp.Ec], comp.Cx, ...",
        "                 [comp.Dx, zeros(4, 1)], comp.ts, 'StateName', comp.states, ...",
        "                 'InputName', {'theta'; 'alpha'; 'v'}, ...",
        "                 'OutputName', {'theta_hat'; 'alpha_hat'; 'theta_dot_hat'; 'alpha_dot_hat'});",
        "  end",
        "end",
    ]
    return out


_PY_STEP = '''
class CompensatorStep:
    """The compensator above, one sample at a time, in plain Python (no numpy).

    ``start(theta, alpha)`` at the first sample, then ``u = step(theta, alpha, applied)`` once every
    ``compensator["ts"]`` seconds: ``alpha`` wrapped to (-pi, pi] [rad], ``applied`` the voltage
    really sent at this sample when it is not ``u`` (saturated) [V]; ``wrap(turns)`` when alpha's
    wrap jumped by ``2 pi turns``. ``estimate(theta, alpha)``: the state estimate (state feedback).
    """

    def __init__(self, comp=None):
        c = compensator if comp is None else comp
        self.Ac, self.Bc, self.Cc, self.Dc = c["Ac"], c["Bc"], c["Cc"][0], c["Dc"][0]
        self.Ec = [r[0] for r in c["Ec"]]
        self.shift = [r[0] for r in c["alpha_shift"]]
        self.G, self.Cx, self.Dx = c["x0_gain"], c["Cx"], c["Dx"]
        self.x = [0.0] * len(self.Ac)

    def start(self, theta, alpha):
        self.x = [g[0] * theta + g[1] * alpha for g in self.G]

    def wrap(self, turns):
        self.x = [x + turns * s for x, s in zip(self.x, self.shift)]

    def output(self, theta, alpha):
        return sum(c * x for c, x in zip(self.Cc, self.x)) + self.Dc[0] * theta + self.Dc[1] * alpha

    def estimate(self, theta, alpha):
        return [sum(c * x for c, x in zip(row, self.x)) + d[0] * theta + d[1] * alpha
                for row, d in zip(self.Cx, self.Dx)]

    def step(self, theta, alpha, applied=None):
        u = self.output(theta, alpha)
        dv = 0.0 if applied is None else applied - u
        self.x = [sum(a * x for a, x in zip(row, self.x)) + b[0] * theta + b[1] * alpha + e * dv
                  for row, b, e in zip(self.Ac, self.Bc, self.Ec)]
        return u
'''

_PY_SS = """
if HAVE_CONTROL:  # the compensator y = [theta, alpha] -> u as a discrete StateSpace at its ts
    sys_comp = control.ss(
        compensator["Ac"], compensator["Bc"], compensator["Cc"], compensator["Dc"], dt=compensator["ts"],
        states=compensator["states"], inputs=["theta", "alpha"], outputs=["V"], name="compensator",
    )
"""


def py_text(cp: dict[str, Any]) -> str:
    """The Python text: the dict ``compensator``, the class ``CompensatorStep`` and ``sys_comp``."""
    lines = [
        "",
        "# --- the compensator the firmware runs (rip_dash.design.compensator), from y = [theta, alpha]",
        "# [rad] (alpha wrapped to (-pi, pi]) to u [V]: x_c[k+1] = Ac x_c + Bc y + Ec (v - u),",
        "# u = Cc x_c + Dc y, x_hat = Cx x_c + Dx y; v the voltage applied (saturated).",
        "compensator = {",
        *[f"    {key!r}: {value!r}," for key, value in cp.items()],
        "}",
    ]
    return "\n".join(lines) + "\n" + _PY_STEP + _PY_SS
