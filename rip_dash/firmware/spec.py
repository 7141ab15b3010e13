"""The firmware generator's input, :class:`FirmwareSpec`: one discrete compensator and the rig's constants.

The contract (what the generated C runs, in this order, once per ``ts`` seconds)
------------------------------------------------------------------------------
Measured angles, from the two encoders' signed counts ``n_theta, n_alpha``::

    theta = n_theta * (2 pi / counts_theta)          [rad], not wrapped
    a     = n_alpha * (2 pi / counts_alpha)          [rad], count 0 = pendulum upright
    m     = floor((pi - a) / (2 pi))  if a not in (-pi, pi], else 0     (whole turns)
    alpha = a + 2 pi m                                in (-pi, pi] [rad] (rip_dash.sim.angles.wrap)
    y     = [theta, alpha]

The compensator, ``nc`` states ``x_c`` (units set by the design; all [rad], [rad/s] or [V])::

    x_c[k+1] = Ac x_c[k] + Bc y[k] + Ec u[k]          u[k]: the voltage commanded at k [V]
    u_lin[k] = Cc x_c[k] + Dc y[k]                    the balance law [V]
    x_hat[k] = Ce x_c[k] + De y[k]                    the state estimate
                                                      [theta, alpha, theta_dot, alpha_dot]

* ``Ec`` feeds the *commanded, saturated* voltage back (the voltage of every mode: swing-up,
  balance, 0 V when off), so an estimator's model input and a delay-augmented design's past
  voltages are the ones really sent to the motor. A compensator whose ``Ac`` already contains
  its own output (``u = Cc x_c + Dc y`` substituted) has ``Ec = 0``; to make it saturation-aware
  instead, unfold it: ``Ac - E Cc``, ``Bc - E Dc``, ``Ec = E``.
* **State estimate convention**: the swing-up's energy law reads ``x_hat[k] = Ce x_c[k] +
  De y[k]``, the estimate at sample ``k`` after the measurement ``y[k]`` (a "current"
  estimator). For an estimator whose first four states *are* the estimate, ``Ce = [I 0]``,
  ``De = 0``; for a filtered derivative whose states are the last measurement and the filtered
  rates, ``Ce, De`` express the rates updated with ``y[k]``; for a current Luenberger / Kalman
  estimator ``Ce = [I - L C, ...]``, ``De = L``. :mod:`rip_dash.firmware.adapter` writes the
  measured angles and the estimator's rates (``Ce[:2] = 0``, ``De[:2] = I``), what the
  simulation's swing-up reads.
* ``x0_gain`` (``G``, nc x 2): at the first sample after ``rip_init`` the state is set to
  ``x_c = G y[0]``, the state at rest at that measurement (for a derivative: the last
  measurement is the first one; for an observer: ``[theta, alpha, 0, 0]``), so the first
  estimates of the rates are 0, as the simulation's kernel starts them.
* ``wrap_gain`` (``W``, nc): when the whole-turn count ``m`` of alpha changes from one sample to
  the next, ``x_c += W * 2 pi (m[k] - m[k-1])`` before the step: the states that carry alpha
  (an estimate, a last measurement) follow the wrap, so a swing-up through +-pi gives no
  2 pi jump in any rate.
* ``reset`` (nc bools): states zeroed when balance is entered (the PID's memory: the kernel's
  laws "start afresh" at a catch); the estimator's states are never reset, so it runs in every
  mode and the catch is bumpless.
* ``catch_copy`` (empty, or nc ints): when balance is entered, after the reset, ``x_c[i] =
  x_c[j]`` for each ``j = catch_copy[i] >= 0`` (-1: kept): an observer or Kalman filter whose
  swing-up read a filtered derivative restarts from the filter's state (the simulation's
  ``SWING_ON_FILTER``).

The modes (``RIP_MODE_*`` in C; :class:`rip_dash.controllers.Mode` numbers, plus FAULT)::

    first sample: BALANCE if |alpha| < catch_exit (catch_enter with swing-up), else SWING with
                  swing-up, else OFF (rip_dash.sim.kernel.initial_mode)
    every sample: |theta| > theta_limit -> FAULT (0 V, latched until rip_init; nothing else runs)
                  BALANCE and |alpha| > catch_exit -> SWING (with swing-up) or OFF
                  not BALANCE and |alpha| < catch_enter -> BALANCE (reset states zeroed)
    voltage:      BALANCE u_lin, SWING the energy law on x_hat (rip_dash.sim.kernel.swing_law,
                  cos of x_hat's alpha), OFF 0; saturated at +-Vmax.

Sign convention: :data:`rip_dash.export.payload.SIGNS` (positive V accelerates the arm
towards +theta; alpha = 0 upright).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rip_dash.errors import RipDashError

__all__ = ["FirmwareError", "FirmwareSpec", "SwingUp"]


class FirmwareError(RipDashError):
    """A firmware export request is invalid (one-line message)."""


def _matrix(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise FirmwareError(f"{name} must have shape {shape}, not {a.shape}")
    if not np.all(np.isfinite(a)):
        raise FirmwareError(f"{name} must be finite")
    a.setflags(write=False)
    return a


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise FirmwareError(f"{name} must be a finite number > 0, not {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class SwingUp:
    """The energy swing-up's constants (:func:`rip_dash.sim.kernel.swing_law`), SI units.

    ``c`` [kg m^2], ``b`` [kg m^2], ``mr2`` = m r^2 [kg m^2], ``d`` [J] are the pendulum
    energy's coefficients; ``mu`` [rad/(s^2 J)] the energy gain, ``Er`` [J] its target,
    ``amax`` [rad/s^2] the acceleration limit, ``kc`` [1/s^2] and ``kd`` [1/s] the arm
    centring, ``a_m`` [rad/(s^2 V)] and ``b_m`` [1/s] the servo model ``th'' = a_m V - b_m th'``.
    """

    c: float
    b: float
    mr2: float
    d: float
    mu: float
    Er: float
    amax: float
    kc: float
    kd: float
    a_m: float
    b_m: float

    def __post_init__(self) -> None:
        for name in ("c", "b", "mr2", "d", "mu", "Er", "amax", "kc", "kd", "a_m", "b_m"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise FirmwareError(f"swing-up constant {name} must be finite")
            object.__setattr__(self, name, v)
        if self.a_m <= 0:
            raise FirmwareError("swing-up a_m must be > 0 (the motor's authority)")


@dataclass(frozen=True, slots=True)
class FirmwareSpec:
    """Everything the generated firmware runs (module docstring: the contract).

    Parameters
    ----------
    name : str
        Controller id written into the files (``'lqr'``), a C identifier's characters.
    ts : float
        Sample period [s]: ``rip_step`` is called once per ``ts``.
    Ac, Bc, Cc, Dc, Ec : array_like
        The compensator: (nc, nc), (nc, 2), (1, nc) [V/state], (1, 2) [V/rad], (nc,) [state/V].
    Ce, De : array_like
        The state estimate ``x_hat = Ce x_c + De y``: (4, nc), (4, 2).
    x0_gain : array_like
        ``G`` (nc, 2): ``x_c = G y`` at the first sample.
    wrap_gain : array_like
        ``W`` (nc,): added times the change of alpha's wrap [rad].
    reset : sequence of bool
        (nc,): states zeroed on entering balance.
    counts_theta, counts_alpha : int
        Encoder counts per revolution (>= 2) of the arm and the pendulum.
    vmax : float
        Saturation [V], > 0.
    theta_limit : float
        Arm-angle limit [rad], > 0: beyond it FAULT.
    catch_enter, catch_exit : float
        Catch window [rad], ``0 < enter <= exit``.
    swingup : SwingUp or None
        The energy swing-up, or None: balance only (the mode is OFF outside the window).
    catch_copy : sequence of int
        Empty, or (nc,): the state each one takes at a catch (-1: kept; module docstring).
    state_names : sequence of str
        Documented name and unit of each compensator state (empty: ``x0 ...``).
    notes : sequence of str
        Comment lines for the generated files (the design, what differs from the simulation).
    """

    name: str
    ts: float
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    Ec: np.ndarray
    Ce: np.ndarray
    De: np.ndarray
    x0_gain: np.ndarray
    wrap_gain: np.ndarray
    reset: tuple[bool, ...]
    counts_theta: int
    counts_alpha: int
    vmax: float
    theta_limit: float
    catch_enter: float
    catch_exit: float
    swingup: SwingUp | None = None
    catch_copy: tuple[int, ...] = field(default=())
    state_names: tuple[str, ...] = field(default=())
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier() and self.name.isascii()):
            raise FirmwareError(f"controller name {self.name!r} must be a C identifier")
        Ac = np.asarray(self.Ac, dtype=float)
        if Ac.ndim != 2 or Ac.shape[0] != Ac.shape[1] or Ac.shape[0] < 1:
            raise FirmwareError(f"Ac must be square with at least one state, not {Ac.shape}")
        nc = Ac.shape[0]
        shapes = {
            "Ac": (nc, nc), "Bc": (nc, 2), "Cc": (1, nc), "Dc": (1, 2), "Ec": (nc,),
            "Ce": (4, nc), "De": (4, 2), "x0_gain": (nc, 2), "wrap_gain": (nc,),
        }  # fmt: skip
        for name, shape in shapes.items():
            object.__setattr__(self, name, _matrix(name, getattr(self, name), shape))
        reset = tuple(bool(r) for r in self.reset)
        if len(reset) != nc:
            raise FirmwareError(f"reset must have {nc} entries, not {len(reset)}")
        object.__setattr__(self, "reset", reset)
        copy = tuple(int(j) for j in self.catch_copy)
        if copy and (len(copy) != nc or any(not -1 <= j < nc for j in copy)):
            raise FirmwareError(f"catch_copy must be empty or {nc} state indices (-1: kept)")
        object.__setattr__(self, "catch_copy", copy)
        object.__setattr__(self, "ts", _positive("ts", self.ts))
        for name in ("counts_theta", "counts_alpha"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or int(v) < 2 or int(v) > 2**30:
                raise FirmwareError(
                    f"{name} must be a whole number of counts per rev in [2, 2^30], not {v!r}"
                )
            object.__setattr__(self, name, int(v))
        for name in ("vmax", "theta_limit", "catch_enter", "catch_exit"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.catch_enter > self.catch_exit:
            raise FirmwareError("catch_enter must not exceed catch_exit")
        if self.swingup is not None and not isinstance(self.swingup, SwingUp):
            raise FirmwareError("swingup must be a SwingUp or None")
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        names = tuple(str(n) for n in self.state_names)
        if names and len(names) != nc:
            raise FirmwareError(f"state_names must have {nc} entries, not {len(names)}")
        object.__setattr__(self, "state_names", names)

    @property
    def nc(self) -> int:
        """Number of compensator states."""
        return int(self.Ac.shape[0])

    @property
    def theta_step(self) -> float:
        """Arm angle of one count [rad]."""
        return 2.0 * math.pi / self.counts_theta

    @property
    def alpha_step(self) -> float:
        """Pendulum angle of one count [rad]."""
        return 2.0 * math.pi / self.counts_alpha
