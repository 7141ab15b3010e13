"""Equations of motion of the rotary inverted pendulum (Furuta pendulum).

State ``x = [theta, alpha, theta_dot, alpha_dot]`` (rad, rad, rad/s, rad/s):
``theta`` is the arm angle, ``alpha`` the pendulum angle, 0 upright and
``+-pi`` hanging. Input ``V`` is the motor voltage [V]. Coefficients (all
derived in :class:`rip_dash.plant.params.PlantParams`; ``lp`` is the pivot to the pendulum's
centre of mass and ``Jp`` its inertia about it, ``L/2`` and ``m L^2/12`` for the
paper's uniform rod)::

    a = Jeq + m r^2      b = m lp r         c = Jp + m lp^2    d = m g lp
    K1 = eta Kt Kg / Rm  K2 = eta Kt Km Kg^2 / Rm   p = Beq + K2

``Bp`` is the viscous damping at the pendulum pivot (the torque ``-Bp al'`` on the
pendulum equation) and ``Tc`` the arm's Coulomb friction with stiction, handled by
:func:`stick_slip_step` (docs/model.md §3.1).

Two models
----------
``paper``
    Kumar & Rao, eq. 18-19 with their typos mended (docs/model.md §2)::

        a th'' - b cos(al) al'' + b sin(al) al'^2 = K1 V - p th'
        c al'' - b cos(al) th'' - d sin(al)        = -Bp al'

``full``
    The complete Furuta dynamics (Cazzolato & Prime, J. Control Sci. Eng. 2011,
    art. 528341), which keeps the pendulum's inertia about the vertical axis,
    ``c sin^2(al)`` (a slender pendulum: its inertia about its own long axis is
    neglected, docs/model.md §3)::

        (a + c sin^2 al) th'' - b cos(al) al'' + b sin(al) al'^2
            + 2 c sin(al) cos(al) al' th'          = K1 V - p th'
        c al'' - b cos(al) th'' - c sin(al) cos(al) th'^2 - d sin(al) = -Bp al'

Both share the linearisation at upright (the paper's A, B, section II, with the
``Bp`` terms), and with ``Beq = eta = Bp = Tc = 0`` and ``V = 0`` each conserves
``E = T + d cos(al)``.

The right-hand side is written once, as a scalar function compiled by numba,
and serves the simulator kernel, the tests and any SciPy integrator alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from rip_dash.errors import RipDashError
from rip_dash.numba_start import njit
from rip_dash.plant.kinds import MODELS, Model  # re-exported: the ids need no numba
from rip_dash.plant.linearization import linearize  # re-exported; it lives apart because it needs no numba
from rip_dash.plant.params import PlantParams

__all__ = [
    "MODELS",
    "Model",
    "ModelError",
    "PlantCoefficients",
    "accelerations",
    "accelerations_sc",
    "accelerations_tau",
    "energy",
    "linearize",
    "model_id",
    "rhs",
    "rk4_step",
    "stick_slip_step",
]

#: LLVM fast-math flags for the compiled kernels: reassociation and contraction
#: (FMA), but not "no NaN / no Inf", so a diverging run is still detected.
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}


class PlantCoefficients(NamedTuple):
    """The coefficients of the equations of motion, by name (module docstring).

    A named tuple, so the compiled kernels read ``pc.K1`` rather than the fifth
    of six positional numbers.
    """

    a: float  # Jeq + m r^2 [kg m^2]
    b: float  # m lp r [kg m^2]
    c: float  # Jp + m lp^2 [kg m^2]
    d: float  # m g lp [N m]
    K1: float  # eta Kt Kg / Rm [N m/V]
    p: float  # Beq + K2 [N m s/rad]
    Bp: float  # pendulum-pivot damping [N m s/rad]

    @classmethod
    def of(cls, params: PlantParams) -> PlantCoefficients:
        """The coefficients of a plant (its ``Tc`` travels apart, to :func:`stick_slip_step`)."""
        return cls(a=params.a, b=params.b, c=params.c, d=params.d, K1=params.K1, p=params.p, Bp=params.Bp)


class ModelError(RipDashError):
    """An unknown model name."""


def model_id(model: str) -> Model:
    """The :class:`Model` of a model name, for the compiled kernels."""
    try:
        return Model(MODELS.index(model))
    except ValueError:
        raise ModelError(f"unknown model {model!r}; choose one of: {', '.join(MODELS)}") from None


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def accelerations_tau(mid, s, co, thd, ald, tau, pc):
    """Arm and pendulum angular accelerations ``(th'', al'')`` [rad/s^2] under an arm torque.

    Solves the 2x2 mass-matrix system of model ``mid`` (a :class:`Model`) with the
    :class:`PlantCoefficients` ``pc`` by Cramer's rule, given ``s = sin(alpha)``,
    ``co = cos(alpha)`` and ``tau`` [N m], every external torque on the arm but its
    viscous damping (the motor's ``K1 V``, plus any Coulomb friction). ``theta`` itself
    does not appear (the arm angle is cyclic).
    """
    a, b, c, d = pc.a, pc.b, pc.c, pc.d
    f1 = tau - pc.p * thd - b * s * ald * ald
    f2 = d * s - pc.Bp * ald
    m11 = a
    if mid == Model.FULL:
        sc = s * co
        m11 = a + c * s * s
        f1 -= 2.0 * c * sc * ald * thd
        f2 += c * sc * thd * thd
    m12 = b * co  # the mass matrix is [[m11, -m12], [-m12, c]]
    inv_det = 1.0 / (m11 * c - m12 * m12)
    return (c * f1 + m12 * f2) * inv_det, (m12 * f1 + m11 * f2) * inv_det


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def accelerations_sc(mid, s, co, thd, ald, V, pc):
    """Arm and pendulum angular accelerations ``(th'', al'')`` [rad/s^2] at the voltage ``V``.

    :func:`accelerations_tau` with the motor torque ``K1 V`` alone (no Coulomb friction).
    """
    return accelerations_tau(mid, s, co, thd, ald, pc.K1 * V, pc)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def accelerations(mid, al, thd, ald, V, pc):
    """:func:`accelerations_sc` at the pendulum angle ``al`` [rad]."""
    return accelerations_sc(mid, math.sin(al), math.cos(al), thd, ald, V, pc)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def rotate(s, co, delta):
    """``(sin(al + delta), cos(al + delta))`` from ``s = sin(al)``, ``co = cos(al)``.

    For ``|delta| <= 0.05`` rad the Taylor series of ``sin(delta)`` to delta^7 and
    ``cos(delta)`` to delta^8 are exact to 6e-18, below double rounding; larger
    steps fall back to ``sin``/``cos``. The simulator uses it for RK4's stages and
    to carry ``sin``/``cos`` of alpha from step to step, so a step needs no
    trigonometric call at all.
    """
    if abs(delta) > 0.05:
        al = math.atan2(s, co) + delta
        return math.sin(al), math.cos(al)
    d2 = delta * delta
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
    return s * cd + co * sd, co * cd - s * sd


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def rk4_step(mid, thd, ald, s0, c0, tau, h, pc):
    """One classical RK4 step of length ``h`` [s] with the arm torque ``tau`` [N m] held.

    ``s0, c0`` are ``sin``/``cos`` of alpha at the start; the stages get theirs by
    :func:`rotate`, so the step calls no trigonometric function.

    Returns
    -------
    (dth, dal, s1, c1, thd1, ald1)
        The increments of ``theta`` and ``alpha`` [rad], ``sin``/``cos`` of the new
        alpha, and the new rates [rad/s].
    """
    k1t, k1a = accelerations_tau(mid, s0, c0, thd, ald, tau, pc)
    s2, c2 = rotate(s0, c0, 0.5 * h * ald)
    thd2, ald2 = thd + 0.5 * h * k1t, ald + 0.5 * h * k1a
    k2t, k2a = accelerations_tau(mid, s2, c2, thd2, ald2, tau, pc)
    s3, c3 = rotate(s0, c0, 0.5 * h * ald2)
    thd3, ald3 = thd + 0.5 * h * k2t, ald + 0.5 * h * k2a
    k3t, k3a = accelerations_tau(mid, s3, c3, thd3, ald3, tau, pc)
    s4, c4 = rotate(s0, c0, h * ald3)
    thd4, ald4 = thd + h * k3t, ald + h * k3a
    k4t, k4a = accelerations_tau(mid, s4, c4, thd4, ald4, tau, pc)
    dth = h / 6.0 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4)
    dal = h / 6.0 * (ald + 2.0 * ald2 + 2.0 * ald3 + ald4)
    s1, c1 = rotate(s0, c0, dal)
    thd1 = thd + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
    ald1 = ald + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
    return dth, dal, s1, c1, thd1, ald1


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _pendulum_on_held_arm(s, ald, pc):
    """``al''`` [rad/s^2] with the arm held still (``th' = th'' = 0``), either model."""
    return (pc.d * s - pc.Bp * ald) / pc.c


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def holding_torque(s, co, ald, V, pc):
    """The torque [N m] friction must cancel to hold the arm still, at ``th' = 0``.

    With ``th' = th'' = 0`` the pendulum moves as on a fixed pivot
    (``c al'' = d sin al - Bp al'``, both models) and the arm equation leaves
    ``tau_hold = K1 V + b cos(al) al'' - b sin(al) al'^2``: the motor's torque and the
    pendulum's reaction on the arm. The arm sticks while ``|tau_hold| <= Tc``.
    """
    aldd = _pendulum_on_held_arm(s, ald, pc)
    return pc.K1 * V + pc.b * co * aldd - pc.b * s * ald * ald


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def stick_slip_step(mid, thd, ald, s0, c0, V, h, pc, Tc):
    """One RK4 step of length ``h`` [s] with Coulomb friction and stiction ``Tc`` [N m] on the arm.

    A Karnopp (1985) stick/slip switch, evaluated once per step (docs/model.md §3.1):

    * **stick**: the arm is at rest (``th' == 0``) and the torque that would have to be
      held, :func:`holding_torque`, is at most ``Tc``: the arm stays still
      (``th' = th'' = 0`` through the step, exactly) and only the pendulum moves, on a
      fixed pivot;
    * **slip**: otherwise the friction ``-Tc sigma`` is held through the step, with
      ``sigma`` the sign of ``th'`` (or, breaking away from rest, of the holding torque);
    * **stop**: if a slipping step ends with ``th'`` against ``sigma`` (the rate crossed
      zero inside the step), ``th'`` is set to exactly 0, so the next step tests stick.

    A stopping arm so comes to rest within one step and then stays at rest, without
    chatter and at any step size; breaking away happens at the first step at whose start
    the holding torque exceeds ``Tc``.

    Returns
    -------
    (dth, dal, s1, c1, thd1, ald1)
        As :func:`rk4_step`.
    """
    if thd == 0.0:
        tau_hold = holding_torque(s0, c0, ald, V, pc)
        if abs(tau_hold) <= Tc:  # stick: RK4 on the pendulum alone
            k1 = _pendulum_on_held_arm(s0, ald, pc)
            s2 = rotate(s0, c0, 0.5 * h * ald)[0]
            ald2 = ald + 0.5 * h * k1
            k2 = _pendulum_on_held_arm(s2, ald2, pc)
            s3 = rotate(s0, c0, 0.5 * h * ald2)[0]
            ald3 = ald + 0.5 * h * k2
            k3 = _pendulum_on_held_arm(s3, ald3, pc)
            s4 = rotate(s0, c0, h * ald3)[0]
            ald4 = ald + h * k3
            k4 = _pendulum_on_held_arm(s4, ald4, pc)
            dal = h / 6.0 * (ald + 2.0 * ald2 + 2.0 * ald3 + ald4)
            s1, c1 = rotate(s0, c0, dal)
            return 0.0, dal, s1, c1, 0.0, ald + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        sigma = 1.0 if tau_hold > 0.0 else -1.0
    else:
        sigma = 1.0 if thd > 0.0 else -1.0
    dth, dal, s1, c1, thd1, ald1 = rk4_step(mid, thd, ald, s0, c0, pc.K1 * V - Tc * sigma, h, pc)
    if thd1 * sigma < 0.0:  # friction stopped the arm inside the step: stop exactly
        thd1 = 0.0
    return dth, dal, s1, c1, thd1, ald1


def rhs(params: PlantParams, model: str = "paper") -> Callable[[float, np.ndarray, float], np.ndarray]:
    """State derivative ``f(t, x, V)`` of a model, for SciPy or a Jacobian.

    Parameters
    ----------
    params : PlantParams
        Plant.
    model : {'paper', 'full'}
        Which nonlinear model.

    Returns
    -------
    callable
        ``f(t, x, V) -> x_dot`` with ``x`` of shape (4,) and ``V`` in volts.

    The Coulomb friction ``Tc`` is not in it: stick/slip is a switch, not a smooth
    right-hand side, and lives in :func:`stick_slip_step` (the simulator's step).
    """
    mid = int(model_id(model))
    pc = PlantCoefficients.of(params)

    def f(t: float, x: np.ndarray, V: float) -> np.ndarray:
        thdd, aldd = accelerations(mid, x[1], x[2], x[3], V, pc)
        return np.array([x[2], x[3], thdd, aldd])

    return f


def energy(params: PlantParams, x: np.ndarray, model: str = "paper") -> np.ndarray:
    """Total mechanical energy ``E = T + d cos(alpha)`` [J] of states ``x``.

    ``x`` may be one state (4,) or a trajectory (N, 4), else :class:`ModelError`. The kinetic energy is
    ``T = 1/2 a th'^2 - b cos(al) th' al' + 1/2 c al'^2`` for ``paper`` and
    has ``a + c sin^2(al)`` in place of ``a`` for ``full``.
    """
    model_id(model)
    try:
        x = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ModelError("x must be states of 4 numbers [theta, alpha, theta_dot, alpha_dot]") from None
    if x.ndim not in (1, 2) or x.shape[-1] != 4:
        raise ModelError(f"x must be one state (4,) or a trajectory (N, 4), got shape {x.shape}")
    al, thd, ald = x[..., 1], x[..., 2], x[..., 3]
    a, b, c, d = params.a, params.b, params.c, params.d
    a_eff = a + c * np.sin(al) ** 2 if model == "full" else a
    T = 0.5 * a_eff * thd**2 - b * np.cos(al) * thd * ald + 0.5 * c * ald**2
    return T + d * np.cos(al)
