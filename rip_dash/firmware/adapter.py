"""From rip_dash's designs and scenario to a :class:`~rip_dash.firmware.spec.FirmwareSpec`.

One source of truth for the matrices: :func:`firmware_compensator` asks the design core for the
controller's :class:`~rip_dash.design.compensator.Compensator`
(:func:`rip_dash.design.compensator.compensator`, with the scenario's discrete gains, delay,
encoder counts and noise, as the simulation builds it), and :func:`compensator_fields` maps it
onto the firmware's fields. The two write the same
compensator in two conventions:

==============  =====================================  ============================================
                ``Compensator`` (design core)          ``FirmwareSpec`` (the C)
==============  =====================================  ============================================
update          ``Ac x + Bc y + Ec (v - u)``           ``Ac' x + Bc' y + Ec v``, so ``Ac' = Ac - Ec Cc``,
                (``u`` folded in)                      ``Bc' = Bc - Ec Dc``, ``Ec`` the same
estimate        ``x_hat = Cx x + Dx y``                ``Ce, De``: the measured angles and the rates of
                                                       ``Cx, Dx`` (what the kernel's swing-up reads)
start           :meth:`Compensator.initial_state`      ``x0_gain`` ``G``: its columns are
                at ``y[0]``, rates 0                   ``initial_state(e_j)`` (linear in ``y[0]``)
wrap            ``turns * alpha_shift``                ``wrap_gain = alpha_shift / (2 pi)``
reset           the PID's memory (zeroed at a catch)   ``reset``: every PID state, no estimator state
==============  =====================================  ============================================

Constants other than the matrices (saturation, catch window, swing-up) come from the simulator's
own kernel record (:func:`rip_dash.sim.kernel_constants.kernel_constants`), bit for bit. A PID with swing-up
carries a filtered derivative (:func:`rip_dash.sim.kernel_constants.swing_rates`, ``'derivative'`` at the
PID's period) in front of its cascade, for the energy law's rates; it is not reset at a catch and
does not enter the law. The simulation runs the same compensator the same way (``Comp.ALWAYS``,
the catch at the PID's samples), so the C in the loop gives ``rip-dash simulate``'s trajectory.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.controllers import REGISTRY, Law
from rip_dash.design.estimator_spec import EstimatorSpec
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec, SwingUp

if TYPE_CHECKING:
    from rip_dash.design import Compensator, Designs
    from rip_dash.sim.simulate import SimSpec

__all__ = [  # and SWING_ON_FILTER, the simulation's (module __getattr__)
    "compensator_fields",
    "firmware_compensator",
    "firmware_estimator",
    "firmware_spec",
]

_TURN = 2.0 * math.pi


def __getattr__(name: str) -> Any:
    """``SWING_ON_FILTER`` is the simulation's (:data:`rip_dash.sim.kernel_constants.SWING_ON_FILTER`): the
    estimators whose swing-up reads a filtered derivative (``filter_hz``) running beside them,
    and which restart from its state at each catch. Looked up when asked for, so importing the
    adapter (``rip-dash export``) does not load the numba kernel."""
    if name == "SWING_ON_FILTER":
        from rip_dash.sim.kernel_constants import SWING_ON_FILTER

        return SWING_ON_FILTER
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def firmware_estimator(sim: SimSpec, spec: EstimatorSpec | None = None) -> EstimatorSpec:
    """The estimator a firmware export runs: ``spec``, else the scenario's, else ``'derivative'``.

    The scenario's is its ``estimator`` when it names one other than ``'true'`` (a ``SimSpec``
    that has the field); without one the filtered derivative, today's quantised simulation.

    Raises
    ------
    FirmwareError
        For ``'true'``: the exact state is simulation-only.
    """
    if spec is None:
        name = getattr(sim, "estimator", None)
        if name is not None and name != "true":
            spec = sim.estimator_spec  # type: ignore[attr-defined]
        else:
            spec = EstimatorSpec("derivative", filter_hz=getattr(sim, "filter_hz", 10.0))
    if spec.name == "true":
        raise FirmwareError(
            "--estimator true is simulation-only (the exact rates, which a rig does not measure): "
            "export derivative, observer or kalman"
        )
    return spec


def firmware_compensator(
    designs: Designs, sim: SimSpec, controller: str, spec: EstimatorSpec | None = None
) -> Compensator:
    """The design core's compensator of ``controller`` for the scenario ``sim``.

    State feedback: the discrete gains if ``sim.discrete`` (their design's delay), else the
    continuous ones with ``round(sim.delay / ts_fb)`` delay states, on
    :func:`firmware_estimator`; the Kalman filter's measurement noise is the encoder's
    (``sim.counts``: a rig always reads counts) and ``sim.noise_std``. The PID ignores ``spec``.

    Raises
    ------
    FirmwareError
        An unknown controller, or ``'true'``.
    CompensatorError, EstimatorError
        What the design core refuses (an unobservable plant, a period above Nyquist, ...).
    """
    from rip_dash.design.compensator import compensator

    info = REGISTRY.get(controller)
    if info is None:
        raise FirmwareError(f"unknown controller {controller!r}; choose one of: {', '.join(REGISTRY)}")
    est = firmware_estimator(sim, spec) if info.law is Law.STATE_FEEDBACK else None
    delay = None if sim.discrete else int(round(sim.delay / designs.spec.ts_fb))
    return compensator(
        designs,
        controller,
        est,
        discrete=sim.discrete,
        delay=delay,
        counts=sim.counts,
        noise_std=sim.noise_std,
    )


def _unit(name: str) -> str:
    if name.startswith("u"):
        return "[V]"
    return "[rad/s]" if ("dot" in name or name.startswith("v_")) else "[rad]"


def _stacked(
    a: dict[str, Any], b: dict[str, Any], na: int, nb: int, rates_from: dict[str, Any]
) -> dict[str, Any]:
    """The fields of ``a``'s states then ``b``'s; the law is ``b``'s (``a``'s when ``b`` is the
    rates), the swing-up's estimate ``rates_from``'s."""
    law, law_first = (a, True) if rates_from is b else (b, False)
    z = np.zeros((1, nb if law_first else na))
    Ce_r = rates_from["Ce"]
    zc = np.zeros((4, na if rates_from is b else nb))
    out = {
        "Ac": np.block([[a["Ac"], np.zeros((na, nb))], [np.zeros((nb, na)), b["Ac"]]]),
        "Bc": np.vstack([a["Bc"], b["Bc"]]),
        "Cc": np.hstack([law["Cc"], z]) if law_first else np.hstack([z, law["Cc"]]),
        "Dc": law["Dc"],
        "Ce": np.hstack([zc, Ce_r]) if rates_from is b else np.hstack([Ce_r, zc]),
        "De": rates_from["De"],
    }
    for key in ("Ec", "x0_gain", "wrap_gain"):
        out[key] = np.concatenate([a[key], b[key]])
    for key in ("reset", "state_names"):
        out[key] = a[key] + b[key]
    return out


def compensator_fields(comp: Compensator, rates: Compensator | None = None) -> dict[str, Any]:
    """The :class:`FirmwareSpec` fields of ``comp`` (module docstring), with a filtered derivative.

    ``rates`` is an estimator-only compensator (zero gain, no delay) whose rates the swing-up
    reads: in front of a PID (which estimates none), or after a state-feedback compensator whose
    estimator (observer, Kalman filter) restarts from it at each catch (``catch_copy``, as the
    simulation's ``SWING_ON_FILTER``). Returns ``Ac, Bc, Cc, Dc, Ec, Ce, De, x0_gain, wrap_gain,
    reset, state_names`` (and ``catch_copy``).
    """
    if rates is not None:
        fr, fc = compensator_fields(rates), compensator_fields(comp)
        n, nr = comp.n_states, rates.n_states
        if comp.Cx is None:  # the PID: the rates first, its memory reset at a catch
            return _stacked(fr, fc, nr, n, fr)
        out = _stacked(fc, fr, n, nr, fr)
        out["catch_copy"] = tuple(n + i if i < 4 else -1 for i in range(n)) + (-1,) * nr
        return out
    Ec = np.asarray(comp.Ec, dtype=float)
    hears = Ec != 0.0  # rows that hear u: unfold it (the others are exact as they are)
    Ac, Bc = np.array(comp.Ac, dtype=float), np.array(comp.Bc, dtype=float)
    Ac[hears] -= np.outer(Ec[hears], comp.Cc[0])
    Bc[hears] -= np.outer(Ec[hears], comp.Dc[0])
    n = comp.n_states
    Ce, De = np.zeros((4, n)), np.zeros((4, 2))
    De[0, 0] = De[1, 1] = 1.0  # the swing-up reads the measured angles ...
    if comp.Cx is not None and comp.Dx is not None:  # ... and the estimated rates
        Ce[2:], De[2:] = comp.Cx[2:], comp.Dx[2:]
    eye = np.eye(2)
    G = np.column_stack([comp.initial_state(eye[j]) for j in range(2)])
    pid = comp.Cx is None
    return {
        "Ac": Ac, "Bc": Bc, "Cc": np.array(comp.Cc), "Dc": np.array(comp.Dc), "Ec": Ec.copy(),
        "Ce": Ce, "De": De, "x0_gain": G, "wrap_gain": np.asarray(comp.alpha_shift) / _TURN,
        "reset": (pid,) * n, "state_names": tuple(f"{s} {_unit(s)}" for s in comp.states),
    }  # fmt: skip


def _filter_hz(sim: SimSpec, spec: EstimatorSpec | None) -> float:
    return spec.filter_hz if spec is not None else getattr(sim, "filter_hz", 10.0)


def _describe(comp: Compensator, counts: int) -> str:
    """One line: what the compensator runs."""
    info = REGISTRY[comp.controller]
    if comp.estimator is None:
        return f"Design: {info.label} discrete PID cascade at ts = {comp.ts:g} s."
    est = comp.design
    how = "discrete" if comp.discrete else "continuous, held at ts"
    what = {
        "derivative": f"the filtered derivative (cutoff {est.spec.filter_hz:g} Hz)",
        "observer": f"a current Luenberger observer (poles {est.spec.observer_speed:g}x the closed loop's)",
        "kalman": (
            f"the steady-state Kalman filter (Q = {est.spec.process_noise:g} V^2, R = "
            f"{float(est.R[0, 0]) if est.R is not None else 0.0:.4g} I rad^2: {counts} counts/rev)"
        ),
    }[comp.estimator]
    delay = f", {comp.delay} sample(s) of delay carried" if comp.delay else ""
    return f"Design: {info.label} ({how}{delay}), on {what}, at ts = {comp.ts:g} s."


def _swingup(r: np.void) -> SwingUp:
    return SwingUp(
        c=float(r["c"]), b=float(r["b"]), mr2=float(r["m_r2"]), d=float(r["d"]),
        mu=float(r["energy_gain"]), Er=float(r["energy_target"]), amax=float(r["accel_max"]),
        kc=float(r["centring"]), kd=float(r["centring_damping"]),
        a_m=float(r["a_m"]), b_m=float(r["b_m"]),
    )  # fmt: skip


def firmware_spec(
    designs: Designs,
    sim: SimSpec,
    controller: str,
    *,
    estimator: EstimatorSpec | None = None,
    theta_limit_deg: float = 90.0,
) -> FirmwareSpec:
    """The firmware of ``controller`` for the plant of ``designs`` in the scenario ``sim``.

    Parameters
    ----------
    designs : Designs
        From :func:`rip_dash.design.design_all`.
    sim : SimSpec
        The scenario: swing-up or not, ``counts``, ``noise_std``, ``delay``, ``discrete``.
    controller : str
        A stabiliser id of :data:`rip_dash.controllers.REGISTRY`.
    estimator : EstimatorSpec, optional
        The state feedback's estimator (:func:`firmware_estimator`); a PID with swing-up takes
        its ``filter_hz`` for the energy law's filtered derivative.
    theta_limit_deg : float
        Arm-angle limit [deg], > 0.

    Raises
    ------
    FirmwareError
        An unknown controller, ``'true'`` or a bad limit.
    CompensatorError, EstimatorError
        An estimator the plant or period cannot serve; the simulator's SimError for a scenario
        it refuses.
    """
    from rip_dash.sim.kernel_constants import SWING_ON_FILTER, kernel_constants, swing_rates

    if not (math.isfinite(theta_limit_deg) and 0 < theta_limit_deg <= 3600):
        raise FirmwareError(f"--theta-limit-deg must be in (0, 3600], not {theta_limit_deg!r}")
    comp = firmware_compensator(designs, sim, controller, estimator)
    r = kernel_constants(designs.params, sim.replace(controller=controller), designs)[0]
    notes = [_describe(comp, sim.counts)]
    rates = None
    if sim.swingup and (comp.estimator is None or comp.estimator in SWING_ON_FILTER):
        hz = comp.design.spec.filter_hz if comp.estimator else _filter_hz(sim, estimator)
        rates = swing_rates(designs, comp.ts, hz, controller)  # the simulation's filter, made there
        notes.append(
            f"The swing-up's rates: a filtered derivative (cutoff {hz:g} Hz), not reset at a catch"
            + ("; the estimator restarts from it at each catch." if comp.estimator else ".")
        )
    if abs(comp.ts - sim.dt) > 1e-12 * comp.ts:
        on_clock = bool(r["comp_catch"])  # the simulation's catch at this law's samples, as here
        notes.append(
            f"The simulation steps the plant every dt = {sim.dt:g} s"
            + ("" if on_clock else " and the catch logic")
            + f" and this law every {comp.ts:g} s; here all of it runs every {comp.ts:g} s."
        )
    return FirmwareSpec(
        name=controller,
        ts=comp.ts,
        counts_theta=sim.counts,
        counts_alpha=sim.counts,
        vmax=float(r["Vmax"]),
        theta_limit=math.radians(theta_limit_deg),
        catch_enter=float(r["catch_enter"]),
        catch_exit=float(r["catch_exit"]),
        swingup=_swingup(r) if sim.swingup else None,
        notes=tuple(notes),
        **compensator_fields(comp, rates),
    )
