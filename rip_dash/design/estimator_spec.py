"""The estimator's inputs, without numpy: :class:`EstimatorSpec`, the names and the errors.

The designs live in :mod:`rip_dash.design.estimators`; this module holds only what the
command line needs to build its parser and check an option (``rip-dash --help`` and a bad
argument import neither numpy nor scipy, ``tests/test_cli.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from rip_dash.design.spec import DesignError, finite_number

__all__ = [
    "ESTIMATORS",
    "CompensatorError",
    "EstimatorError",
    "EstimatorSpec",
]

#: The estimators by name, in display order (see :mod:`rip_dash.design.estimators`).
ESTIMATORS: tuple[str, ...] = ("true", "derivative", "observer", "kalman")
#: Largest observer speed-up (poles ``z ** speed``; beyond it every pole is deadbeat in doubles).
MAX_OBSERVER_SPEED = 1e3
#: Largest process-noise variance [V^2].
MAX_PROCESS_NOISE = 1e12


class EstimatorError(DesignError):
    """An estimator cannot be designed for this plant, sample period or noise."""


class CompensatorError(DesignError):
    """A controller cannot be written as a discrete compensator from the measured angles."""


@dataclass(frozen=True, slots=True)
class EstimatorSpec:
    """Which estimator gives the state-feedback law its state, and its inputs.

    Parameters
    ----------
    name : {'true', 'derivative', 'observer', 'kalman'}
        ``'true'``: the exact state (simulation only); ``'derivative'``: the angles and
        their filtered derivatives; ``'observer'``: a discrete Luenberger observer;
        ``'kalman'``: the steady-state discrete Kalman filter.
    filter_hz : float
        Cutoff of the filtered derivative [Hz], > 0 (default 10 Hz: Quanser's, the
        kernel's ``VELOCITY_FILTER_WC``). Read by ``'derivative'`` only.
    observer_speed : float
        How many times faster than the closed-loop poles the observer's are, > 0:
        ``z_obs = exp(speed s_cl ts)``. Read by ``'observer'`` only. Default 2: on the
        linear ZOH plant with quantised angles under the LQR (qube-servo-2 at 5 ms with a
        sample of delay, and paper at 1 ms, 20 s each), speed 2 gave the alpha jitter of
        speed 4 or less with 4 to 9 times less voltage RMS (0.059 against 0.263 V on
        qube-servo-2): a faster observer passes more of the quantisation to the motor.
    process_noise : float
        Variance of the input disturbance the Kalman filter assumes, per sample [V^2],
        > 0 (it must reach the arm's integrator mode). Read by ``'kalman'`` only. Default
        0.01 V^2 (0.1 V RMS); on the runs above it gave 0.053 V RMS against the filtered
        derivative's 0.242 V, at 0.070 against 0.061 deg of alpha jitter.

    Raises
    ------
    EstimatorError
        An unknown name, or a parameter not finite or out of range.
    """

    name: str = "kalman"
    filter_hz: float = 10.0
    observer_speed: float = 2.0
    process_noise: float = 0.01

    def __post_init__(self) -> None:
        if self.name not in ESTIMATORS:
            raise EstimatorError(f"unknown estimator {self.name!r}; choose one of: {', '.join(ESTIMATORS)}")
        for field in ("filter_hz", "observer_speed", "process_noise"):
            try:
                value = finite_number(field, getattr(self, field))
            except DesignError as exc:
                raise EstimatorError(str(exc)) from None
            object.__setattr__(self, field, value)
        if self.filter_hz <= 0:
            raise EstimatorError(f"filter_hz must be > 0 Hz, got {self.filter_hz:g}")
        if not 0 < self.observer_speed <= MAX_OBSERVER_SPEED:
            raise EstimatorError(
                f"observer_speed must be in (0, {MAX_OBSERVER_SPEED:g}], got {self.observer_speed:g}"
            )
        if not 0 < self.process_noise <= MAX_PROCESS_NOISE:
            raise EstimatorError(
                f"process_noise must be in (0, {MAX_PROCESS_NOISE:g}] V^2, got {self.process_noise:g}"
            )

    @property
    def wc(self) -> float:
        """The derivative filter's cutoff [rad/s], ``2 pi filter_hz``."""
        return 2.0 * math.pi * self.filter_hz

    def replace(self, **changes: Any) -> EstimatorSpec:
        """Copy with some fields changed (validated)."""
        try:
            return replace(self, **changes)
        except TypeError as exc:
            raise EstimatorError(str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of the fields."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}
