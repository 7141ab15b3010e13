"""From rip_dash's designs and scenario to a :class:`~rip_dash.firmware.spec.FirmwareSpec`.

:func:`firmware_spec` reads every constant from the simulator's own kernel record
(:func:`rip_dash.simulate.kernel_constants`), so the firmware's numbers are the simulated
ones bit for bit. :func:`compensator_from_record` is **the seam**: today's kernel laws written
as the one compensator form (FSF/LQR on the ``derivative`` estimator, the kernel's
``VELOCITY_FILTER_WC`` filtered derivative; the PID cascade). When the ``estim`` branch's
``Compensator`` lands, that function is replaced by a small one mapping the Compensator
(``Ac, Bc, Cc, Dc``, its state-estimate rows, which states reset) onto the same fields.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.controllers import REGISTRY, Law
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec, SwingUp
from rip_dash.kernel_record import VELOCITY_FILTER_WC

if TYPE_CHECKING:
    from rip_dash.design import Designs
    from rip_dash.simulate import SimSpec

__all__ = ["compensator_from_record", "firmware_spec"]


def _derivative_sf(K: np.ndarray, K_past: np.ndarray, ts: float) -> dict[str, Any]:
    """``u = -K x_hat - K_past p`` on the filtered derivative, ``p`` the past commanded voltages.

    States ``[theta[k-1], alpha[k-1], theta_dot, alpha_dot, u[k-n] ... u[k-1]]``; the rates are
    the kernel's ``v = beta v + (1 - beta) (y - y_prev) / ts`` with ``beta = exp(-wc ts)``.
    """
    n = 4 + K_past.size
    beta = math.exp(-VELOCITY_FILTER_WC * ts)
    g = (1.0 - beta) / ts
    Ce = np.zeros((4, n))
    Ce[2, 0], Ce[2, 2], Ce[3, 1], Ce[3, 3] = -g, beta, -g, beta
    De = np.array([[1.0, 0.0], [0.0, 1.0], [g, 0.0], [0.0, g]])
    Ac = np.zeros((n, n))
    Bc = np.zeros((n, 2))
    Bc[0, 0] = Bc[1, 1] = 1.0  # the last measurement
    Ac[2:4], Bc[2:4] = Ce[2:4], De[2:4]  # the rates, updated with y[k]
    Ec = np.zeros(n)
    for j in range(K_past.size):  # the shift register of past voltages, oldest first
        if j + 1 < K_past.size:
            Ac[4 + j, 5 + j] = 1.0
        else:
            Ec[4 + j] = 1.0
    Cc = -(K @ Ce)
    Cc[4:] -= K_past
    names = ["theta[k-1] [rad]", "alpha[k-1] [rad]", "theta_dot [rad/s]", "alpha_dot [rad/s]"]
    names += [f"u[k-{K_past.size - j}] [V]" for j in range(K_past.size)]
    G = np.zeros((n, 2))
    G[0, 0] = G[1, 1] = 1.0
    W = np.zeros(n)
    W[1] = 1.0
    return dict(
        Ac=Ac, Bc=Bc, Cc=Cc[None, :], Dc=-(K @ De)[None, :], Ec=Ec, Ce=Ce, De=De,
        x0_gain=G, wrap_gain=W, reset=(False,) * n, state_names=tuple(names),
    )  # fmt: skip


def _pid(r: np.void) -> dict[str, Any]:
    """The kernel's cascade, states ``[u1[k-1], alpha[k-1], alpha[k-2], theta[k-1]]``, all reset at a catch.

    ``u1 = u1[k-1] + Ki (alpha - s1 alpha[k-1] + p1 alpha[k-2])``, ``u2 = Ko (theta - zc theta[k-1])``,
    ``u = -(u1 + u2)``.
    """
    Ki, s1, p1, Ko, zc = (float(r[f]) for f in ("pid_Ki", "pid_za_plus_zb", "pid_za_zb", "pid_Ko", "pid_zc"))
    Ac = np.zeros((4, 4))
    Ac[0] = [1.0, -Ki * s1, Ki * p1, 0.0]
    Ac[2, 1] = 1.0
    Bc = np.array([[0.0, Ki], [0.0, 1.0], [0.0, 0.0], [1.0, 0.0]])
    De = np.zeros((4, 2))
    De[0, 0] = De[1, 1] = 1.0  # no rates (see _with_rates for a swing-up)
    return dict(
        Ac=Ac, Bc=Bc, Cc=np.array([[-1.0, Ki * s1, -Ki * p1, Ko * zc]]), Dc=np.array([[-Ko, -Ki]]),
        Ec=np.zeros(4), Ce=np.zeros((4, 4)), De=De, x0_gain=np.zeros((4, 2)), wrap_gain=np.zeros(4),
        reset=(True,) * 4,
        state_names=("u1[k-1] [V]", "alpha[k-1] [rad]", "alpha[k-2] [rad]", "theta[k-1] [rad]"),
    )  # fmt: skip


def _with_rates(law: dict[str, Any], ts: float) -> dict[str, Any]:
    """``law`` (a PID) with the filtered derivative's four states in front, for the swing-up's estimate.

    The derivative's states are not reset at a catch and do not enter the law (``Cc`` zero on them).
    """
    rates = _derivative_sf(np.zeros(4), np.zeros(0), ts)
    n1, n2 = 4, law["Ac"].shape[0]
    out = {
        "Ac": np.block([[rates["Ac"], np.zeros((n1, n2))], [np.zeros((n2, n1)), law["Ac"]]]),
        "Bc": np.vstack([rates["Bc"], law["Bc"]]),
        "Cc": np.hstack([np.zeros((1, n1)), law["Cc"]]),
        "Dc": law["Dc"],
        "Ec": np.concatenate([rates["Ec"], law["Ec"]]),
        "Ce": np.hstack([rates["Ce"], np.zeros((4, n2))]),
        "De": rates["De"],
        "x0_gain": np.vstack([rates["x0_gain"], law["x0_gain"]]),
        "wrap_gain": np.concatenate([rates["wrap_gain"], law["wrap_gain"]]),
        "reset": rates["reset"] + law["reset"],
        "state_names": rates["state_names"] + law["state_names"],
    }
    return out


def compensator_from_record(record: np.ndarray, ts: float) -> dict[str, Any]:
    """THE SEAM: today's kernel law of ``record`` (a kernel record) as compensator fields at ``ts``.

    Returns the :class:`FirmwareSpec` fields ``Ac, Bc, Cc, Dc, Ec, Ce, De, x0_gain,
    wrap_gain, reset, state_names``. To be replaced by a mapping of the ``estim`` branch's
    ``Compensator`` (estimators ``derivative``, ``observer``, ``kalman``; module docstring).
    """
    r = record[0]
    if int(r["law"]) == Law.PID:  # with swing-up, the energy law needs the rates: the kernel's filter
        return _with_rates(_pid(r), ts) if bool(r["swingup"]) else _pid(r)
    n_past = int(r["n_past"])
    K = np.array(r["K"], dtype=float)
    return _derivative_sf(K, np.array(r["K_past"][:n_past], dtype=float), ts)


def firmware_spec(
    designs: Designs, sim: SimSpec, controller: str, *, theta_limit_deg: float = 90.0
) -> FirmwareSpec:
    """The firmware of ``controller`` for the plant of ``designs`` in the scenario ``sim``.

    Parameters
    ----------
    designs : Designs
        From :func:`rip_dash.design.design_all`.
    sim : SimSpec
        The scenario: swing-up or not, ``counts``, ``discrete`` (which FSF/LQR gains).
    controller : str
        A stabiliser id of :data:`rip_dash.controllers.REGISTRY`.
    theta_limit_deg : float
        Arm-angle limit [deg], > 0.

    Raises
    ------
    FirmwareError
        For an unknown controller or a bad limit; the simulator's SimError for a scenario it
        refuses (a PID asked to swing up, a period that is not whole samples).
    """
    from rip_dash.simulate import kernel_constants

    info = REGISTRY.get(controller)
    if info is None:
        raise FirmwareError(f"unknown controller {controller!r}; choose one of: {', '.join(REGISTRY)}")
    if not (math.isfinite(theta_limit_deg) and 0 < theta_limit_deg <= 3600):
        raise FirmwareError(f"--theta-limit-deg must be in (0, 3600], not {theta_limit_deg!r}")
    sim = sim.replace(controller=controller)
    record = kernel_constants(designs.params, sim, designs)
    r = record[0]
    ts = float(designs.pid.ts) if info.law is Law.PID else float(designs.spec.ts_fb)
    su = None
    if sim.swingup:
        su = SwingUp(
            c=float(r["c"]), b=float(r["b"]), mr2=float(r["m_r2"]), d=float(r["d"]),
            mu=float(r["energy_gain"]), Er=float(r["energy_target"]), amax=float(r["accel_max"]),
            kc=float(r["centring"]), kd=float(r["centring_damping"]),
            a_m=float(r["a_m"]), b_m=float(r["b_m"]),
        )  # fmt: skip
    how = "discrete" if sim.discrete else "continuous, held at ts"
    hz = VELOCITY_FILTER_WC / (2 * math.pi)
    law = f" ({how}), on the filtered-derivative estimator (cutoff {hz:g} Hz)"
    law = law if info.law is Law.STATE_FEEDBACK else " discrete PID cascade"
    notes = [f"Design: {info.label}{law} at ts = {ts:g} s."]
    if abs(ts - sim.dt) > 1e-12 * ts:  # today's kernel is multi-rate; the firmware is not
        notes.append(
            f"The simulation ran the velocity filter, the catch and the swing-up every dt = {sim.dt:g} s "
            f"and this law every {ts:g} s; here all of it runs every {ts:g} s."
        )
    return FirmwareSpec(
        name=controller,
        ts=ts,
        counts_theta=sim.counts,
        counts_alpha=sim.counts,
        vmax=float(r["Vmax"]),
        theta_limit=math.radians(theta_limit_deg),
        catch_enter=float(r["catch_enter"]),
        catch_exit=float(r["catch_exit"]),
        swingup=su,
        notes=tuple(notes),
        **compensator_from_record(record, ts),
    )
