"""Fast fixed-step simulation of the nonlinear pendulum under digital control.

The plant (:mod:`rip_dash.plant.model`) is integrated with the classical fourth-order
Runge-Kutta method; the controller runs sample-and-hold: it reads the
(optionally quantised and noisy) measurement at each sample, and the voltage it
computes, saturated at ``+-Vmax``, is held until the next sample. Because the
voltage is constant between samples the right-hand side is smooth inside every
integration step, which is what lets RK4 at 1 ms agree with a 1e-12-tolerance
integration to about 1e-9 rad (see ``tests/test_simulate.py``).

The loop as a rig runs it: the FSF and LQR compute a new voltage every ``ts_fb`` of the
design (a whole multiple of ``dt``; 1 ms by default, every sample) and the PID every its
``ts``, both counted from the catch (from the start in a run without swing-up). A
``delay`` of D samples applies at sample k the voltage made at sample k - D (a ring of
the last commanded voltages; 0 V before the first arrives). The discrete gains of a
delay-augmented design (:class:`rip_dash.design.DiscreteDesigns`) add
``-K[4:] [u(k-d), ..., u(k-1)]``, the voltages they commanded in their last d samples.
``quantize`` measures whole counts of ``2 pi / counts``.

The loop itself, the catch logic and the swing-up law are the compiled kernel of
:mod:`rip_dash.sim.kernel`; this module checks a scenario (:class:`SimSpec`), packs its
constants into the kernel's record (:func:`kernel_constants`) and wraps the samples in a
:class:`SimResult`.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.controllers import NO_CONTROLLER, REGISTRY, ControllerInfo, Law
from rip_dash.design import MAX_DELAY_SAMPLES, Designs
from rip_dash.design.estimator_spec import ESTIMATORS, EstimatorSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.sim.kernel_record import (
    CONTROLLERS,
    DIVERGENCE_RATE,
    KERNEL_RECORD,
    MAX_CATCHES,
    MAX_COMP_STATES,
    MODE_BALANCE,
    MODE_NAMES,
    MODE_OFF,
    MODE_SWING,
    MODELS,
    VELOCITY_FILTER_WC,
    Comp,
    Mode,
    Model,
    Status,
    packer,
)

if TYPE_CHECKING:
    from rip_dash.design.compensator import Compensator

__all__ = [
    "CONTROLLERS",
    "KERNEL_RECORD",
    "MAX_SAMPLES",
    "MODE_BALANCE",
    "MODE_NAMES",
    "MODE_OFF",
    "MODE_SWING",
    "Law",
    "Mode",
    "SimError",
    "SimResult",
    "SimSpec",
    "kernel_constants",
    "run_kernel",
    "simulate",
    "simulate_plant",
    "swing_rates",
    "warm_up",
]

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


@dataclass(frozen=True, slots=True)
class SimResult:
    """One simulated run, sampled at every controller sample.

    ``u[k]`` is the voltage applied, held from ``t[k]`` to ``t[k+1]`` (with a delay, the
    one the control law made at ``t[k] - delay`` from that sample's measurement; 0 V
    before); ``mode[k]`` is a
    :class:`Mode` value (it indexes :data:`MODE_NAMES`). ``status`` is ``'ok'``
    or ``'diverged'`` (the run then ends early, at the last finite state).
    ``balanced`` says whether the run ends in balance mode. ``rate_estimate[k]`` is the
    controller's estimate of ``[theta_dot, alpha_dot]`` at ``t[k]`` [rad/s]: its estimator's
    (as last read, held between the controller's samples), the filtered derivative where that
    is what the law reads (the PID, the swing-up of ``observer`` and ``kalman``), or the exact
    rates (``'true'``, unquantised).
    """

    t: np.ndarray  # (N,) [s]
    x: np.ndarray  # (N, 4) [rad, rad, rad/s, rad/s]
    u: np.ndarray  # (N,) [V]
    mode: np.ndarray  # (N,) int8
    status: str
    catch_times: tuple[float, ...]
    spec: SimSpec
    rate_estimate: np.ndarray  # (N, 2) [rad/s]

    @property
    def balanced(self) -> bool:
        return bool(self.mode.size and self.mode[-1] == MODE_BALANCE)

    @property
    def message(self) -> str:
        """One human sentence on how the run ended."""
        if self.status == "diverged":
            return f"the simulation diverged at t = {self.t[-1]:.3f} s"
        if self.balanced:
            when = f", caught at t = {self.catch_times[0]:.3f} s" if self.catch_times else ""
            return f"balanced at the end{when}"
        if self.spec.controller == NO_CONTROLLER:
            return "open loop (no controller)"
        return "not balanced at the end of the run"


_MODEL_BY_NAME: dict[str, Model] = {m.name.lower(): m for m in Model}


class _Off:
    """Stands in for the PID and swing-up designs when the controller is off: every constant 0."""

    def __getattr__(self, name: str) -> float:
        return 0.0


_NO_GAIN = (0.0, 0.0, 0.0, 0.0)
_NO_PAST = (0.0,) * MAX_DELAY_SAMPLES
_NO_PID = _NO_SWINGUP = _Off()


def kernel_constants(
    params: PlantParams,
    spec: SimSpec,
    designs: Designs | None = None,
    *,
    dtype: np.dtype = KERNEL_RECORD,
) -> np.ndarray:
    """The constants of one run as a one-element :data:`KERNEL_RECORD` array, set by name.

    Parameters
    ----------
    params : PlantParams
        The plant simulated.
    spec : SimSpec
        The scenario.
    designs : Designs, optional
        The gains and the swing-up; needed unless ``spec.controller`` is ``'none'``
        (the plant alone needs no design).
    dtype : numpy.dtype
        The record layout: :data:`KERNEL_RECORD`, or the same fields in another order.

    Returns
    -------
    ndarray, shape (1,)

    Raises
    ------
    SimError
        If a controller is asked for without ``designs``, the PID sample time or the
        FSF/LQR sample period ``ts_fb`` is not a whole multiple of ``spec.dt``, or the delay
        is not a whole number of the controller's samples.
    """
    info = REGISTRY.get(spec.controller)  # None: no controller
    law = Law.OFF if info is None else info.law
    K, fb_every, K_past, n_past, pd, su, pid_every, comp = _controller_fields(params, spec, designs)
    filt = law is Law.PID and spec.quantize and not spec.swingup  # R of a PID balance: filtered
    return packer(dtype).pack(
        **comp,
        rate_filter=filt,
        rate_beta=math.exp(-_swing_filter_wc(spec) * spec.dt),
        n=int(round(spec.duration / spec.dt)),
        dt=spec.dt,
        substeps=spec.substeps,
        model=_MODEL_BY_NAME[spec.model],
        x0=spec.x0,
        a=params.a,
        b=params.b,
        c=params.c,
        d=params.d,
        K1=params.K1,
        p=params.p,
        m_r2=params.m * params.r**2,
        Vmax=params.Vmax,
        law=law,
        K=K,
        pid_Ki=pd.Ki,
        pid_za_plus_zb=pd.za + pd.zb,
        pid_za_zb=pd.za * pd.zb,
        pid_Ko=pd.Ko,
        pid_zc=pd.zc,
        pid_every=pid_every,
        swingup=spec.swingup,
        energy_gain=su.energy_gain,
        energy_target=su.energy_target,
        accel_max=su.accel_max,
        centring=su.centring,
        centring_damping=su.centring_damping,
        a_m=su.a_m,
        b_m=su.b_m,
        catch_enter=su.catch_enter,
        catch_exit=su.catch_exit,
        impulse_sample=-1 if spec.impulse_time is None else int(round(spec.impulse_time / spec.dt)),
        impulse=spec.impulse,
        encoder_step=2.0 * math.pi / spec.counts if spec.quantize else 0.0,
        fb_every=fb_every,
        K_past=K_past,
        n_past=n_past,
        delay_steps=int(round(spec.delay / spec.dt)),
        Bp=params.Bp,
        Tc=params.Tc,
    )


def _controller_fields(params: PlantParams, spec: SimSpec, designs: Designs | None) -> tuple[Any, ...]:
    """The controller's part of :func:`kernel_constants`: ``(K, fb_every, K_past, n_past,
    pid, swingup, pid_every, comp)``, checked as its docstring says."""
    info = REGISTRY.get(spec.controller)  # None: no controller
    law = Law.OFF if info is None else info.law
    fb_every, K_past, n_past = 1, _NO_PAST, 0
    comp = _NO_COMP
    if info is None:
        K, pd, su, pid_every = _NO_GAIN, _NO_PID, _NO_SWINGUP, 1  # the controller stays off throughout
    elif designs is None:
        raise SimError(
            f"controller {spec.controller!r} needs designs: simulate(design_all(params), spec); "
            "only controller 'none' runs on the plant alone"
        )
    else:
        if designs.params is not params and designs.params != params:
            raise SimError("the designs were made for another plant than the one simulated")
        if spec.swingup and not info.catches:
            raise SimError(f"controller {spec.controller!r} cannot catch after a swing-up")
        pd, su, pid_every = designs.pid, designs.swingup, 1
        if law is Law.PID:
            pd = getattr(designs, info.design)
            ratio = pd.ts / spec.dt
            pid_every = int(round(ratio))
            if pid_every < 1 or abs(ratio - pid_every) > 1e-6:
                raise SimError(
                    f"the PID sample time {pd.ts:g} s must be a whole multiple of dt = {spec.dt:g} s"
                )
        if law is Law.STATE_FEEDBACK:
            K, fb_every, K_past, n_past = _state_feedback(designs, spec, info)
            if spec.estimator_name != "true":  # the law runs on the estimator, in the compensator
                comp = _estimator_fields(designs, spec, fb_every)  # (K, K_past stay, unread)
        else:
            K = _NO_GAIN  # the PID's gains are its own fields
            _check_delay(spec, pd.ts, "the PID sample time ts")
            if spec.swingup:  # the firmware's form: a filter for the swing-up, the catch on its clock
                comp = _pid_swing_fields(designs, spec, pd, pid_every)
            else:
                comp = _pid_fields(pd, pid_every)
    return K, fb_every, K_past, n_past, pd, su, pid_every, comp


_NO_COMP: dict[str, Any] = {
    "comp": Comp.NONE,
    "comp_n": 0,
    "comp_every": 1,
    "comp_A": (0.0,) * MAX_COMP_STATES**2,
    "comp_B": (0.0,) * (2 * MAX_COMP_STATES),
    "comp_C": (0.0,) * MAX_COMP_STATES,
    "comp_D": (0.0, 0.0),
    "comp_E": (0.0,) * MAX_COMP_STATES,
    "comp_shift": (0.0,) * MAX_COMP_STATES,
    "comp_x0": (0.0,) * MAX_COMP_STATES,
    "comp_x0_y": (0.0,) * (2 * MAX_COMP_STATES),
    "comp_rate_C": (0.0,) * (2 * MAX_COMP_STATES),
    "comp_rate_D": (0.0,) * 4,
    "swing_on_filter": False,
    "swing_beta": 0.0,
    "swing_gain": 0.0,
    "comp_catch": False,
    "comp_reset": (0.0,) * MAX_COMP_STATES,
}

#: Estimators whose swing-up reads the filtered derivative (``filter_hz``, at ``ts_fb``: kernel
#: ``swing_on_filter``) while the estimator runs beside it; at the catch the estimator starts
#: from the filter's estimate. The observer and the Kalman filter predict with the upright
#: linearisation, so their estimates in a swing are biased. Measured (swing-up from hanging,
#: LQR, quantised, 10 s; qube-servo-2 and rotpen-srv02, ts_fb 1 and 5 ms, filter 10/25/50 Hz,
#: 12 cases): on their own estimates the observer caught in 0 of 12 and the Kalman filter in
#: 6 (rotpen-srv02 only); on the filter, each caught and balanced in the 9 of 12 where the
#: derivative does (not on qube-servo-2 at 10 Hz, where the 10 Hz filter lags too much for its
#: small pendulum at any estimator: 25 Hz catches).
SWING_ON_FILTER: frozenset[str] = frozenset({"observer", "kalman"})


def _swing_filter_wc(spec: SimSpec) -> float:
    """The cutoff of the kernel's own filtered derivative [rad/s]: the spec's, or Quanser's 10 Hz."""
    return 2.0 * math.pi * spec.filter_hz if spec.estimator is not None else VELOCITY_FILTER_WC


def _padded(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` in the top-left corner of zeros of ``shape``, flattened (the record's layout)."""
    out = np.zeros(shape)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out.ravel()


def _comp_matrices(comp: Compensator) -> dict[str, Any]:
    """The record fields of a compensator's matrices (padded to :data:`MAX_COMP_STATES`).

    ``comp_A, comp_B`` are the firmware's (:func:`rip_dash.firmware.adapter.compensator_fields`,
    the same operations): its own output unfolded, ``Ac - Ec Cc`` and ``Bc - Ec Dc`` in the rows
    that hear the voltage, so the kernel's ``A x + B y + E v`` (``v`` the saturated voltage
    sent) is the exported C's, bit for bit.
    """
    m = MAX_COMP_STATES
    Ec = np.asarray(comp.Ec, dtype=float)
    hears = Ec != 0.0
    Ac, Bc = np.array(comp.Ac, dtype=float), np.array(comp.Bc, dtype=float)
    Ac[hears] -= np.outer(Ec[hears], comp.Cc[0])
    Bc[hears] -= np.outer(Ec[hears], comp.Dc[0])
    return {
        "comp_n": comp.n_states,
        "comp_A": _padded(Ac, (m, m)),
        "comp_B": _padded(Bc, (m, 2)),
        "comp_C": _padded(comp.Cc[0], (m,)),
        "comp_D": comp.Dc[0],
        "comp_E": _padded(comp.Ec, (m,)),
        "comp_shift": _padded(comp.alpha_shift / (2.0 * math.pi), (m,)),
    }


def _pid_fields(pd: Any, every: int) -> dict[str, Any]:
    """The PID cascade as the record's compensator (:func:`rip_dash.design.compensator.pid_compensator`)."""
    from rip_dash.design.compensator import pid_compensator

    return {**_NO_COMP, **_comp_matrices(pid_compensator(pd)), "comp": Comp.BALANCE, "comp_every": every}


def swing_rates(designs: Designs, ts: float, filter_hz: float, controller: str) -> Compensator:
    """The filtered derivative a swing-up reads its rates from, as an estimator-only compensator.

    ``'derivative'`` at ``filter_hz`` [Hz] and period ``ts`` [s], zero gain, no delay: in front of
    a PID with swing-up (which estimates no rate), or beside an estimator of
    :data:`SWING_ON_FILTER`. The simulation and the firmware export
    (:func:`rip_dash.firmware.adapter.firmware_spec`) build it here, so both run the same filter.

    Raises
    ------
    EstimatorError
        A cutoff at or above the Nyquist frequency of ``ts``.
    """
    from rip_dash.design.compensator import state_feedback_compensator
    from rip_dash.design.estimators import estimator

    est = estimator(EstimatorSpec("derivative", filter_hz=filter_hz), designs.A, designs.B, ts, [])
    return state_feedback_compensator(est, np.zeros(4), 0, controller=controller, discrete=True)


_PID_SWING: OrderedDict[tuple[Any, ...], tuple[dict[str, Any], Compensator]] = OrderedDict()


def _pid_swing_matrices(
    designs: Designs, pd: Any, filter_hz: float, controller: str
) -> tuple[dict[str, Any], Compensator]:
    """:func:`_pid_swing_fields`' matrices and its filter, cached (a sweep reuses one design:
    building them took 350 us of a 0.8 ms run)."""
    from rip_dash.design.compensator import pid_compensator

    key = (
        designs.A.tobytes(),
        designs.B.tobytes(),
        pd.Ki,
        pd.za,
        pd.zb,
        pd.Ko,
        pd.zc,
        pd.ts,
        filter_hz,
        controller,
    )
    with _COMPENSATORS_LOCK:
        hit = _PID_SWING.get(key)
    if hit is not None:
        return hit
    pid = pid_compensator(pd)
    try:
        rates = swing_rates(designs, pd.ts, filter_hz, controller)
    except RipDashError as exc:
        raise SimError(f"the PID's swing-up filter: {exc}") from None
    m, nr, n = MAX_COMP_STATES, rates.n_states, rates.n_states + pid.n_states
    fr, fp = _comp_matrices(rates), _comp_matrices(pid)
    A = np.zeros((m, m))
    A[:nr, :nr] = np.reshape(fr["comp_A"], (m, m))[:nr, :nr]
    A[nr:n, nr:n] = np.reshape(fp["comp_A"], (m, m))[: pid.n_states, : pid.n_states]
    B, C, E, shift = np.zeros((m, 2)), np.zeros(m), np.zeros(m), np.zeros(m)
    B[:nr], B[nr:n] = np.reshape(fr["comp_B"], (m, 2))[:nr], np.reshape(fp["comp_B"], (m, 2))[: pid.n_states]
    C[nr:n], E[:nr], E[nr:n] = pid.Cc[0], rates.Ec, pid.Ec
    shift[:nr], shift[nr:n] = rates.alpha_shift / (2.0 * math.pi), pid.alpha_shift / (2.0 * math.pi)
    start_y = np.zeros((m, 2))
    start_y[0, 0] = start_y[1, 1] = 1.0  # the filter's angles as first measured (the firmware's x0_gain)
    rate_C = np.zeros((2, m))
    rate_C[:, :nr] = rates.Cx[2:4]
    reset = np.zeros(m)
    reset[nr:n] = 1.0
    fields = {
        "comp_n": n, "comp_A": A.ravel(), "comp_B": B.ravel(), "comp_C": C, "comp_D": pid.Dc[0],
        "comp_E": E, "comp_shift": shift, "comp_x0_y": start_y.ravel(), "comp_rate_C": rate_C.ravel(),
        "comp_rate_D": rates.Dx[2:4].ravel(), "comp_reset": reset,
    }  # fmt: skip
    with _COMPENSATORS_LOCK:
        _PID_SWING[key] = (fields, rates)
        while len(_PID_SWING) > 64:
            _PID_SWING.popitem(last=False)
    return fields, rates


def _pid_swing_fields(designs: Designs, spec: SimSpec, pd: Any, every: int) -> dict[str, Any]:
    """The PID with swing-up as the firmware runs it (:func:`rip_dash.firmware.adapter.compensator_fields`):
    the filtered derivative's four states (``spec.filter_hz``, at the PID's period) then the
    cascade's, run in every mode (``Comp.ALWAYS``); the swing-up reads the filter's rates, the
    balance the cascade's voltage; the catch runs at the PID's samples (``comp_catch``) and
    zeroes the cascade's memory (``comp_reset``), not the filter. The filter starts at rest at
    the first measured angles, as the firmware's (which cannot know the initial rates)."""
    fields, _ = _pid_swing_matrices(designs, pd, spec.filter_hz, spec.controller)
    return {**_NO_COMP, **fields, "comp": Comp.ALWAYS, "comp_every": every, "comp_catch": True}


def _estimator_fields(designs: Designs, spec: SimSpec, every: int) -> dict[str, Any]:
    """State feedback on ``spec``'s estimator as the record's compensator, run in every mode.

    As the exported firmware runs it (:func:`rip_dash.firmware.adapter.compensator_fields`): the
    estimate starts at rest at the first measured angles (``x0_gain``: ``initial_state(y[0])``,
    the rates 0 whatever ``spec.x0``'s are: a rig does not know them), and the catch runs at the
    compensator's samples (``comp_catch``), not at every plant step."""
    comp = _compensator_for(designs, spec)
    m = MAX_COMP_STATES
    start_y = np.column_stack([comp.initial_state(np.eye(2)[j]) for j in range(2)])
    beta = math.exp(-spec.estimator_spec.wc * comp.ts)
    return {
        **_NO_COMP,
        **_comp_matrices(comp),
        "comp": Comp.ALWAYS,
        "comp_every": every,
        "comp_x0_y": _padded(start_y, (m, 2)),
        "comp_catch": True,
        "comp_rate_C": _padded(comp.Cx[2:4], (2, m)),
        "comp_rate_D": comp.Dx[2:4].ravel(),
        "swing_on_filter": comp.estimator in SWING_ON_FILTER,
        "swing_beta": beta,
        "swing_gain": (1.0 - beta) / comp.ts,
    }


_COMPENSATORS: OrderedDict[tuple[Any, ...], Compensator] = OrderedDict()
_COMPENSATORS_LOCK = threading.Lock()


def _compensator_for(designs: Designs, spec: SimSpec) -> Compensator:
    """:func:`rip_dash.design.compensator.compensator` of the run, cached (a sweep reuses one design)."""
    from rip_dash.design.compensator import compensator

    info = REGISTRY[spec.controller]
    sf = getattr(designs.discrete, info.discrete) if spec.discrete else getattr(designs, info.design)
    delay = int(round(spec.delay / designs.spec.ts_fb))
    if not spec.discrete and delay > MAX_DELAY_SAMPLES:
        raise SimError(
            f"an estimator carries at most {MAX_DELAY_SAMPLES} samples of delay, got {delay} samples of "
            f"ts_fb = {designs.spec.ts_fb:g} s: shorten the delay or use the 'true' estimator"
        )
    counts = spec.counts  # the rig's encoders, quantised in this run or not: the same controller
    key = (
        designs.A.tobytes(),
        designs.B.tobytes(),
        np.asarray(sf.K, dtype=float).tobytes(),
        np.asarray(getattr(designs, info.design).poles).tobytes(),
        designs.spec.ts_fb,
        spec.controller,
        spec.discrete,
        delay,
        counts,
        spec.noise_std,
        spec.estimator_spec,
    )
    with _COMPENSATORS_LOCK:
        hit = _COMPENSATORS.get(key)
    if hit is not None:
        return hit
    try:
        comp = compensator(
            designs,
            spec.controller,
            spec.estimator_spec,
            discrete=spec.discrete,
            delay=None if spec.discrete else delay,
            counts=counts,
            noise_std=spec.noise_std,
        )
    except RipDashError as exc:
        raise SimError(f"estimator {spec.estimator_name!r}: {exc}") from None
    with _COMPENSATORS_LOCK:
        _COMPENSATORS[key] = comp
        while len(_COMPENSATORS) > 64:
            _COMPENSATORS.popitem(last=False)
    return comp


def _state_feedback(designs: Designs, spec: SimSpec, info: ControllerInfo) -> tuple[Any, int, Any, int]:
    """FSF/LQR gain on the state, samples per FSF/LQR sample, gains on past voltages, their number."""
    ts = designs.spec.ts_fb
    ratio = ts / spec.dt
    every = int(round(ratio))
    if every < 1 or abs(ratio - every) > 1e-6:
        raise SimError(
            f"the FSF/LQR sample period ts_fb = {ts:g} s must be a whole multiple of dt = {spec.dt:g} s"
        )
    _check_delay(spec, ts, "the FSF/LQR sample period ts_fb")
    if not spec.discrete:
        return getattr(designs, info.design).K, every, _NO_PAST, 0
    if designs.discrete is None:
        raise SimError("discrete gains asked for, but the designs have none: use design_all")
    if info.discrete is None:
        raise SimError(f"controller {spec.controller!r} has no discrete design")
    sf = getattr(designs.discrete, info.discrete)
    n_past = sf.K.size - 4
    past = tuple(sf.K[4:]) + (0.0,) * (MAX_DELAY_SAMPLES - n_past)
    return sf.K[:4], every, past, n_past


def _check_delay(spec: SimSpec, ts: float, what: str) -> None:
    samples = spec.delay / ts
    if abs(samples - round(samples)) > 1e-6:
        raise SimError(
            f"delay = {spec.delay:g} s must be a whole number of controller samples: {what} is {ts:g} s"
        )


def run_kernel(record: np.ndarray, spec: SimSpec) -> SimResult:
    """Run the compiled kernel on a record from :func:`kernel_constants`.

    Parameters
    ----------
    record : ndarray, shape (1,)
        The run's constants, built by :func:`kernel_constants` from ``spec``.
    spec : SimSpec
        The same scenario: it seeds the measurement noise and is kept in the result.

    Returns
    -------
    SimResult
    """
    n, dt = int(record["n"][0]), float(record["dt"][0])
    if spec.noise_std > 0:
        noise = np.random.default_rng(spec.seed).normal(0.0, spec.noise_std, size=(n + 1, 2))
    else:
        noise = np.zeros((1, 2))  # a (1, 2) array means no noise
    X = np.empty((n + 1, 4))
    U = np.empty(n + 1)
    M = np.empty(n + 1, dtype=np.int8)
    R = np.empty((n + 1, 2))
    catches = np.empty(MAX_CATCHES)
    Tc = float(record["Tc"][0])
    # the ahead-of-time kernel (no numba) when built, else numba's, loaded by the first run
    from rip_dash.sim.kernel_aot import closed_loop

    m, status, ncatch = closed_loop(record, noise, X, U, M, R, catches, Tc if Tc > 0.0 else None)
    return SimResult(
        t=np.arange(m) * dt,
        x=X[:m],
        u=U[:m],
        mode=M[:m],
        status="ok" if status == Status.OK else "diverged",
        catch_times=tuple(catches[: min(ncatch, MAX_CATCHES)]),
        spec=spec,
        rate_estimate=R[:m],
    )


def simulate(designs: Designs, spec: SimSpec | None = None) -> SimResult:
    """Run the nonlinear closed loop.

    Parameters
    ----------
    designs : Designs
        From :func:`rip_dash.design.design_all`; its plant is simulated and its
        gains are used.
    spec : SimSpec
        The scenario.

    Returns
    -------
    SimResult

    Raises
    ------
    SimError
        If the PID sample time is not a whole multiple of ``spec.dt``.
    """
    spec = SimSpec() if spec is None else spec
    return run_kernel(kernel_constants(designs.params, spec, designs), spec)


def simulate_plant(params: PlantParams, spec: SimSpec | None = None) -> SimResult:
    """Run the plant with no controller (``V = 0``), which needs no design.

    Any legal plant can be simulated so, an uncontrollable one too (``eta = 0``:
    a passive pendulum on a free arm).

    Parameters
    ----------
    params : PlantParams
        The plant.
    spec : SimSpec, optional
        The scenario; its controller must be ``'none'`` (default: ``SimSpec(controller='none')``).

    Returns
    -------
    SimResult

    Raises
    ------
    SimError
        If ``spec.controller`` is not ``'none'``.
    """
    spec = SimSpec(controller="none") if spec is None else spec
    if spec.controller != "none":
        raise SimError(
            f"simulate_plant runs the plant without a controller, got controller {spec.controller!r}; "
            "use simulate(design_all(params), spec)"
        )
    return run_kernel(kernel_constants(params, spec), spec)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel for both models now.

    Call at start-up so a user's first action never waits for the compiler.
    """
    from rip_dash.design import design_all

    d = design_all(PlantParams())
    for model in MODELS:
        simulate(d, SimSpec(model=model, duration=0.01))
    simulate_plant(PlantParams(Tc=0.01), SimSpec(controller="none", duration=0.01))  # the stick/slip kernel
