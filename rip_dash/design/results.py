"""The designs' results: immutable records of gains, poles and analysis data.

* :class:`StateFeedback` -- a gain ``u = -K x`` and its closed-loop poles (FSF, LQR and
  their discrete versions);
* :class:`SwingUpDesign` -- the paper's PD position loop (eq. 21-23) and the energy
  swing-up's constants;
* :class:`PIDDesign` -- the section-C discrete cascade with its root locus and Bode data;
* :class:`DiscreteDesigns` -- the FSF and LQR at the rig's sample period, with delay;
* :class:`Designs` -- all of them for one plant and one :class:`DesignSpec`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rip_dash.design.spec import DesignSpec
from rip_dash.plant.params import PlantParams

MARGINAL_TOL = 1e-9  # |z| within this of 1 counts as on the unit circle


@dataclass(frozen=True, slots=True)
class StateFeedback:
    """A state-feedback gain ``u = -K x`` and the poles of ``A - B K``."""

    K: np.ndarray  # shape (4,) [V/rad, V/rad, V s/rad, V s/rad]
    poles: np.ndarray  # closed-loop eigenvalues [1/s], sorted
    requested: np.ndarray | None = None  # poles asked for (FSF only)


@dataclass(frozen=True, slots=True)
class SwingUpDesign:
    """The paper's PD position loop plus the energy swing-up constants."""

    Kp: float  # [V/rad]
    Kd: float  # [V s/rad]
    wn: float  # [rad/s]
    a_m: float  # eq. 22 [rad/(s^2 V)]
    b_m: float  # eq. 22 [1/s]
    poles: np.ndarray  # of s^2 + (Kd a_m + b_m) s + Kp a_m
    energy_gain: float
    energy_target: float
    accel_max: float
    centring: float
    centring_damping: float
    catch_enter: float  # [rad]
    catch_exit: float  # [rad]


@dataclass(frozen=True, slots=True)
class PIDDesign:
    """The section-C discrete cascade and its analysis data."""

    ts: float
    Ki: float
    za: float
    zb: float
    Ko: float
    zc: float
    Ad: np.ndarray  # ZOH plant (4, 4)
    Bd: np.ndarray  # (4, 1)
    G_alpha: tuple[np.ndarray, np.ndarray]  # alpha/V (num, den) in z, z = 1 pair cancelled
    G_theta: tuple[np.ndarray, np.ndarray]  # theta/V (num, den) in z
    closed_loop_poles: np.ndarray  # eigenvalues in z of the 8-state loop, by |z| descending
    locus_gains: np.ndarray  # inner-loop gains k, shape (n,)
    locus_poles: np.ndarray  # closed inner-loop poles for each k, shape (n, deg)
    inner_poles: np.ndarray  # the inner loop's poles at k = Ki
    bode_omega: np.ndarray  # [rad/s]
    bode_mag_db: np.ndarray  # outer loop |L| [dB]
    bode_phase_deg: np.ndarray  # outer loop arg L [deg], unwrapped
    gain_margin_db: float  # nan when the phase never crosses -180 deg
    phase_margin_deg: float  # nan when |L| never crosses 0 dB
    w_gain_cross: float
    w_phase_cross: float

    @property
    def stability(self) -> str:
        """``'stable'`` (every pole inside the unit circle), ``'marginal'`` (the largest
        on it, within 1e-9: the paper's PID, whose pole at z = 1 lets theta drift) or
        ``'unstable'``."""
        rho = float(np.max(np.abs(self.closed_loop_poles)))
        if rho < 1.0 - MARGINAL_TOL:
            return "stable"
        return "marginal" if rho <= 1.0 + MARGINAL_TOL else "unstable"

    @property
    def stable(self) -> bool:
        """True unless a closed-loop pole lies outside the unit circle (by more than 1e-9)."""
        return self.stability != "unstable"


@dataclass(frozen=True, slots=True)
class DiscreteDesigns:
    """The FSF and LQR designed in discrete time at ``ts``, for ``delay`` samples of delay.

    The design model is ``x_a[k+1] = Ad x_a[k] + Bd u[k]`` of :func:`c2d_delay`, with the
    state ``x_a = [theta, alpha, theta_dot, alpha_dot, u[k-d], ..., u[k-1]]`` (``d = delay``;
    the voltages already commanded and not yet applied, oldest first). The gains ``K`` have
    ``4 + delay`` entries, ``u[k] = -K x_a[k]``: the first four act on the state measured
    at sample ``k`` [V/rad, V/rad, V s/rad, V s/rad], the rest on those past voltages [V/V].
    ``poles`` are the eigenvalues of ``Ad - Bd K`` in z.
    """

    ts: float  # [s]
    delay: int  # samples
    Ad: np.ndarray  # (4 + delay, 4 + delay)
    Bd: np.ndarray  # (4 + delay, 1)
    fsf: StateFeedback
    lqr: StateFeedback


@dataclass(frozen=True, slots=True)
class Designs:
    """All designs for one plant and one :class:`DesignSpec`."""

    params: PlantParams
    spec: DesignSpec
    A: np.ndarray
    B: np.ndarray
    fsf: StateFeedback
    lqr: StateFeedback
    swingup: SwingUpDesign
    pid: PIDDesign
    discrete: DiscreteDesigns | None = None  # the FSF and LQR at spec.ts_fb (design_all fills it)
