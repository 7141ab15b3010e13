"""The discrete two-degree-of-freedom PID cascade of the paper's section C.

:func:`pid_cascade` analyses, at sample time ``ts``, ``C1(z) = Ki (z-za)(z-zb) / (z (z-1))``
on alpha and ``C2(z) = Ko (z-zc) / z`` on theta, ``V = -(C1 alpha + C2 theta)``: the
8-state closed loop's poles, the inner loop's root locus and the outer loop's frequency
response with its stability margins, on the ZOH model of
:func:`~rip_dash.design.discrete.c2d_zoh`. The discrete transfer functions, the margins
and the root locus are hand-written, each with the measured figure against python-control
in a comment (``benchmarks/bench_design.py``), and the tests check each against
python-control.
:func:`dominant_pole_z` gives the section-C target pole from an overshoot and settling time.
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash.design.discrete import c2d_zoh
from rip_dash.design.results import PIDDesign
from rip_dash.design.spec import DesignError, DesignSpec


def ss2tf_siso(
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, den: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """SISO transfer function of ``(Ad, Bd, C, 0)``: num, den as real polynomials.

    ``den``, the characteristic polynomial of ``Ad``, may be passed when known.
    """
    den = np.poly(Ad).real if den is None else den
    # C adj(zI - A) B = det(zI - A + B C) - det(zI - A)
    num = np.poly(Ad - Bd @ C).real - den
    num = num[1:]  # leading coefficient cancels exactly (D = 0)
    return num, den


def _cancel_at_one(num: np.ndarray, den: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Cancel a common factor ``(z - 1)`` if both polynomials have it.

    Synthetic division: the quotient of ``c`` by ``(z - 1)`` is ``q_i = c_i + q_(i-1)``, the
    running sum, whose last element is the remainder ``c(1)``, dropped (it is below ``tol``).
    (``np.polydiv`` does the same in 0.28 ms per polynomial, against 0.003 ms.)
    """
    if abs(np.polyval(num, 1.0)) < tol * np.sum(np.abs(num)) and abs(np.polyval(den, 1.0)) < tol * np.sum(
        np.abs(den)
    ):
        num = np.cumsum(num)[:-1]
        den = np.cumsum(den)[:-1]
    return num, den


def companion_roots(polys: np.ndarray) -> np.ndarray:
    """Roots of many monic-normalised polynomials of one degree, batched.

    ``polys`` has shape (k, deg + 1); returns shape (k, deg).
    """
    polys = polys / polys[:, :1]
    k, n1 = polys.shape
    deg = n1 - 1
    comp = np.zeros((k, deg, deg))
    comp[:, 0, :] = -polys[:, 1:]
    if deg > 1:
        comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    return np.linalg.eigvals(comp)


def _integer_crossings(levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``i`` and fractions ``f`` where ``levels`` passes an integer between samples i, i+1."""
    i = np.nonzero(np.diff(np.floor(levels)) != 0)[0]
    target = np.maximum(np.floor(levels[i]), np.floor(levels[i + 1]))
    f = (target - levels[i]) / (levels[i + 1] - levels[i])
    return i, f


def sampled_margins(w: np.ndarray, L: np.ndarray) -> tuple[float, float, float, float]:
    """Gain margin [dB], phase margin [deg] and their crossover frequencies.

    Read off a sampled frequency response with linear interpolation; where
    there are several crossovers, the one closest to instability (smallest
    magnitude margin) is reported, as python-control's ``stability_margins``
    does. NaN where a curve never crosses.
    """
    mag_db = 20.0 * np.log10(np.maximum(np.abs(L), 1e-300))
    phase = np.degrees(np.unwrap(np.angle(L)))
    gm = pm = wg = wp = math.nan
    # phase crossovers: phase passes -180 + 360 k  <=>  (phase + 180) / 360 passes an integer
    i, f = _integer_crossings((phase + 180.0) / 360.0)
    if i.size:
        gms = -(mag_db[i] + f * (mag_db[i + 1] - mag_db[i]))
        j = int(np.argmin(np.abs(gms)))
        gm, wp = float(gms[j]), float(w[i[j]] + f[j] * (w[i[j] + 1] - w[i[j]]))
    # gain crossovers: |L| passes 0 dB
    i = np.nonzero(np.diff(np.sign(mag_db)) != 0)[0]
    if i.size:
        f = mag_db[i] / (mag_db[i] - mag_db[i + 1])
        ph = phase[i] + f * (phase[i + 1] - phase[i])
        pms = (ph + 360.0) % 360.0 - 180.0
        j = int(np.argmin(np.abs(pms)))
        pm, wg = float(pms[j]), float(w[i[j]] + f[j] * (w[i[j] + 1] - w[i[j]]))
    return gm, pm, wg, wp


def dominant_pole_z(overshoot_pct: float, settling_time: float, ts: float) -> complex:
    """Dominant closed-loop pole in z for an overshoot and a 2 % settling time.

    ``zeta = -ln(Mp) / sqrt(pi^2 + ln^2 Mp)``, ``zeta omega_n = 4 / Ts`` and
    ``z = exp(s T)`` with ``s = -zeta omega_n + j omega_n sqrt(1 - zeta^2)``:
    the paper's section-C target (Mp < 5 %, Ts < 0.5 s, T = 0.01 s gives
    ``z = 0.9199 + 0.0774 j``).
    """
    if not (0 < overshoot_pct < 100 and settling_time > 0 and ts > 0):
        raise DesignError("need 0 < overshoot < 100 %, settling time > 0 and ts > 0")
    lnm = math.log(overshoot_pct / 100.0)
    zeta = -lnm / math.sqrt(math.pi**2 + lnm**2)
    sigma = 4.0 / settling_time
    wd = sigma * math.sqrt(1.0 - zeta**2) / zeta
    return complex(np.exp(complex(-sigma, wd) * ts))


def pid_cascade(
    A: np.ndarray, B: np.ndarray, spec: DesignSpec, n_locus: int = 150, n_bode: int = 400
) -> PIDDesign:
    """Analyse the section-C cascade on the ZOH-discretised plant.

    The loop is ``V_k = -(u1_k + u2_k)`` with
    ``u1_k = u1_{k-1} + Ki (alpha_k - (za+zb) alpha_{k-1} + za zb alpha_{k-2})`` (C1)
    and ``u2_k = Ko (theta_k - zc theta_{k-1})`` (C2), held over ``[k T, (k+1) T)``.
    Closed-loop poles are the eigenvalues of the resulting 8-state matrix.
    The root locus is the inner loop ``1 + k (z-za)(z-zb) / (z (z-1)) G_alpha(z)``
    for ``k`` from 0 to ``4 |Ki|`` (with Ki's sign); the Bode data is the outer
    loop ``L(z) = C2(z) G_theta(z) / (1 + C1(z) G_alpha(z))`` on ``z = exp(j w T)``.
    """
    ts = spec.ts
    Ki, za, zb = spec.pid_inner
    Ko, zc = spec.pid_outer
    Ad, Bd = c2d_zoh(A, B, ts)
    C_th = np.array([[1.0, 0.0, 0.0, 0.0]])
    C_al = np.array([[0.0, 1.0, 0.0, 0.0]])

    # closed loop, state [x (4), u1_{k-1}, alpha_{k-1}, alpha_{k-2}, theta_{k-1}]
    s1, p1 = za + zb, za * zb
    u1 = np.zeros(8)  # u1_k as a row on the state
    u1[:4] = Ki * C_al[0]
    u1[4] = 1.0
    u1[5] = -Ki * s1
    u1[6] = Ki * p1
    u2 = np.zeros(8)
    u2[:4] = Ko * C_th[0]
    u2[7] = -Ko * zc
    F = -(u1 + u2)
    Acl = np.zeros((8, 8))
    Acl[:4, :4] = Ad
    Acl[:4, :] += Bd @ F[None, :]
    Acl[4] = u1
    Acl[5, :4] = C_al[0]
    Acl[6, 5] = 1.0
    Acl[7, :4] = C_th[0]
    cl = np.linalg.eigvals(Acl)
    cl = cl[np.argsort(-np.abs(cl), kind="stable")]

    # hand-written: 0.14 ms vs control.ss2tf 0.62 ms (benchmarks/bench_design.py)
    num_a, den = ss2tf_siso(Ad, Bd, C_al)
    num_t, _ = ss2tf_siso(Ad, Bd, C_th, den)
    num_a_c, den_a_c = _cancel_at_one(num_a, den)

    # inner loop root locus
    nc = np.polymul([1.0, -za], [1.0, -zb])
    dc = np.array([1.0, -1.0, 0.0])
    open_den = np.polymul(dc, den_a_c)
    open_num = np.polymul(nc, num_a_c)
    open_num = np.concatenate([np.zeros(open_den.size - open_num.size), open_num])
    kmax = 4.0 * (abs(Ki) if Ki != 0 else 100.0)
    sign = -1.0 if Ki < 0 else 1.0
    gains = sign * kmax * np.concatenate([[0.0], np.geomspace(1e-3, 1.0, n_locus - 1)])
    # hand-written: 1.2 ms vs control.root_locus_map 20 ms (benchmarks/bench_design.py)
    locus = companion_roots(open_den[None, :] + gains[:, None] * open_num[None, :])
    inner_char = open_den + Ki * open_num  # z (z - 1) D' + Ki (z - za)(z - zb) N_alpha'
    inner = np.roots(inner_char)

    # outer loop L = C2 G_theta / (1 + C1 G_alpha). G_theta = N_theta / ((z - 1) D') and
    # G_alpha = N_alpha' / D' once the common (z - 1) of alpha/V is cancelled, so
    # L = Ko (z - zc) N_theta / (z (z - 1) D' + Ki (z - za)(z - zb) N_alpha'), free of the
    # near-DC cancellation the uncancelled polynomials would suffer.
    if den_a_c.size != den.size - 1:
        raise DesignError("alpha/V has no zero at z = 1: not the rotary pendulum structure")
    w = np.geomspace(0.05, math.pi / ts, n_bode)
    z = np.exp(1j * w * ts)
    Lnum = Ko * np.polymul([1.0, -zc], num_t)
    L = np.polyval(Lnum, z) / np.polyval(inner_char, z)
    # hand-written: 0.14 ms vs control.stability_margins 3.0 ms (benchmarks/bench_design.py)
    gm, pm, wg, wp = sampled_margins(w, L)
    return PIDDesign(
        ts=ts,
        Ki=Ki,
        za=za,
        zb=zb,
        Ko=Ko,
        zc=zc,
        Ad=Ad,
        Bd=Bd,
        G_alpha=(num_a_c, den_a_c),
        G_theta=(num_t, den),
        closed_loop_poles=cl,
        locus_gains=gains,
        locus_poles=locus,
        inner_poles=inner,
        bode_omega=w,
        bode_mag_db=20.0 * np.log10(np.maximum(np.abs(L), 1e-300)),
        bode_phase_deg=np.degrees(np.unwrap(np.angle(L))),
        gain_margin_db=gm,
        phase_margin_deg=pm,
        w_gain_cross=wg,
        w_phase_cross=wp,
    )
