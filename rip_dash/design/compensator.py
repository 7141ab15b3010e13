"""One discrete controller form: every controller that reaches a rig, from the angles to the volts.

A rig measures ``y[k] = [theta[k], alpha[k]]`` [rad] every ``ts`` and applies ``u[k]`` [V].
Every stabiliser of :data:`rip_dash.controllers.REGISTRY` is written here as one discrete
state-space compensator at its own sample period::

    x_c[k+1] = Ac x_c[k] + Bc y[k]
    u[k]     = Cc x_c[k] + Dc y[k]

by :func:`compensator`: the FSF and the LQR (the continuous gains held at ``ts_fb``, or the
discrete designs of :mod:`rip_dash.design.discrete` with their delay states) each with an
estimator of :mod:`rip_dash.design.estimators`, and the discrete PID cascade of
:mod:`rip_dash.design.pid`, exactly the law the kernel runs (``rip_dash.sim.kernel.pid_law``).

The angles entering ``y``
-------------------------
``theta`` is the arm angle as measured (not wrapped). ``alpha`` is wrapped to ``(-pi, pi]``
(:func:`rip_dash.sim.angles.wrap`) **before** it enters ``y``, as the kernel wraps it for its
laws and its catch logic: the compensator is linear about upright, ``alpha = 0``. Where the
wrapped angle jumps by a turn (the pendulum passing through hanging, in a swing-up), a
caller that keeps the compensator running adds ``turns * alpha_shift`` to ``x_c`` (2 pi
``turns`` the jump): the filtered derivative then sees the angle unwrapped, exactly as the
kernel's filter does today; a model-based estimator is only approximately continuous there
(its model is the linearisation at upright).

State order of ``x_c``
----------------------
State feedback with an estimator (``e`` the estimator's states, :class:`Estimator.states`)::

    x_c = [e_0, e_1, e_2, e_3, u[k-d], ..., u[k-1]]

the estimator's four states, then, for ``d = delay`` samples (of ``ts``) from measuring to
applying, the ``d`` voltages commanded and not yet applied, oldest first: those of
:class:`~rip_dash.design.results.DiscreteDesigns` for a discrete design (``d`` its
``delay``); for the continuous gain ``d`` is the ``delay`` asked of :func:`compensator`
(default 0) and its gains on them are 0. The estimate is ``x_hat[k] = Cx x_c[k] + Dx y[k]``
and the law ``u[k] = -K[:4] x_hat[k] - K[4:] [u[k-d], ..., u[k-1]]``. The estimator is
driven by the voltage reaching the plant at ``k``: ``u[k-d]`` (the oldest delay state), or
``u[k]`` itself without delay. At most ``4 + MAX_DELAY_SAMPLES`` = 8 states.

PID (``Law.PID``)::

    x_c = [u1[k-1], alpha[k-1], alpha[k-2], theta[k-1]]

the inner loop's last output and the angles' memory, all zero when it starts (the kernel
zeroes them at each catch).

Saturation and other laws
-------------------------
``Ec`` is the column through which ``x_c`` hears its own output: ``Ac = A0 + Ec Cc`` and
``Bc = B0 + Ec Dc``. A loop that applies another voltage ``v`` than the linear ``u`` (the
saturated one, or the swing-up's) updates ``x_c[k+1] = Ac x_c + Bc y + Ec (v - u)``
(:meth:`Compensator.step`), so the delay states hold the voltages really sent and the
estimator hears the one reaching the plant, as the kernel's voltage ring holds the saturated
voltage. The PID's ``Ec`` is 0: the
kernel's PID keeps its unsaturated ``u1`` (no anti-windup).

Against the kernel today
------------------------
The PID compensator is the kernel's ``pid_law`` at ``pid.ts`` (its memory zeroed at each
catch). The ``'derivative'`` compensator at ``ts`` is the kernel's quantised loop when
``ts_fb`` equals the simulation's ``dt`` (the default, 1 ms): the kernel filters the angles
every ``dt`` and evaluates the law every ``ts_fb``, and starts its filter at the initial
state's true rates (:meth:`Compensator.initial_state` with ``x0``). With ``ts_fb > dt`` the
compensator filters at ``ts_fb``: the same filter, sampled more slowly.
``tests/test_compensator.py`` checks both against recorded runs.

The ``'true'`` estimator
------------------------
``u = -K x`` on the exact state is not a compensator from the angles: only a simulation has
``theta_dot`` and ``alpha_dot`` exactly. :func:`compensator` refuses it
(:class:`CompensatorError`); a simulation that wants the idealised results runs the state
feedback on its true state itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_dash.controllers import REGISTRY, Law
from rip_dash.design.estimator_spec import CompensatorError, EstimatorSpec
from rip_dash.design.estimators import Estimator, estimator
from rip_dash.design.results import Designs, PIDDesign
from rip_dash.design.spec import MAX_DELAY_SAMPLES

__all__ = [
    "Compensator",
    "CompensatorError",
    "closed_loop_poles_s",
    "compensator",
    "pid_compensator",
    "state_feedback_compensator",
]


@dataclass(frozen=True, slots=True)
class Compensator:
    """A discrete compensator from ``y = [theta, alpha]`` [rad] to ``u`` [V] (module docstring).

    Attributes
    ----------
    Ac : ndarray, shape (n, n)
    Bc : ndarray, shape (n, 2)
    Cc : ndarray, shape (1, n)
    Dc : ndarray, shape (1, 2)
        ``x_c[k+1] = Ac x_c[k] + Bc y[k]``, ``u[k] = Cc x_c[k] + Dc y[k]``.
    ts : float
        Sample period [s].
    controller : str
        The stabiliser's id (``'fsf'``, ``'lqr'``, ``'pid'``).
    estimator : str or None
        The estimator's name; None for the PID, which needs none.
    discrete : bool
        The discrete design's gains (with its delay states) rather than the continuous ones.
    delay : int
        Delay states in ``x_c`` (samples of ``ts``).
    Ec : ndarray, shape (n,)
        The column of ``x_c``'s update carrying its own output ``u`` (saturation above).
    Cx : ndarray, shape (4, n), or None
    Dx : ndarray, shape (4, 2), or None
        The state estimate ``x_hat[k] = Cx x_c[k] + Dx y[k]`` (state feedback only).
    alpha_shift : ndarray, shape (n,)
        What a turn of ``alpha``'s wrap adds to ``x_c`` (module docstring).
    states : tuple of str
        The names of ``x_c``'s entries, in order.
    K : ndarray or None
        The state-feedback gain, ``4 + delay`` entries (None for the PID).
    design : Estimator or PIDDesign
        The estimator it runs (state feedback) or the PID design.
    """

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    ts: float
    controller: str
    estimator: str | None
    discrete: bool
    delay: int
    Ec: np.ndarray
    Cx: np.ndarray | None
    Dx: np.ndarray | None
    alpha_shift: np.ndarray
    states: tuple[str, ...]
    K: np.ndarray | None
    design: Estimator | PIDDesign

    def __post_init__(self) -> None:
        for value in (
            self.Ac,
            self.Bc,
            self.Cc,
            self.Dc,
            self.Ec,
            self.Cx,
            self.Dx,
            self.alpha_shift,
            self.K,
        ):
            if isinstance(value, np.ndarray):
                value.flags.writeable = False  # immutable, as the frozen record holding it

    @property
    def n_states(self) -> int:
        """The number of compensator states ``n``."""
        return self.Ac.shape[0]

    def output(self, x: np.ndarray, y: np.ndarray) -> float:
        """``u[k] = Cc x_c[k] + Dc y[k]`` [V]."""
        return float(self.Cc[0] @ x + self.Dc[0] @ y)

    def step(self, x: np.ndarray, y: np.ndarray, applied: float | None = None) -> tuple[np.ndarray, float]:
        """One sample: the voltage ``u[k]`` and the next state ``x_c[k+1]``.

        Parameters
        ----------
        x : ndarray, shape (n,)
            ``x_c[k]``.
        y : array_like, shape (2,)
            ``[theta[k], alpha[k]]`` [rad], ``alpha`` wrapped to ``(-pi, pi]``.
        applied : float, optional
            The voltage actually applied at ``k`` when it is not ``u[k]`` (saturated, or
            another mode's) [V]; the update then uses it (``Ec (applied - u)``).

        Returns
        -------
        x_next : ndarray, shape (n,)
        u : float
            The compensator's voltage ``u[k]`` [V], before any saturation.
        """
        y = np.asarray(y, dtype=float)
        u = self.output(x, y)
        x_next = self.Ac @ x + self.Bc @ y
        if applied is not None:
            x_next = x_next + self.Ec * (applied - u)
        return x_next, u

    def estimate(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The state estimate ``x_hat[k] = Cx x_c[k] + Dx y[k]`` [rad, rad, rad/s, rad/s].

        Raises
        ------
        CompensatorError
            For the PID, which estimates no state.
        """
        if self.Cx is None or self.Dx is None:
            raise CompensatorError(f"the {self.controller} compensator estimates no state")
        return self.Cx @ x + self.Dx @ np.asarray(y, dtype=float)

    def initial_state(self, y0: np.ndarray | None = None, x0: np.ndarray | None = None) -> np.ndarray:
        """``x_c[0]``: the PID's zero memory, or the estimator's start (delay states 0 V).

        For state feedback the estimate at the first sample, with ``y[0] = y0`` (default
        zero), is ``x0`` (default ``[y0, 0, 0]``): see :meth:`Estimator.initial_state`.
        """
        x = np.zeros(self.n_states)
        if isinstance(self.design, Estimator):
            y0 = np.zeros(2) if y0 is None else np.asarray(y0, dtype=float)
            x[:4] = self.design.initial_state(y0, x0)
        return x

    def simulate(self, Y: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """The voltages ``u[k]`` for a sequence of measurements ``Y`` (shape (N, 2)), no saturation."""
        Y = np.asarray(Y, dtype=float)
        x = np.zeros(self.n_states) if x0 is None else np.asarray(x0, dtype=float)
        U = np.empty(Y.shape[0])
        for k, y in enumerate(Y):
            x, U[k] = self.step(x, y)
        return U


def closed_loop_poles_s(designs: Designs, controller: str) -> np.ndarray:
    """The continuous closed-loop poles a state-feedback controller's estimator serves [1/s].

    The FSF's requested poles (the ITAE or the user's: its discrete design maps the same
    ones by ``exp(s ts)``), the LQR's closed-loop poles. The discrete design of either reads
    the same poles, so its estimator is the continuous design's.

    Raises
    ------
    CompensatorError
        For a controller that is not state feedback.
    """
    info = REGISTRY.get(controller)
    if info is None or info.law is not Law.STATE_FEEDBACK:
        raise CompensatorError(f"{controller!r} is not a state-feedback controller")
    sf = getattr(designs, info.design)
    poles = sf.requested if sf.requested is not None else sf.poles
    return np.asarray(poles, dtype=complex)


def state_feedback_compensator(
    est: Estimator, K: np.ndarray, delay: int, *, controller: str, discrete: bool
) -> Compensator:
    """The compensator of ``u = -K[:4] x_hat - K[4:] [u[k-d], ..., u[k-1]]`` on ``est``.

    Parameters
    ----------
    est : Estimator
        A designed estimator other than ``'true'`` (four states).
    K : array_like, shape (4 + delay,)
        The gain: on the estimated state [V/rad, V/rad, V s/rad, V s/rad], then on the past
        commanded voltages, oldest first [V/V].
    delay : int
        The number of delay states ``d`` >= 0.
    controller : str
    discrete : bool
        Recorded in the result.

    Raises
    ------
    CompensatorError
        For the ``'true'`` estimator (module docstring), or a gain of the wrong size.
    """
    if est.Ae is None or est.By is None or est.Bu is None or est.Ce is None or est.Dy is None:
        raise CompensatorError(
            "the 'true' estimator is simulation-only: u = -K x needs the exact rates, which a rig "
            "does not measure; choose derivative, observer or kalman"
        )
    K = np.asarray(K, dtype=float).ravel()
    d = int(delay)
    if K.size != 4 + d:
        raise CompensatorError(
            f"the state-feedback gain needs {4 + d} entries for {d} delay states, got {K.size}"
        )
    ne = est.Ae.shape[0]
    n = ne + d
    Kx, Kq = K[:4], K[4:]
    Cc = np.zeros((1, n))
    Cc[0, :ne] = -Kx @ est.Ce
    Cc[0, ne:] = -Kq
    Dc = (-Kx @ est.Dy)[None, :]
    A0 = np.zeros((n, n))
    B0 = np.zeros((n, 2))
    A0[:ne, :ne] = est.Ae
    B0[:ne] = est.By
    Ec = np.zeros(n)
    if d == 0:
        Ec[:ne] = est.Bu[:, 0]  # the plant gets u[k] now
    else:
        A0[:ne, ne] = est.Bu[:, 0]  # ... or u[k-d], the oldest delay state
        A0[ne : n - 1, ne + 1 : n] = np.eye(d - 1)  # the shift register
        Ec[n - 1] = 1.0  # u[k] enters it last
    Cx = np.zeros((4, n))
    Cx[:, :ne] = est.Ce
    shift = np.zeros(n)
    shift[1] = 2.0 * math.pi  # the estimator's alpha: the derivative's alpha[k-1], the prediction's alpha
    return Compensator(
        Ac=A0 + np.outer(Ec, Cc[0]),
        Bc=B0 + np.outer(Ec, Dc[0]),
        Cc=Cc,
        Dc=Dc,
        ts=est.ts,
        controller=controller,
        estimator=est.name,
        discrete=discrete,
        delay=d,
        Ec=Ec,
        Cx=Cx,
        Dx=est.Dy.copy(),
        alpha_shift=shift,
        states=est.states + tuple(f"u[k-{d - i}]" for i in range(d)),
        K=K,
        design=est,
    )


def pid_compensator(pid: PIDDesign, controller: str = "pid") -> Compensator:
    """The section-C cascade as a compensator at ``pid.ts``: exactly the kernel's ``pid_law``.

    ``u1[k] = u1[k-1] + Ki (alpha[k] - (za + zb) alpha[k-1] + za zb alpha[k-2])``,
    ``u2[k] = Ko (theta[k] - zc theta[k-1])``, ``u[k] = -(u1[k] + u2[k])``, on the state
    ``[u1[k-1], alpha[k-1], alpha[k-2], theta[k-1]]`` (module docstring).
    """
    Ki, Ko, zc = pid.Ki, pid.Ko, pid.zc
    s1, p1 = pid.za + pid.zb, pid.za * pid.zb
    u1 = np.array([1.0, -Ki * s1, Ki * p1, 0.0])  # u1[k] on x_c (and Ki alpha[k])
    Ac = np.zeros((4, 4))
    Ac[0] = u1
    Ac[2, 1] = 1.0  # alpha[k-2] <- alpha[k-1]
    Bc = np.zeros((4, 2))
    Bc[0, 1] = Ki
    Bc[1, 1] = 1.0  # alpha[k-1] <- alpha[k]
    Bc[3, 0] = 1.0  # theta[k-1] <- theta[k]
    Cc = -(u1 + np.array([0.0, 0.0, 0.0, -Ko * zc]))[None, :]
    Dc = -np.array([[Ko, Ki]])
    return Compensator(
        Ac=Ac,
        Bc=Bc,
        Cc=Cc,
        Dc=Dc,
        ts=pid.ts,
        controller=controller,
        estimator=None,
        discrete=True,
        delay=0,
        Ec=np.zeros(4),
        Cx=None,
        Dx=None,
        alpha_shift=np.array([0.0, 2.0 * math.pi, 2.0 * math.pi, 0.0]),
        states=("u1[k-1]", "alpha[k-1]", "alpha[k-2]", "theta[k-1]"),
        K=None,
        design=pid,
    )


def compensator(
    designs: Designs,
    controller: str,
    estimator_spec: EstimatorSpec | None = None,
    *,
    discrete: bool = False,
    delay: int | None = None,
    counts: int | None = None,
    noise_std: float = 0.0,
) -> Compensator:
    """The compensator of one stabiliser of ``designs``, from the measured angles to the voltage.

    Parameters
    ----------
    designs : Designs
        From :func:`rip_dash.design.design_all`.
    controller : str
        A stabiliser id of :data:`rip_dash.controllers.REGISTRY` (``'fsf'``, ``'lqr'``, ``'pid'``).
    estimator_spec : EstimatorSpec, optional
        The estimator of a state-feedback controller (required for one; not ``'true'``);
        ignored by the PID.
    discrete : bool
        State feedback: the discrete design at ``ts_fb`` with its delay states (as
        ``SimSpec.discrete``), else the continuous gain held at ``ts_fb``.
    delay : int, optional
        State feedback: samples of ``ts_fb`` from measuring to applying, which the
        compensator's delay states carry so that its estimator is driven by the voltage
        reaching the plant now. None: the discrete design's ``delay`` (``discrete``) or 0.
        The continuous gain ignores the delay states (zero gains on them); the discrete
        gain is made for its design's delay, and another is refused.
    counts : int, optional
        Encoder counts per revolution (the Kalman filter's quantisation noise); None: not
        quantised.
    noise_std : float
        Measurement-noise standard deviation per angle [rad] (the Kalman filter's).

    Returns
    -------
    Compensator
        At ``designs.spec.ts_fb`` for state feedback, at the PID's ``ts`` for the PID.

    Raises
    ------
    CompensatorError
        An unknown controller, state feedback without an estimator or with ``'true'``, or
        discrete gains the designs do not have.
    EstimatorError
        When the estimator cannot be designed (:func:`rip_dash.design.estimators.estimator`).
    """
    info = REGISTRY.get(controller)
    if info is None:
        raise CompensatorError(f"unknown controller {controller!r}; choose one of: {', '.join(REGISTRY)}")
    if info.law is Law.PID:
        return pid_compensator(getattr(designs, info.design), controller)
    if estimator_spec is None:
        raise CompensatorError(f"controller {controller!r} needs an estimator of its state from the angles")
    if estimator_spec.name == "true":
        raise CompensatorError(
            "the 'true' estimator is simulation-only: u = -K x needs the exact rates, which a rig "
            "does not measure; choose derivative, observer or kalman"
        )
    ts = designs.spec.ts_fb
    if discrete:
        if designs.discrete is None or info.discrete is None:
            raise CompensatorError(f"controller {controller!r} has no discrete design here: use design_all")
        K, made_for = getattr(designs.discrete, info.discrete).K, designs.discrete.delay
        if delay is not None and delay != made_for:
            raise CompensatorError(
                f"the discrete {controller} gain is made for {made_for} sample(s) of delay, not {delay}: "
                "redesign with that delay_samples"
            )
        delay = made_for
    else:
        delay = 0 if delay is None else delay
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY_SAMPLES:
            raise CompensatorError(
                f"delay must be a whole number of samples in [0, {MAX_DELAY_SAMPLES}], got {delay!r}"
            )
        K = np.concatenate([getattr(designs, info.design).K, np.zeros(delay)])
    est = estimator(
        estimator_spec,
        designs.A,
        designs.B,
        ts,
        closed_loop_poles_s(designs, controller),
        counts=counts,
        noise_std=noise_std,
    )
    return state_feedback_compensator(est, K, delay, controller=controller, discrete=discrete)
