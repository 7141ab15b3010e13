"""The design inputs: :class:`DesignSpec`, validated once at construction, and its defaults.

* :class:`DesignSpec` -- every input of every design (ITAE frequency or poles, LQR weights,
  PID cascade, swing-up, the discrete loop's sample period and delay), each checked to be
  finite and within bounds far enough from overflow that every design stays finite;
* :func:`default_design` -- the paper's inputs with the energy swing-up's defaults scaled
  to a plant (docs/model.md §8.4);
* :class:`DesignError` -- a design request is impossible or its inputs are invalid;
* :func:`finite_number` -- the finiteness check of every numeric input (:func:`itae_poles` uses it too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams

#: Most samples of delay a discrete design is augmented for (the gain then has 4 + 4 entries).
MAX_DELAY_SAMPLES = 4
# Bounds of the design inputs: generous for any rig, and far enough from overflow that
# every design's arithmetic stays finite (a pole at 1e308 rad/s overflows np.poly).
MAX_POLE = 1e6  # |omega0|, |pole| [rad/s]
WEIGHT_RANGE = (1e-12, 1e12)  # R, and the largest q [-]
MAX_PID_GAIN = 1e6  # |Ki|, |Ko| [V/rad]
MAX_PID_ZERO = 1e3  # |za|, |zb|, |zc|


class DesignError(RipDashError):
    """A design request is impossible or its inputs are invalid."""


def finite_number(name: str, value: Any) -> float:
    """``value`` as a finite float, else a :class:`DesignError` naming ``name``.

    Parameters
    ----------
    name : str
        The input's name, for the message.
    value : Any
        A number (a bool is refused: ``True`` is no frequency).

    Returns
    -------
    float

    Raises
    ------
    DesignError
        If ``value`` is not a number or is not finite.
    """
    if isinstance(value, bool):
        raise DesignError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DesignError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise DesignError(f"{name} must be finite, got {value!r}")
    return v


def _vector(name: str, value: Any, n: int) -> tuple[float, ...]:
    try:
        items = list(value)
    except TypeError:
        raise DesignError(f"{name} must have {n} numbers, got {value!r}") from None
    if len(items) != n:
        raise DesignError(f"{name} must have {n} numbers, got {len(items)}")
    return tuple(finite_number(f"{name}[{i}]", v) for i, v in enumerate(items))


@dataclass(frozen=True, slots=True)
class DesignSpec:
    """Every design input, validated at construction. Defaults are the paper's.

    Parameters
    ----------
    omega0 : float
        ITAE natural frequency [rad/s], > 0.
    poles : tuple of complex, optional
        Explicit FSF poles [1/s]; when given they replace the ITAE poles.
    q : 4 floats
        LQR state weights ``diag(q11, q22, q33, q44)``, each >= 0.
    R : float
        LQR input weight [1/V^2], > 0.
    pid_inner : (Ki, za, zb)
        ``C1`` gain [V/rad] and zeros.
    pid_outer : (Ko, zc)
        ``C2`` gain [V/rad] and zero.
    ts : float
        PID sample time [s], > 0.
    zeta, tp : float
        Swing-up inner position loop damping ratio (0 < zeta < 1) and peak time [s].
    energy_gain : float
        Energy swing-up gain ``mu`` [rad/(s^2 J)], >= 0.
    energy_target : float
        Pendulum energy aimed at, ``E_r`` [J] (0 is upright at rest).
    accel_max : float
        Limit of the commanded arm acceleration during swing-up [rad/s^2], > 0.
    centring : float
        Arm-centring stiffness ``kc`` during swing-up [1/s^2], >= 0.
    centring_damping : float
        Arm-velocity damping ``kd`` during swing-up [1/s], >= 0.
    catch_enter_deg, catch_exit_deg : float
        Catch controller window [deg]: balance starts when |alpha| < enter and
        is kept while |alpha| < exit; 0 < enter <= exit < 90.
    ts_fb : float
        Sample period of the FSF/LQR loop [s], in [1e-5, 1]: the discrete designs are
        made on the ZOH model at ``ts_fb`` and the simulation runs the FSF/LQR law every
        ``ts_fb`` (a whole multiple of the simulation's ``dt``). The default, 1 ms, is the
        1 kHz sample-and-hold the continuous gains were always simulated with.
    delay_samples : int
        Samples (of ``ts_fb``) of delay between measuring and applying that the discrete
        designs are augmented for, 0 to :data:`MAX_DELAY_SAMPLES`; their gains then have
        ``4 + delay_samples`` entries (see :func:`c2d_delay`).

    Bounds: ``omega0`` and every ``|pole|`` at most 1e6 rad/s, ``R`` and the ``q`` in
    [1e-12, 1e12] (``q`` may be 0), ``|Ki|, |Ko|`` at most 1e6 V/rad and the PID zeros at
    most 1e3 in magnitude: beyond them the designs' arithmetic overflows.
    """

    omega0: float = 10.0
    poles: tuple[complex, ...] | None = None
    q: tuple[float, float, float, float] = (6.0, 1.0, 1.0, 0.0)
    R: float = 1.0
    pid_inner: tuple[float, float, float] = (80.0, 0.8, 0.9)
    pid_outer: tuple[float, float] = (-15.0, 0.94)
    ts: float = 0.01
    zeta: float = 0.8
    tp: float = 0.115
    energy_gain: float = 100.0
    energy_target: float = 0.2
    accel_max: float = 60.0
    centring: float = 4.0
    centring_damping: float = 4.0
    catch_enter_deg: float = 5.0
    catch_exit_deg: float = 25.0
    ts_fb: float = 0.001
    delay_samples: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "omega0", finite_number("omega0", self.omega0))
        if self.omega0 <= 0:
            raise DesignError(f"omega0 must be > 0 rad/s, got {self.omega0:g}")
        if self.poles is not None:
            poles = tuple(complex(p) for p in self.poles)
            if not all(math.isfinite(p.real) and math.isfinite(p.imag) for p in poles):
                raise DesignError("poles must be finite")
            s(self, "poles", poles)
        s(self, "q", _vector("q", self.q, 4))
        if min(self.q) < 0:
            raise DesignError(f"Q weights must be >= 0, got {list(self.q)}")
        s(self, "R", finite_number("R", self.R))
        if self.R <= 0:
            raise DesignError(f"R must be > 0, got {self.R:g}")
        s(self, "pid_inner", _vector("pid_inner (Ki, za, zb)", self.pid_inner, 3))
        s(self, "pid_outer", _vector("pid_outer (Ko, zc)", self.pid_outer, 2))
        for name in (
            "ts",
            "zeta",
            "tp",
            "energy_gain",
            "energy_target",
            "accel_max",
            "centring",
            "centring_damping",
        ):
            s(self, name, finite_number(name, getattr(self, name)))
        s(self, "catch_enter_deg", finite_number("catch_enter_deg", self.catch_enter_deg))
        s(self, "catch_exit_deg", finite_number("catch_exit_deg", self.catch_exit_deg))
        if not 0 < self.ts <= 1.0:
            raise DesignError(f"ts must be in (0, 1] s, got {self.ts:g}")
        if not 0 < self.zeta < 1:
            raise DesignError(f"zeta must be in (0, 1), got {self.zeta:g}")
        if self.tp <= 0:
            raise DesignError(f"tp must be > 0 s, got {self.tp:g}")
        if min(self.energy_gain, self.centring, self.centring_damping) < 0 or self.accel_max <= 0:
            raise DesignError("energy_gain, centring and centring_damping must be >= 0 and accel_max > 0")
        if not 0 < self.catch_enter_deg <= self.catch_exit_deg < 90:
            raise DesignError(
                "catch angles must satisfy 0 < enter <= exit < 90 deg, got "
                f"enter={self.catch_enter_deg:g}, exit={self.catch_exit_deg:g}"
            )
        self._check_discrete_and_bounds()

    def _check_discrete_and_bounds(self) -> None:
        """The sample period and delay of the discrete designs, and the numeric bounds."""
        object.__setattr__(self, "ts_fb", finite_number("ts_fb", self.ts_fb))
        if not 1e-5 <= self.ts_fb <= 1.0:
            raise DesignError(f"ts_fb must be in [1e-5, 1] s, got {self.ts_fb:g}")
        n = self.delay_samples
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= MAX_DELAY_SAMPLES:
            raise DesignError(f"delay_samples must be a whole number in [0, {MAX_DELAY_SAMPLES}], got {n!r}")
        if self.omega0 > MAX_POLE:
            raise DesignError(f"omega0 must be at most {MAX_POLE:g} rad/s, got {self.omega0:g}")
        if self.poles is not None and max((abs(p) for p in self.poles), default=0.0) > MAX_POLE:
            raise DesignError(f"poles must be at most {MAX_POLE:g} rad/s in magnitude")
        lo, hi = WEIGHT_RANGE
        if not lo <= self.R <= hi:
            raise DesignError(f"R must be in [{lo:g}, {hi:g}], got {self.R:g}")
        if max(self.q) > hi or any(0 < q < lo for q in self.q):
            raise DesignError(f"Q weights must be 0 or in [{lo:g}, {hi:g}], got {list(self.q)}")
        (Ki, za, zb), (Ko, zc) = self.pid_inner, self.pid_outer
        if max(abs(Ki), abs(Ko)) > MAX_PID_GAIN:
            raise DesignError(f"PID gains Ki, Ko must be at most {MAX_PID_GAIN:g} V/rad in magnitude")
        if max(abs(za), abs(zb), abs(zc)) > MAX_PID_ZERO:
            raise DesignError(f"PID zeros za, zb, zc must be at most {MAX_PID_ZERO:g} in magnitude")

    def replace(self, **changes: Any) -> DesignSpec:
        """Copy with some fields changed (validated)."""
        try:
            return replace(self, **changes)
        except TypeError as exc:
            raise DesignError(str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (poles as ``[re, im]`` pairs)."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if name == "poles":
                v = None if v is None else [[p.real, p.imag] for p in v]
            elif isinstance(v, tuple):
                v = list(v)
            out[name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DesignSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`DesignError`."""
        data = dict(data)
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise DesignError(f"unknown design input {unknown[0]!r}")
        if data.get("poles") is not None:
            try:
                data["poles"] = tuple(
                    complex(*p) if isinstance(p, list | tuple) else complex(p) for p in data["poles"]
                )
            except (TypeError, ValueError):
                raise DesignError("poles must be numbers or [re, im] pairs") from None
        for k in ("q", "pid_inner", "pid_outer"):
            if k in data and isinstance(data[k], list):
                data[k] = tuple(data[k])
        return cls(**data)


def _round2(x: float) -> float:
    """``x`` rounded to two significant digits (a default is a round number)."""
    return float(f"{x:.2g}")


def default_design(params: PlantParams) -> DesignSpec:
    """The design inputs for a plant: the paper's, with the swing-up scaled to the plant.

    Every swing-up default is the paper's value on the ``paper`` preset, written as a
    multiple of the plant's own scale, with more pumping for a damped pendulum
    (docs/model.md §8.4). With ``w0 = sqrt(d/c)`` the hanging pendulum's natural
    frequency, ``2 d`` the energy from hanging to upright and
    ``zeta = Bp / (2 sqrt(c d))`` the pendulum's damping ratio:

    * ``accel_max = (d/b) (1.316 + 15 zeta)``: ``d/b = g/r``, so the arm tip accelerates
      at 1.3 g on an undamped pendulum;
    * ``energy_gain = accel_max / (2 d) (0.684 + 30 zeta)``;
    * ``energy_target = 2 d (0.2 + 0.287 / (1 + 100 zeta))``;
    * ``centring = 0.0912 w0^2``, ``centring_damping = 0.604 w0``;

    each rounded to two significant digits, which makes them exactly the paper's
    ``60, 100, 0.2, 4, 4`` on ``paper`` (so ``default_design(paper) == DesignSpec()``).
    The stabilisers' inputs (``omega0``, ``q``, ``R``, the PID) keep the paper's values.
    """
    b, c, d = params.b, params.c, params.d
    zeta = params.Bp / (2.0 * math.sqrt(c * d))
    w0 = math.sqrt(d / c)
    accel_max = _round2(d / b * (1.316 + 15.0 * zeta))
    return DesignSpec(
        accel_max=accel_max,
        energy_gain=_round2(accel_max / (2.0 * d) * (0.684 + 30.0 * zeta)),
        energy_target=_round2(2.0 * d * (0.2 + 0.287 / (1.0 + 100.0 * zeta))),
        centring=_round2(0.0912 * w0**2),
        centring_damping=_round2(0.604 * w0),
    )
