"""A copy of rip_dash/sim/kernel.py before issue 16 ran every controller as one compensator (benchmarks only).

``benchmarks/bench_sim.py`` times it against the package's kernel in the same run, on the record
layout of that time (:data:`KERNEL_RECORD` below). Not part of the package, and not to be
imported by it.

The compiled closed loop: one numba kernel runs the plant, the sensors and the controller.

It integrates the nonlinear plant (:mod:`rip_dash.plant.model`) with classical RK4 under
sample-and-hold control, exactly as :mod:`rip_dash.sim.simulate` documents the loop; that module
fills the kernel's record and wraps its output. :mod:`rip_dash.sweeps.kernel` runs the same
function on many records, so a sweep's run is bitwise the single run.

Control structure (the paper's section III-B)
---------------------------------------------
* ``swing`` mode: energy swing-up (Astrom & Furuta, Automatica 36(2), 2000).
  The pendulum body's own energy, with the arm's motion included,
  ``E = 1/2 c al'^2 - b cos(al) th' al' + 1/2 m r^2 th'^2 + d (cos al - 1)``
  (0 upright at rest with the arm still, ``-2 d`` hanging at rest), is pumped
  towards ``E_r`` by the arm acceleration
  ``th''* = sat_amax(mu (E_r - E) sign(al' cos al)) - kc th - kd th'``; the last
  two terms keep the arm near ``theta = 0``. With the pendulum-only energy
  ``1/2 c al'^2 + d (cos al - 1)`` the moving arm carries part of the energy
  and the pendulum hovers short of the catch window (docs/model.md §8); the
  arm terms remove that bias (measured: 40 of 40 swing-ups caught, over both
  presets, both models, FSF and LQR, five starting states). ``sign(0) = +1``
  kicks the pendulum off its exact hanging equilibrium. The motor realises
  ``th''*`` through the inverse of the paper's eq. 22 servo model,
  ``V = (th''* + b_m th') / a_m``.
* ``balance`` mode: the chosen stabiliser's law (:class:`rip_dash.controllers.Law`: state
  feedback for FSF and LQR, or the discrete PID cascade), as the registry
  :data:`rip_dash.controllers.REGISTRY` declares it.
* the catch controller switches to ``balance`` when ``|alpha| < enter`` (5 deg)
  and back to ``swing`` (or ``off`` without swing-up) when ``|alpha| > exit``
  (25 deg), on ``alpha`` wrapped to ``(-pi, pi]`` (:func:`rip_dash.sim.angles.wrap`).

The whole loop is one numba-compiled kernel. Its constants travel in one
structured record, :data:`~rip_dash.sim.kernel_record.KERNEL_RECORD` (its contract, in
:mod:`rip_dash.sim.kernel_record`, which needs no numba), read by field name and filled by name
by :func:`rip_dash.sim.simulate.kernel_constants`; laws and modes are the IntEnums
:class:`rip_dash.controllers.Law` and :class:`Mode`. The loop is made of parts, each a
numba function inlined into it (:func:`measure`, :func:`catch`, the laws
:func:`state_feedback_law`, :func:`pid_law` and :func:`swing_law`, :func:`delay_line`,
:func:`integrate`), so each part reads on its own and the compiled loop is one function.
Nothing is allocated or looked up per step, and no step calls ``sin`` or ``cos``: ``sin``/``cos`` of alpha are
carried from step to step and to RK4's stages by exact angle-addition with
Taylor-series rotations (:func:`rip_dash.plant.model.rotate`), resynchronised with
``sin``/``cos`` every 256 samples.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rip_dash.controllers import Law
from rip_dash.design import MAX_DELAY_SAMPLES
from rip_dash.plant.model import FASTMATH, PlantCoefficients, rk4_step, stick_slip_step
from rip_dash.sim.angles import wrap
from rip_dash.sim.kernel_record import (
    CONTROLLERS,
    DIVERGENCE_RATE,
    MAX_CATCHES,
    MODE_BALANCE,
    MODE_NAMES,
    MODE_OFF,
    MODE_SWING,
    RESYNC_EVERY,
    VELOCITY_FILTER_WC,
    Mode,
    RecordPacker,
    Status,
    packer,
)

__all__ = [
    "CONTROLLERS",
    "DIVERGENCE_RATE",
    "KERNEL_RECORD",
    "MAX_CATCHES",
    "MODE_BALANCE",
    "MODE_NAMES",
    "MODE_OFF",
    "MODE_SWING",
    "RESYNC_EVERY",
    "VELOCITY_FILTER_WC",
    "Law",
    "Mode",
    "RecordPacker",
    "Status",
    "catch",
    "closed_loop",
    "delay_line",
    "diverged",
    "initial_mode",
    "integrate",
    "measure",
    "packer",
    "pid_law",
    "state_feedback_law",
    "swing_law",
]


#: The constants of one run, one named field each, as the compiled kernel reads them
#: (``cs.energy_gain``, never ``sw[0]``). :func:`kernel_constants` fills a record by field
#: name, so the order of this list is free: reordering it cannot change a run.
KERNEL_RECORD = np.dtype(
    [
        # the run
        ("n", np.int64),  # samples after the first: the run has n + 1
        ("dt", np.float64),  # sample period [s]
        ("substeps", np.int64),  # RK4 steps per sample
        ("model", np.int64),  # a rip_dash.plant.model.Model
        ("x0", np.float64, (4,)),  # initial state [rad, rad, rad/s, rad/s]
        # the plant (rip_dash.plant.model.PlantCoefficients) and amplifier
        ("a", np.float64),  # [kg m^2]
        ("b", np.float64),  # [kg m^2]
        ("c", np.float64),  # [kg m^2]
        ("d", np.float64),  # [N m]
        ("K1", np.float64),  # [N m/V]
        ("p", np.float64),  # [N m s/rad]
        ("m_r2", np.float64),  # m r^2, the pendulum mass's inertia about the arm axis [kg m^2]
        ("Vmax", np.float64),  # voltage limit [V]
        # the stabiliser
        ("law", np.int64),  # the balance law, a rip_dash.controllers.Law
        ("K", np.float64, (4,)),  # FSF or LQR gain, u = -K x [V/rad, V s/rad]
        ("pid_Ki", np.float64),  # C1(z) = Ki (z - za)(z - zb) / (z (z - 1)) on alpha
        ("pid_za_plus_zb", np.float64),
        ("pid_za_zb", np.float64),
        ("pid_Ko", np.float64),  # C2(z) = Ko (z - zc) / z on theta
        ("pid_zc", np.float64),
        ("pid_every", np.int64),  # samples per PID sample
        # the swing-up and catch (rip_dash.design.SwingUpDesign)
        ("swingup", np.bool_),
        ("energy_gain", np.float64),  # mu [1/(J s^2)]
        ("energy_target", np.float64),  # E_r [J]
        ("accel_max", np.float64),  # [rad/s^2]
        ("centring", np.float64),  # kc [1/s^2]
        ("centring_damping", np.float64),  # kd [1/s]
        ("a_m", np.float64),  # servo model, eq. 22 [rad/(s^2 V)]
        ("b_m", np.float64),  # [1/s]
        ("catch_enter", np.float64),  # [rad]
        ("catch_exit", np.float64),  # [rad]
        # disturbance and sensors
        ("impulse_sample", np.int64),  # sample of the tap, -1: none
        ("impulse", np.float64),  # the tap, a step in alpha_dot [rad/s]
        ("encoder_step", np.float64),  # angle quantum [rad], 0: not quantised
        # model effects (rip_dash.plant.params.PlantParams), last so the fields above keep their offsets
        ("Bp", np.float64),  # pendulum-pivot damping [N m s/rad]
        ("Tc", np.float64),  # arm Coulomb friction with stiction [N m], 0: none (model.stick_slip_step)
        # the loop as a rig runs it
        ("fb_every", np.int64),  # samples per FSF/LQR sample (ts_fb / dt)
        ("K_past", np.float64, (MAX_DELAY_SAMPLES,)),  # gains on the past commanded voltages
        ("n_past", np.int64),  # how many: u = -K x - K_past[:n] [u(k-n), ..., u(k-1)] (per fb sample)
        ("delay_steps", np.int64),  # samples from measuring to applying: V applied at k is made at k - this
    ],
    align=True,
)


# The parts of the loop. Each is inlined into closed_loop at numba's level
# (inline="always"), so the compiled loop is the one it was when these were written out in
# its body: the same operations on the same numbers, under the loop's fastmath flags (whose
# reassociation may order a sum differently: runs agree with that loop to 1e-12, the stored
# reference trajectories of tests/test_simulate.py).
# The noise and the catch times stay in the loop, not in the parts: those two arrays passed
# into a part added reference counting to every sample (measured: 14 % slower on the 10 s run).
_PART = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy", "inline": "always"}


@njit(**_PART)
def measure(k, th, al, thd, ald, n0, n1, noisy, qstep, beta, dt, thm_prev, alm_prev, vth, val):
    """The sensors at sample ``k``: noise, encoder quantisation and the velocity filter.

    ``n0, n1`` are the sample's noise on theta and alpha [rad], added when ``noisy``.
    Returns the measured angles ``thm, alm`` [rad], the rates the controller uses
    ``vth, val`` [rad/s] (the true rates unless quantised, then Quanser's filtered
    derivative, pole ``beta = exp(-wc dt)``) and the filter's memory ``thm_prev, alm_prev``.
    """
    thm, alm = th, al
    if noisy:
        thm += n0
        alm += n1
    if qstep > 0.0:
        thm = qstep * math.floor(thm / qstep + 0.5)
        alm = qstep * math.floor(alm / qstep + 0.5)
        if k > 0:
            vth = beta * vth + (1.0 - beta) * (thm - thm_prev) / dt
            val = beta * val + (1.0 - beta) * (alm - alm_prev) / dt
        thm_prev, alm_prev = thm, alm
    else:
        vth, val = thd, ald
    return thm, alm, vth, val, thm_prev, alm_prev


@njit(**_PART)
def initial_mode(law, al, swing, cin, cout):
    """The mode at the start: balance inside the catch window (the exit angle without swing-up)."""
    if law == Law.OFF:
        return Mode.OFF
    if abs(wrap(al)) < cout and not swing:
        return Mode.BALANCE
    if abs(wrap(al)) < cin:
        return Mode.BALANCE
    return Mode.SWING if swing else Mode.OFF


@njit(**_PART)
def catch(mode, alw, cin, cout, swing):
    """The catch state machine on the measured, wrapped alpha ``alw`` [rad].

    Balance is left beyond ``cout`` (for swing-up, or off without it) and entered within
    ``cin``. Returns ``(mode, caught)``: ``caught``, balance was entered at this sample (the
    loop times and counts the catch, and its laws start afresh).
    """
    if mode == Mode.BALANCE:
        if abs(alw) > cout:
            mode = Mode.SWING if swing else Mode.OFF
        return mode, False
    if abs(alw) < cin:
        return Mode.BALANCE, True
    return mode, False


@njit(**_PART)
def state_feedback_law(V, k, thm, alw, vth, val, K, Kpast, npast, hist, nhist, fb_every, fphase):
    """``u = -K x`` (and, discrete, ``-K_past [u(k-n), ..., u(k-1)]``) every ``fb_every`` samples.

    ``V`` is held between the law's samples; ``fphase`` counts samples since its last one.
    Returns ``(V, fphase)``.
    """
    if fphase == 0:
        V = -(K[0] * thm + K[1] * alw + K[2] * vth + K[3] * val)
        for j in range(npast):  # oldest first: u(k - npast), ..., u(k - 1) in fb samples
            V -= Kpast[j] * hist[(k - (npast - j) * fb_every) % nhist]
    fphase += 1
    if fphase == fb_every:
        fphase = 0
    return V, fphase


@njit(**_PART)
def pid_law(V, alw, thm, u1p, a1, a2, t1, phase, Ki, s1, p1, Ko, zc, pid_every):
    """The discrete PID cascade every ``pid_every`` samples, ``V`` held between them.

    ``C1(z) = Ki (z - za)(z - zb) / (z (z - 1))`` on alpha (``s1 = za + zb``,
    ``p1 = za zb``) and ``C2(z) = Ko (z - zc) / z`` on theta; memory ``u1_{k-1}``,
    ``alpha_{k-1}``, ``alpha_{k-2}``, ``theta_{k-1}``. Returns ``(V, u1p, a1, a2, t1, phase)``.
    """
    if phase == 0:
        u1 = u1p + Ki * (alw - s1 * a1 + p1 * a2)
        u2 = Ko * (thm - zc * t1)
        u1p, a2, a1, t1 = u1, a1, alw, thm
        V = -(u1 + u2)
    phase += 1
    if phase == pid_every:
        phase = 0
    return V, u1p, a1, a2, t1, phase


@njit(**_PART)
def swing_law(cal, thm, vth, val, c, b, mr2, d, mu, Er, amax, kc, kcd, a_m, b_m):
    """The energy swing-up's voltage [V] (module docstring), ``cal = cos(alpha)``."""
    E = 0.5 * c * val * val - b * cal * vth * val + 0.5 * mr2 * vth * vth + d * (cal - 1.0)
    sg = 1.0 if val * cal >= 0.0 else -1.0
    acc = mu * (Er - E) * sg
    acc = min(max(acc, -amax), amax) - kc * thm - kcd * vth
    return (acc + b_m * vth) / a_m


@njit(**_PART)
def delay_line(k, V, hist, nhist, delay):
    """Record the commanded ``V`` at sample ``k``; return the one applied, made ``delay`` samples ago.

    0 V (never written) while ``k < delay``; without delay or past-voltage gains, ``V`` itself.
    """
    if nhist > 1:
        hist[k % nhist] = V
        return hist[(k - delay) % nhist]
    return V


@njit(**_PART)
def integrate(mid, th, al, thd, ald, s_al, c_al, Va, h, nsub, pc, friction):
    """One sample period, ``nsub`` classical RK4 steps of ``h`` [s], the applied ``Va`` held.

    With ``friction`` (``Tc`` [N m]) Karnopp's stick/slip step; ``None``: none (numba prunes
    the branch, so a frictionless kernel has no switch). Returns the new
    ``(th, al, thd, ald, s_al, c_al)``.
    """
    for _ in range(nsub):
        if friction is None:
            dth, dal, s_al, c_al, thd, ald = rk4_step(mid, thd, ald, s_al, c_al, pc.K1 * Va, h, pc)
        else:
            dth, dal, s_al, c_al, thd, ald = stick_slip_step(mid, thd, ald, s_al, c_al, Va, h, pc, friction)
        th += dth
        al += dal
    return th, al, thd, ald, s_al, c_al


@njit(**_PART)
def diverged(thd, ald):
    """The rates are not finite or beyond :data:`DIVERGENCE_RATE`.

    An ``if`` returning True or False, not the value of the ``or``: that compiles to a
    branch instead of a ``select`` in the loop (2 % on the 10 s run).
    """
    if (
        not (math.isfinite(thd) and math.isfinite(ald))
        or abs(thd) > DIVERGENCE_RATE
        or abs(ald) > DIVERGENCE_RATE
    ):
        return True
    return False


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True)
def closed_loop(record, noise, X, U, M, catches, friction):
    """Integrate the closed loop described by ``record[0]`` (a :data:`KERNEL_RECORD`).

    ``noise`` (n + 1, 2) is added to the measured angles, or (1, 2): none. ``friction``
    is the record's ``Tc`` [N m] when it is > 0, else ``None``: numba compiles the kernel
    once per case and prunes the branch not taken, so a frictionless run pays nothing for
    the stick/slip switch (``rip_dash.plant.model.stick_slip_step``). Writes
    ``X, U, M`` (n + 1 rows) and ``catches``; returns (samples written, status, catches).
    The balance law is the record's ``law`` (a :class:`rip_dash.controllers.Law`).
    """
    cs = record[0]
    n, dt, nsub, mid = cs.n, cs.dt, cs.substeps, cs.model
    pc = PlantCoefficients(a=cs.a, b=cs.b, c=cs.c, d=cs.d, K1=cs.K1, p=cs.p, Bp=cs.Bp)
    b, c, d, mr2, vmax = cs.b, cs.c, cs.d, cs.m_r2, cs.Vmax
    law = cs.law
    K = cs.K  # u = -K x
    Ki, s1, p1, Ko, zc, pid_every = (
        cs.pid_Ki, cs.pid_za_plus_zb, cs.pid_za_zb, cs.pid_Ko, cs.pid_zc, cs.pid_every,
    )  # fmt: skip
    swing = cs.swingup
    mu, Er, amax, kc, kcd = cs.energy_gain, cs.energy_target, cs.accel_max, cs.centring, cs.centring_damping
    a_m, b_m, cin, cout = cs.a_m, cs.b_m, cs.catch_enter, cs.catch_exit
    imp_k, imp, qstep = cs.impulse_sample, cs.impulse, cs.encoder_step
    fb_every, Kpast, npast, delay = cs.fb_every, cs.K_past, cs.n_past, cs.delay_steps
    # commanded voltages of the last nhist samples, a ring indexed by k % nhist: the delay
    # line (applied at k: made at k - delay) and the augmented law's past inputs
    nhist = max(delay, npast * fb_every) + 1
    hist = np.zeros(nhist)
    fphase = 0  # samples since the last FSF/LQR sample
    th, al, thd, ald = cs.x0[0], cs.x0[1], cs.x0[2], cs.x0[3]
    h = dt / nsub
    beta = math.exp(-VELOCITY_FILTER_WC * dt)
    thm_prev, alm_prev = th, al  # measurement memory
    vth, val = thd, ald
    # PID memory u1_{k-1}, alpha_{k-1}, alpha_{k-2}, theta_{k-1}: zero when the PID starts,
    # as a discrete transfer function switched on from rest; phase counts samples
    u1p, a1, a2, t1 = 0.0, 0.0, 0.0, 0.0
    phase = 0
    V = 0.0
    ncatch = 0
    mode = initial_mode(law, al, swing, cin, cout)
    noisy = noise.shape[0] > 1
    clean = not noisy and qstep == 0.0  # the controller sees the true state
    s_al, c_al = math.sin(al), math.cos(al)
    for k in range(n + 1):
        if k == imp_k:
            ald += imp
        if k % RESYNC_EVERY == 0 or k == imp_k:
            s_al, c_al = math.sin(al), math.cos(al)  # else carried by `rotate` from the last step
        n0 = n1 = 0.0  # the sample's noise, read here (arrays stay out of the parts)
        if noisy:
            n0, n1 = noise[k, 0], noise[k, 1]
        thm, alm, vth, val, thm_prev, alm_prev = measure(
            k, th, al, thd, ald, n0, n1, noisy, qstep, beta, dt, thm_prev, alm_prev, vth, val
        )
        alw = wrap(alm)
        if law != Law.OFF:
            mode, caught = catch(mode, alw, cin, cout, swing)
            if caught:  # the laws start afresh
                if ncatch < catches.size:
                    catches[ncatch] = k * dt
                ncatch += 1
                u1p, a1, a2, t1 = 0.0, 0.0, 0.0, 0.0
                phase = 0
                fphase = 0
        if mode == Mode.BALANCE:
            if law == Law.PID:
                V, u1p, a1, a2, t1, phase = pid_law(
                    V, alw, thm, u1p, a1, a2, t1, phase, Ki, s1, p1, Ko, zc, pid_every
                )
            else:  # Law.STATE_FEEDBACK
                V, fphase = state_feedback_law(
                    V, k, thm, alw, vth, val, K, Kpast, npast, hist, nhist, fb_every, fphase
                )
        elif mode == Mode.SWING:
            cal = c_al if clean else math.cos(alw)
            V = swing_law(cal, thm, vth, val, c, b, mr2, d, mu, Er, amax, kc, kcd, a_m, b_m)
        else:
            V = 0.0
        V = min(max(V, -vmax), vmax)
        Va = delay_line(k, V, hist, nhist, delay)  # applied
        X[k, 0], X[k, 1], X[k, 2], X[k, 3] = th, al, thd, ald
        U[k] = Va
        M[k] = mode
        if k == n:
            break
        th, al, thd, ald, s_al, c_al = integrate(mid, th, al, thd, ald, s_al, c_al, Va, h, nsub, pc, friction)
        if diverged(thd, ald):
            return k + 1, Status.DIVERGED, ncatch
    return n + 1, Status.OK, ncatch
