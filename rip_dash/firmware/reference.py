"""The generated C controller, step for step, in plain Python floats: :class:`Reference`.

Every sum is taken in the order the C takes it (``acc = 0; acc += a[j] * x[j]`` over the
states, then the two measurements, then the commanded voltage), so the C's double-precision
build gives the same bits on an IEEE machine without fused multiply-adds (``-std=c99`` turns
gcc's contraction off). The contract is :mod:`rip_dash.firmware.spec`'s docstring.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rip_dash.firmware.spec import FirmwareSpec

__all__ = ["MODE_BALANCE", "MODE_FAULT", "MODE_OFF", "MODE_SWING", "Reference", "run_reference"]

#: The modes, as ``RIP_MODE_*`` (OFF, SWING, BALANCE are rip_dash.controllers.Mode's numbers).
MODE_OFF, MODE_SWING, MODE_BALANCE, MODE_FAULT = 0, 1, 2, 3
_TURN = 2.0 * math.pi


def _dot(row: Sequence[float], x: Sequence[float], acc: float = 0.0) -> float:
    for a, v in zip(row, x, strict=True):
        acc += a * v
    return acc


class Reference:
    """The firmware controller of ``spec``; :meth:`step` is ``rip_step``, :meth:`init` ``rip_init``."""

    def __init__(self, spec: FirmwareSpec) -> None:
        self.spec = spec
        s = spec
        self._A, self._B, self._E = s.Ac.tolist(), s.Bc.tolist(), s.Ec.tolist()
        self._C, self._D = s.Cc[0].tolist(), s.Dc[0].tolist()
        self._Ce, self._De = s.Ce.tolist(), s.De.tolist()
        self._G, self._W = s.x0_gain.tolist(), s.wrap_gain.tolist()
        self.init()

    def init(self) -> None:
        """``rip_init``: mode OFF, not started, states zero."""
        self.x = [0.0] * self.spec.nc
        self.mode = MODE_OFF
        self.started = False
        self.turns = 0

    def measure(self, theta_counts: int, alpha_counts: int) -> tuple[float, float, int]:
        """``theta`` [rad], ``alpha`` wrapped [rad] and alpha's whole turns ``m``."""
        theta = float(theta_counts) * self.spec.theta_step
        a = float(alpha_counts) * self.spec.alpha_step
        if -math.pi < a <= math.pi:
            return theta, a, 0
        fl = math.floor((math.pi - a) / _TURN)
        return theta, a + _TURN * fl, int(fl)

    def _modes(self, alpha: float) -> None:
        s = self.spec
        swing = s.swingup is not None
        if not self.started:  # rip_dash.sim.kernel.initial_mode
            inside = abs(alpha) < s.catch_exit if not swing else abs(alpha) < s.catch_enter
            self.mode = MODE_BALANCE if inside else (MODE_SWING if swing else MODE_OFF)
        if self.mode == MODE_BALANCE:
            if abs(alpha) > s.catch_exit:
                self.mode = MODE_SWING if swing else MODE_OFF
        elif abs(alpha) < s.catch_enter:
            self.mode = MODE_BALANCE
            for i, r in enumerate(s.reset):
                if r:
                    self.x[i] = 0.0
            for i, j in enumerate(s.catch_copy):
                if j >= 0:
                    self.x[i] = self.x[j]

    def _swing(self, y: Sequence[float]) -> float:
        su = self.spec.swingup
        if su is None:
            return 0.0
        xh = [_dot(self._De[i], y, _dot(self._Ce[i], self.x)) for i in range(4)]
        thm, alh, vth, val = xh
        cal = math.cos(alh)
        E = 0.5 * su.c * val * val - su.b * cal * vth * val + 0.5 * su.mr2 * vth * vth + su.d * (cal - 1.0)
        sg = 1.0 if val * cal >= 0.0 else -1.0
        acc = su.mu * (su.Er - E) * sg
        acc = min(max(acc, -su.amax), su.amax) - su.kc * thm - su.kd * vth
        return (acc + su.b_m * vth) / su.a_m

    def step(self, theta_counts: int, alpha_counts: int) -> float:
        """One sample: the voltage to apply now [V] (``rip_step``)."""
        s = self.spec
        if self.mode == MODE_FAULT:
            return 0.0
        theta, alpha, m = self.measure(theta_counts, alpha_counts)
        if abs(theta) > s.theta_limit:
            self.mode = MODE_FAULT
            return 0.0
        y = (theta, alpha)
        if not self.started:
            self.x = [_dot(g, y) for g in self._G]
            self.turns = m
        elif m != self.turns:
            shift = _TURN * float(m - self.turns)
            self.x = [xi + wi * shift for xi, wi in zip(self.x, self._W, strict=True)]
            self.turns = m
        self._modes(alpha)
        self.started = True
        if self.mode == MODE_BALANCE:
            u = _dot(self._D, y, _dot(self._C, self.x))
        elif self.mode == MODE_SWING:
            u = self._swing(y)
        else:
            u = 0.0
        if not math.isfinite(u):
            self.mode = MODE_FAULT
            return 0.0
        u = min(max(u, -s.vmax), s.vmax)
        self.x = [_dot(self._B[i], y, _dot(self._A[i], self.x)) + self._E[i] * u for i in range(s.nc)]
        return u


def run_reference(spec: FirmwareSpec, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The voltages [V] and modes of ``rip_step`` on ``counts`` (n, 2) from ``rip_init``."""
    ref = Reference(spec)
    counts = np.asarray(counts, dtype=np.int64)
    u = np.empty(len(counts))
    modes = np.empty(len(counts), dtype=np.int64)
    for k, (ct, ca) in enumerate(counts):
        u[k] = ref.step(int(ct), int(ca))
        modes[k] = ref.mode
    return u, modes
