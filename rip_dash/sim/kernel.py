"""The compiled closed loop: one numba kernel runs the plant, the sensors and the controller.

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
  (25 deg), on ``alpha`` wrapped to ``(-pi, pi]`` (:func:`rip_dash.sim.angles.wrap`). A law run
  as one compensator in every mode (``comp_catch``: FSF/LQR on an estimator, the PID with
  swing-up) checks it at the compensator's own samples only, every ``ts_fb`` (the PID's
  ``ts``), as its firmware does.
* the PID with swing-up runs as its exported firmware does (``Comp.ALWAYS`` with
  ``comp_catch``): one compensator, a filtered derivative (for the swing-up's rates) then the
  cascade, at the PID's period in every mode, ``V`` held between its samples; the catch runs at
  those samples only and zeroes the states ``comp_reset`` marks (the cascade's memory, not the
  filter). So the C in the loop gives this kernel's trajectory bit for bit.

The whole loop is one numba-compiled kernel. Its constants travel in one
structured record, :data:`~rip_dash.sim.kernel_record.KERNEL_RECORD` (its contract, in
:mod:`rip_dash.sim.kernel_record`, which needs no numba), read by field name and filled by name
by :func:`rip_dash.sim.kernel_constants.kernel_constants`; laws and modes are the IntEnums
:class:`rip_dash.controllers.Law` and :class:`Mode`. The loop is made of parts, each a
numba function inlined into it (:func:`measure`, :func:`catch`, the laws
:func:`state_feedback_law`, :func:`pid_law` and :func:`swing_law`, the compensator's
:func:`compensated`, :func:`delay_line`), so each part reads on its own and the compiled
loop is one function, in IEEE arithmetic: its controller is the exported firmware's, sum for
sum. The plant too runs without fast-math (the model's ``FASTMATH`` flags are its own
functions' when compiled alone; inlined, they take the loop's), so the software-in-the-loop
plant, which calls :func:`integrate`, is this one by construction.
Nothing is allocated or looked up per step, and no step calls ``sin`` or ``cos``: ``sin``/``cos`` of alpha are
carried from step to step and to RK4's stages by exact angle-addition with
Taylor-series rotations (:func:`rip_dash.plant.model.rotate`), resynchronised with
``sin``/``cos`` every 256 samples.
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash.controllers import Law
from rip_dash.numba_start import njit
from rip_dash.plant.model import PlantCoefficients, rk4_step, stick_slip_step
from rip_dash.sim.angles import TURN, wrap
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
    RESYNC_EVERY,
    VELOCITY_FILTER_WC,
    Comp,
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
    "MAX_COMP_STATES",
    "MODE_BALANCE",
    "MODE_NAMES",
    "MODE_OFF",
    "MODE_SWING",
    "RESYNC_EVERY",
    "VELOCITY_FILTER_WC",
    "Comp",
    "Law",
    "Mode",
    "RecordPacker",
    "Status",
    "catch",
    "closed_loop",
    "compensated",
    "compensator_output",
    "compensator_sums",
    "compensator_update",
    "delay_line",
    "diverged",
    "filtered_rate",
    "follow_turns",
    "initial_mode",
    "integrate",
    "measure",
    "packer",
    "pid_law",
    "restart",
    "state_feedback_law",
    "swing_law",
    "wrap_turns",
]


# The parts of the loop. Each is inlined into closed_loop at numba's level
# (inline="always"), so the compiled loop is the one it was when these were written out in
# its body, under the loop's flags: IEEE arithmetic, no fast-math (no reassociation, no FMA),
# so the controller's sums are the exported firmware's, in its order
# (rip_dash.firmware.reference), and the C in the loop gives `simulate`'s trajectory bit for
# bit. The plant as well: measured on benchmarks/bench_sim.py, the IEEE plant inlined costs no
# more than the fast-math one (and a fast-math plant called out of line cost 7 % more).
# The noise and the catch times stay in the loop, not in the parts: those two arrays passed
# into a part added reference counting to every sample (measured: 14 % slower on the 10 s run).
_PART = {"cache": True, "fastmath": False, "error_model": "numpy", "inline": "always"}


@njit(**_PART)
def measure(k, th, al, thd, ald, n0, n1, noisy, qstep, beta, dt, thm_prev, alm_prev, vth, val, filt=None):
    """The sensors at sample ``k``: noise, encoder quantisation and the velocity filter.

    ``n0, n1`` are the sample's noise on theta and alpha [rad], added when ``noisy``.
    Returns the measured angles ``thm, alm`` [rad], the rates ``vth, val`` [rad/s] (the true
    rates, or with ``filt`` Quanser's filtered derivative of the measured angles, pole
    ``beta = exp(-wc dt)``; ``filt`` None: when quantised) and the filter's memory
    ``thm_prev, alm_prev``.
    """
    thm, alm = th, al
    if noisy:
        thm += n0
        alm += n1
    if qstep > 0.0:
        thm = qstep * math.floor(thm / qstep + 0.5)
        alm = qstep * math.floor(alm / qstep + 0.5)
    if filt is None:
        filt = qstep > 0.0
    if filt:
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
def compensator_sums(x, xn, m, A, B, C, D, RC, RD, y0, y1):
    """:func:`compensator_output` over ``m`` states, ``m`` a constant where it is inlined (4 or
    :data:`MAX_COMP_STATES`) so the compiler unrolls the sums: the states beyond the
    compensator's are zeros with zero gains, and adding ``0 * 0`` leaves a sum's bits alone."""
    u = r0 = r1 = 0.0
    for g in range(0, m, 4):  # rows g..g+3, side by side (padded rows are zeros, never read back)
        s0 = s1 = s2 = s3 = 0.0
        for j in range(m):
            xj = x[j]
            if g == 0:
                u += C[j] * xj
                r0 += RC[0, j] * xj
                r1 += RC[1, j] * xj
            s0 += A[g, j] * xj
            s1 += A[g + 1, j] * xj
            s2 += A[g + 2, j] * xj
            s3 += A[g + 3, j] * xj
        s0 += B[g, 0] * y0
        s1 += B[g + 1, 0] * y0
        s2 += B[g + 2, 0] * y0
        s3 += B[g + 3, 0] * y0
        s0 += B[g, 1] * y1
        s1 += B[g + 1, 1] * y1
        s2 += B[g + 2, 1] * y1
        s3 += B[g + 3, 1] * y1
        xn[g], xn[g + 1], xn[g + 2], xn[g + 3] = s0, s1, s2, s3
    u += D[0] * y0
    u += D[1] * y1
    r0 += RD[0, 0] * y0
    r0 += RD[0, 1] * y1
    r1 += RD[1, 0] * y0
    r1 += RD[1, 1] * y1
    return u, r0, r1


@njit(**_PART)
def compensator_output(x, xn, n, A, B, C, D, RC, RD, y0, y1):
    """``u = C x + D y`` [V], the estimated rates ``RC x + RD y`` [rad/s], and ``xn = A x + B y``.

    ``x`` the compensator's state (the first ``n`` entries used, the others 0; the record's
    matrices are padded with zeros to :data:`MAX_COMP_STATES`), ``y = [y0, y1]`` the measured
    angles [rad]; ``xn`` (scratch) receives the update's sums before ``E v``
    (:func:`compensator_update`). Each sum in the firmware's order
    (:mod:`rip_dash.firmware.reference`: from 0, over the states, then the two measurements),
    so the exported C and the kernel give the same bits. Without fast-math each sum is a
    chain: the rows run side by side in one pass, so the chains overlap.
    Returns ``(u, rate_theta, rate_alpha)``.
    """
    if n <= 4:
        return compensator_sums(x, xn, 4, A, B, C, D, RC, RD, y0, y1)
    return compensator_sums(x, xn, MAX_COMP_STATES, A, B, C, D, RC, RD, y0, y1)


@njit(**_PART)
def compensator_update(x, xn, n, E, v):
    """``x <- (A x + B y) + E v`` in place, ``xn`` holding ``A x + B y`` (:func:`compensator_output`)
    and ``v`` the saturated voltage commanded [V].

    ``A, B`` are the firmware's (the compensator's own output unfolded, ``Ac - E Cc``,
    ``Bc - E Dc``: :func:`rip_dash.sim.kernel_constants.kernel_constants`), so this is its update.
    """
    for i in range(n):
        x[i] = xn[i] + E[i] * v


@njit(**_PART)
def filtered_rate(v, y, y_prev, beta, g):
    """The filtered derivative's next rate ``beta v + g (y - y_prev)`` [rad/s], summed as the
    firmware's derivative filter is (its ``Ce, De`` rows ``[-g, beta]``, ``[g]``)."""
    return (-g * y_prev + beta * v) + g * y


@njit(**_PART)
def wrap_turns(a):
    """``a`` [rad] wrapped to ``(-pi, pi]`` (:func:`rip_dash.sim.angles.wrap`'s bits) and its whole
    turns ``m`` (a float), ``wrapped = a + 2 pi m``: the firmware's ``measure``."""
    if -math.pi < a <= math.pi:
        return a, 0.0
    m = float(math.floor((math.pi - a) / TURN))
    return a + TURN * m, m


@njit(**_PART)
def follow_turns(cs, xc, turns_last, turns):
    """Alpha's wrap moved by ``turns - turns_last`` whole turns: the compensator's state (and the
    swing filter's alpha) follows by ``comp_shift * 2 pi`` a turn, as the firmware's ``wrap_gain``.
    Returns the new ``turns_last``."""
    shift = TURN * (turns - turns_last)
    for i in range(cs.comp_n):
        xc[i] = xc[i] + cs.comp_shift[i] * shift
    f = MAX_COMP_STATES
    xc[f + 1] = xc[f + 1] + shift
    return turns


@njit(**_PART)
def restart(cs, xc, cphase, turns_last, turns):
    """At a catch: the PID's compensator starts afresh from rest (a transfer function switched on);
    a compensator run always in the firmware's form (``comp_catch``: the PID with swing-up, state
    feedback on an estimator) follows a wrap first, as the firmware does (its ``measure`` comes
    before its catch), and zeroes the states ``comp_reset`` marks (none of an estimator's); then
    an estimator whose swing-up read the filtered derivative (``swing_on_filter``) starts from
    the filter's last estimate (:func:`compensated`). Returns ``(cphase, turns_last)``.
    """
    if cs.comp == Comp.BALANCE:
        for i in range(cs.comp_n):
            xc[i] = 0.0
        return 0, turns
    if cs.comp == Comp.ALWAYS and cs.comp_catch:
        if turns != turns_last:
            turns_last = follow_turns(cs, xc, turns_last, turns)
        for i in range(cs.comp_n):
            if cs.comp_reset[i] != 0.0:
                xc[i] = 0.0
    if cs.comp == Comp.ALWAYS and cs.swing_on_filter:
        f = MAX_COMP_STATES
        xc[0], xc[1], xc[2], xc[3] = xc[f], xc[f + 1], xc[f + 2], xc[f + 3]
    return cphase, turns_last


@njit(**_PART)
def compensated(cs, k, mode, V, xc, xn, cphase, turns_last, thm, turns, alw, est0, est1):
    """The compensator's sample, every ``comp_every`` samples (``V`` held between them).

    The firmware's ``rip_step`` (:mod:`rip_dash.firmware.reference`), sum for sum. The mode's
    voltage: the compensator's ``u`` in balance, the swing-up on its estimated rates (or,
    ``swing_on_filter``, on the filtered derivative at the compensator's own period), 0 V off;
    saturated, and heard by the compensator (``x <- A x + B y + E v``, ``v`` that voltage).
    ``xc`` holds its state, then that filter's ``[theta, alpha, theta_dot, alpha_dot]``
    estimate (``xn`` scratch); at ``k == 0`` it starts at ``comp_x0_y y[0]`` (the
    firmware's ``x0_gain``: at rest at the first measured angles, the filter too; the true
    initial rates are not the controller's to know); ``turns`` are alpha's whole turns
    (:func:`wrap_turns`) and ``turns_last`` those at its last sample: a change shifts the
    state by ``comp_shift * 2 pi`` a turn (:mod:`rip_dash.design.compensator`). ``est0, est1``
    are the rates [rad/s] the controller read at its last sample (the compensator's estimate,
    or in a swing on the filter the filter's), held between its samples.
    Returns ``(V, cphase, turns_last, est0, est1)``.
    """
    nc, f = cs.comp_n, MAX_COMP_STATES
    if k == 0:
        for i in range(nc):
            # from 0, as the firmware's dot (rip_core's rip_dot(0, G[i], ...)): the same bits
            xc[i] = 0.0 + cs.comp_x0_y[i, 0] * thm + cs.comp_x0_y[i, 1] * alw
        xc[f], xc[f + 1], xc[f + 2], xc[f + 3] = thm, alw, 0.0, 0.0  # at rest, as the firmware's
        turns_last = turns
    if cphase == 0:
        if turns != turns_last:  # alpha's wrap moved by a turn: the state follows
            turns_last = follow_turns(cs, xc, turns_last, turns)
        u, r0, r1 = compensator_output(
            xc, xn, nc, cs.comp_A, cs.comp_B, cs.comp_C, cs.comp_D, cs.comp_rate_C, cs.comp_rate_D, thm, alw
        )
        if cs.swing_on_filter:  # the filtered derivative at this period: v = beta v + g (y - y_prev)
            if k > 0:
                xc[f + 2] = filtered_rate(xc[f + 2], thm, xc[f], cs.swing_beta, cs.swing_gain)
                xc[f + 3] = filtered_rate(xc[f + 3], alw, xc[f + 1], cs.swing_beta, cs.swing_gain)
            xc[f], xc[f + 1] = thm, alw
        if mode == Mode.BALANCE:
            V = u
        elif mode == Mode.SWING:
            if cs.swing_on_filter:
                r0, r1 = xc[f + 2], xc[f + 3]
            V = swing_law(
                math.cos(alw), thm, r0, r1, cs.c, cs.b, cs.m_r2, cs.d, cs.energy_gain, cs.energy_target,
                cs.accel_max, cs.centring, cs.centring_damping, cs.a_m, cs.b_m,
            )  # fmt: skip
        else:
            V = 0.0
        V = min(max(V, -cs.Vmax), cs.Vmax)
        compensator_update(xc, xn, nc, cs.comp_E, V)
        est0, est1 = r0, r1
    cphase += 1
    if cphase == cs.comp_every:
        cphase = 0
    return V, cphase, turns_last, est0, est1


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


@njit(cache=True, fastmath=False, error_model="numpy", nogil=True)
def closed_loop(record, noise, X, U, M, R, catches, friction):
    """Integrate the closed loop described by ``record[0]`` (a :data:`KERNEL_RECORD`).

    ``noise`` (n + 1, 2) is added to the measured angles, or (1, 2): none. ``friction``
    is the record's ``Tc`` [N m] when it is > 0, else ``None``: numba compiles the kernel
    once per case and prunes the branch not taken, so a frictionless run pays nothing for
    the stick/slip switch (``rip_dash.plant.model.stick_slip_step``). Writes
    ``X, U, M`` (n + 1 rows), ``R`` (n + 1, 2) the rates the controller estimated
    ``[theta_dot_hat, alpha_dot_hat]`` [rad/s] (the compensator's estimate as last read, or
    :func:`measure`'s rates: exact, or the filtered derivative) and ``catches``; returns
    (samples written, status, catches).
    The controller is the record's compensator (``comp``, a :class:`Comp`: the PID, or state
    feedback on an estimator), or state feedback on the exact state (``Comp.NONE``, ``law``
    a :class:`rip_dash.controllers.Law`), with the swing-up, the catch and saturation.
    """
    cs = record[0]
    n, dt, nsub, mid = cs.n, cs.dt, cs.substeps, cs.model
    pc = PlantCoefficients(a=cs.a, b=cs.b, c=cs.c, d=cs.d, K1=cs.K1, p=cs.p, Bp=cs.Bp)
    b, c, d, mr2, vmax = cs.b, cs.c, cs.d, cs.m_r2, cs.Vmax
    law = cs.law
    K = cs.K  # u = -K x on the exact state (Comp.NONE)
    swing = cs.swingup
    mu, Er, amax, kc, kcd = cs.energy_gain, cs.energy_target, cs.accel_max, cs.centring, cs.centring_damping
    a_m, b_m, cin, cout = cs.a_m, cs.b_m, cs.catch_enter, cs.catch_exit
    imp_k, imp, qstep = cs.impulse_sample, cs.impulse, cs.encoder_step
    fb_every, Kpast, npast, delay = cs.fb_every, cs.K_past, cs.n_past, cs.delay_steps
    comp, filt = cs.comp, cs.rate_filter
    xc = np.zeros(MAX_COMP_STATES + 4)  # the compensator's state and the swing filter's, and scratch
    xn = np.zeros(MAX_COMP_STATES)
    cphase = 0  # samples since the compensator's last sample
    turns_last = 0.0  # alpha's whole turns at the compensator's last sample (wrap_turns)
    # commanded voltages of the last nhist samples, a ring indexed by k % nhist: the delay
    # line (applied at k: made at k - delay) and the augmented law's past inputs
    nhist = max(delay, npast * fb_every) + 1
    hist = np.zeros(nhist)
    fphase = 0  # samples since the last FSF/LQR sample
    th, al, thd, ald = cs.x0[0], cs.x0[1], cs.x0[2], cs.x0[3]
    h = dt / nsub
    beta = cs.rate_beta
    thm_prev, alm_prev = th, al  # measurement memory
    vth, val = thd, ald
    est0, est1 = thd, ald  # the compensator's estimated rates, held between its samples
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
            k, th, al, thd, ald, n0, n1, noisy, qstep, beta, dt, thm_prev, alm_prev, vth, val, filt
        )
        alw, turns = wrap_turns(alm)
        if law != Law.OFF and (cphase == 0 or not cs.comp_catch):  # the firmware's: at its samples
            mode, caught = catch(mode, alw, cin, cout, swing)
            if caught:
                if ncatch < catches.size:
                    catches[ncatch] = k * dt
                ncatch += 1
                fphase = 0  # the exact-state law starts afresh
                cphase, turns_last = restart(cs, xc, cphase, turns_last, turns)
        if comp == Comp.ALWAYS or (comp == Comp.BALANCE and mode == Mode.BALANCE):
            V, cphase, turns_last, est0, est1 = compensated(
                cs, k, mode, V, xc, xn, cphase, turns_last, thm, turns, alw, est0, est1
            )
        elif mode == Mode.BALANCE:  # Law.STATE_FEEDBACK on the exact rates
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
        if comp == Comp.ALWAYS:  # the estimator's rates, as the controller last read them
            R[k, 0], R[k, 1] = est0, est1
        else:  # the rates of measure(): exact, or the filtered derivative the law reads
            R[k, 0], R[k, 1] = vth, val
        U[k] = Va
        M[k] = mode
        if k == n:
            break
        th, al, thd, ald, s_al, c_al = integrate(mid, th, al, thd, ald, s_al, c_al, Va, h, nsub, pc, friction)
        if diverged(thd, ald):
            return k + 1, Status.DIVERGED, ncatch
    return n + 1, Status.OK, ncatch
