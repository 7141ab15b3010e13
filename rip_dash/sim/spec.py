"""The scenario of one simulated run (:class:`SimSpec`), checked once where it is made.

A :class:`SimSpec` holds what a run needs besides the plant and the designs: its length and
step, the model, the controller and whether it swings up, the start, a tap, the measurement
(quantisation, noise, delay) and the estimator. Its constructor checks every field and raises
:class:`SimError` with one sentence naming it, so the kernel (:mod:`rip_dash.sim.kernel`),
which checks nothing, is only ever handed a legal scenario. :mod:`rip_dash.sim.simulate` runs
it; the limits below are the bounds the checks use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from rip_dash.design.estimator_spec import ESTIMATORS, EstimatorSpec
from rip_dash.errors import RipDashError
from rip_dash.sim.kernel_record import (
    CONTROLLERS,
    DIVERGENCE_RATE,
    MODELS,
)

ENCODER_COUNTS = 4096  # default counts/rev of --quantize: SRV02 / ROTPEN encoders
ENCODER_STEP = 2.0 * math.pi / ENCODER_COUNTS  # their angle quantum [rad]
MAX_DELAY = 1.0  # longest measurement-to-actuation delay [s]
MAX_COUNTS = 2**31  # most encoder counts/rev (a 31-bit count still resolves 3e-9 rad)
MAX_START_ANGLE = 1e4  # |theta0|, |alpha0| at most [rad]: 1600 turns, where a double still resolves 2e-12 rad
#: Most samples (``duration / dt``) in one run. A sample holds the time, the state, the
#: voltage and the mode (49 bytes; 16 more with noise), so a run of this length needs about
#: 0.5 GB for its result.
MAX_SAMPLES = 10**7


class SimError(RipDashError):
    """A simulation request is invalid."""


@dataclass(frozen=True, slots=True)
class SimSpec:
    """A simulation scenario, validated at construction.

    Parameters
    ----------
    controller : {'none', 'fsf', 'lqr', 'pid'}
        Stabiliser used in balance mode: ``'none'`` or an id of
        :data:`rip_dash.controllers.REGISTRY` (whose entry says which design it reads and
        which law the kernel runs).
    swingup : bool
        Use the energy swing-up and catch controller.
    model : {'paper', 'full'}
        Nonlinear model integrated.
    x0 : 4 floats
        Initial state ``[theta, alpha, theta_dot, alpha_dot]`` [rad, rad/s]:
        angles within ``+-MAX_START_ANGLE`` (1e4 rad), rates within
        ``+-DIVERGENCE_RATE`` (200 rad/s, where a run is declared diverged).
    duration : float
        Simulated time [s], > 0 and at most :data:`MAX_SAMPLES` samples
        (``duration / dt <= 10**7``).
    dt : float
        Sample period of the swing-up and base step of the loop [s]. The FSF and LQR
        run every ``ts_fb`` of the design (default 1 ms) and the PID every ``ts``; both
        must be whole multiples of ``dt``.
    substeps : int
        RK4 steps per sample period ``dt``.
    impulse_time : float or None
        Time of a tap on the pendulum [s].
    impulse : float
        The tap, as a step in ``alpha_dot`` [rad/s], within ``+-DIVERGENCE_RATE``.
    quantize : bool
        Quantise both angles to ``counts`` counts/rev; velocities then come from
        Quanser's filtered derivative at 10 Hz instead of being measured.
    noise_std : float
        Standard deviation of white noise on each measured angle [rad].
    seed : int
        Seed of the measurement noise.
    delay : float
        Delay between measuring and applying [s], in [0, 1] and a whole number of ``dt``:
        the voltage applied at ``t`` is the control law evaluated on the state measured at
        ``t - delay`` (0 V before ``t = delay``). With a stabiliser it must also be a whole
        number of that controller's samples (``ts_fb`` for FSF/LQR, ``ts`` for the PID).
    counts : int
        Encoder counts per revolution used by ``quantize`` (an integer >= 2): measured
        angles are whole multiples of ``2 pi / counts`` [rad].
    discrete : bool
        FSF/LQR gains: False, the continuous designs held at ``ts_fb``; True, the discrete
        designs at ``ts_fb`` (augmented by the design's ``delay_samples``; see
        :class:`rip_dash.design.DiscreteDesigns` for how the extra gains act).
    estimator : {'true', 'derivative', 'observer', 'kalman'} or None
        What gives the FSF/LQR (and, with it, the swing-up) the state
        (:class:`rip_dash.design.estimator_spec.EstimatorSpec`): ``'true'`` the exact rates
        with the measured angles (a simulation's idealisation); the others a discrete
        estimator from the measured angles at ``ts_fb``, run with the law as one compensator
        (:mod:`rip_dash.design.compensator`) in every mode. None: as before estimators were
        chosen, ``'true'`` unless ``quantize``, then ``'derivative'``. The presets name theirs
        (:attr:`rip_dash.plant.params.PresetInfo.estimator`).
    filter_hz, observer_speed, process_noise : float
        The estimator's parameters (:class:`~rip_dash.design.estimator_spec.EstimatorSpec`):
        the derivative's cutoff [Hz], the observer's speed-up, the Kalman filter's
        input-disturbance variance [V^2]. The Kalman filter's measurement noise is this
        scenario's: the quantisation of ``counts`` (whether or not this run ``quantize`` s:
        the filter is made for the rig's encoders, so the controller does not change with the
        option) and ``noise_std``.
    """

    controller: str = "lqr"
    swingup: bool = False
    model: str = "paper"
    x0: tuple[float, float, float, float] = (0.0, math.radians(5.0), 0.0, 0.0)
    duration: float = 5.0
    dt: float = 0.001
    substeps: int = 1
    impulse_time: float | None = None
    impulse: float = 0.0
    quantize: bool = False
    noise_std: float = 0.0
    seed: int = 0
    delay: float = 0.0
    counts: int = ENCODER_COUNTS
    discrete: bool = False
    estimator: str | None = None
    filter_hz: float = 10.0
    observer_speed: float = 2.0
    process_noise: float = 0.01

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise SimError(f"unknown controller {self.controller!r}; choose one of: {', '.join(CONTROLLERS)}")
        if self.model not in MODELS:
            raise SimError(f"unknown model {self.model!r}; choose one of: {', '.join(MODELS)}")
        object.__setattr__(self, "x0", self._checked_x0())
        for name in ("duration", "dt", "impulse", "noise_std"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise SimError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        self._check_time()
        if (
            isinstance(self.substeps, bool)
            or not isinstance(self.substeps, int)
            or not 1 <= self.substeps <= 100
        ):
            raise SimError(f"substeps must be an integer in [1, 100], got {self.substeps!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SimError(f"seed must be a whole number >= 0, got {self.seed!r}")
        if not isinstance(self.swingup, bool) or not isinstance(self.quantize, bool):
            raise SimError("swingup and quantize must be true or false")
        if abs(self.impulse) > DIVERGENCE_RATE:
            raise SimError(f"impulse must be within +-{DIVERGENCE_RATE:g} rad/s, got {self.impulse:g}")
        if self.noise_std < 0:
            raise SimError(f"noise_std must be >= 0 rad, got {self.noise_std:g}")
        if self.impulse_time is not None:
            t = self.impulse_time
            if isinstance(t, bool) or not isinstance(t, int | float) or not 0 <= t <= self.duration:
                raise SimError(f"impulse_time must be within [0, duration] s, got {t!r}")
            object.__setattr__(self, "impulse_time", float(t))
        self._check_loop_options()

    def _checked_x0(self) -> tuple[float, ...]:
        """``x0`` as 4 finite floats within the start limits."""
        try:
            x0 = tuple(float(v) for v in self.x0)
        except (TypeError, ValueError):
            raise SimError(f"x0 must be 4 numbers, got {self.x0!r}") from None
        if len(x0) != 4 or not all(math.isfinite(v) for v in x0):
            raise SimError(
                f"x0 must be 4 finite numbers [theta, alpha, theta_dot, alpha_dot], got {self.x0!r}"
            )
        if max(abs(x0[0]), abs(x0[1])) > MAX_START_ANGLE or max(abs(x0[2]), abs(x0[3])) > DIVERGENCE_RATE:
            raise SimError(
                f"x0 must have angles within +-{MAX_START_ANGLE:g} rad and rates within "
                f"+-{DIVERGENCE_RATE:g} rad/s, got {self.x0!r}"
            )
        return x0

    def _check_time(self) -> None:
        """The duration, the sample period and the samples they make."""
        if not self.duration > 0:
            raise SimError(f"duration must be > 0 s, got {self.duration:g}")
        if not 1e-5 <= self.dt <= 0.1:
            raise SimError(f"dt must be in [1e-5, 0.1] s, got {self.dt:g}")
        samples = self.duration / self.dt  # may be inf (1e308 / 1e-5): compared before round()
        if samples > 2 * MAX_SAMPLES or round(samples) > MAX_SAMPLES:
            raise SimError(
                f"duration / dt = {self.duration:g} s / {self.dt:g} s = {samples:.3g} samples is over the "
                f"limit of {MAX_SAMPLES:.0e} samples (about 0.5 GB); shorten the duration or raise dt"
            )

    def _check_loop_options(self) -> None:
        """The delay, the encoder counts and the choice of gains."""
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int | float) or not 0 <= d <= MAX_DELAY:
            raise SimError(f"delay must be a number of seconds in [0, {MAX_DELAY:g}], got {d!r}")
        object.__setattr__(self, "delay", float(d))
        steps = self.delay / self.dt
        if abs(steps - round(steps)) > 1e-6:
            raise SimError(
                f"delay must be a whole number of samples of dt = {self.dt:g} s, got {self.delay:g} s"
            )
        c = self.counts
        if isinstance(c, bool) or not isinstance(c, int) or not 2 <= c <= MAX_COUNTS:
            raise SimError(f"counts must be a whole number of encoder counts/rev in [2, 2^31], got {c!r}")
        if not isinstance(self.discrete, bool):
            raise SimError("discrete must be true or false")
        if self.estimator is not None and self.estimator not in ESTIMATORS:
            raise SimError(f"unknown estimator {self.estimator!r}; choose one of: {', '.join(ESTIMATORS)}")
        try:
            est = self.estimator_spec  # checks the parameters
        except RipDashError as exc:
            raise SimError(str(exc)) from None
        for name in ("filter_hz", "observer_speed", "process_noise"):
            object.__setattr__(self, name, getattr(est, name))

    @property
    def estimator_name(self) -> str:
        """The estimator the run uses: ``estimator``, or None's ``'true'``/``'derivative'``."""
        if self.estimator is not None:
            return self.estimator
        return "derivative" if self.quantize else "true"

    @property
    def estimator_spec(self) -> EstimatorSpec:
        """The run's :class:`~rip_dash.design.estimator_spec.EstimatorSpec` (name resolved)."""
        return EstimatorSpec(
            name=self.estimator_name,
            filter_hz=self.filter_hz,
            observer_speed=self.observer_speed,
            process_noise=self.process_noise,
        )

    def replace(self, **changes: Any) -> SimSpec:
        """Copy with some fields changed (validated)."""
        try:
            return replace(self, **changes)
        except TypeError as exc:
            raise SimError(str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            k: (list(v) if isinstance(v, tuple) else v)
            for k in self.__dataclass_fields__
            for v in [getattr(self, k)]
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`SimError`."""
        if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
            raise SimError("simulation inputs must be a mapping of name to value")
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise SimError(f"unknown simulation input {unknown[0]!r}")
        data = dict(data)
        if "x0" in data and isinstance(data["x0"], list):
            data["x0"] = tuple(data["x0"])
        return cls(**data)
