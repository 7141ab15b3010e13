"""The constants of one run, packed by name into the kernel's record (:func:`kernel_constants`).

From a plant, a scenario (:class:`~rip_dash.sim.spec.SimSpec`) and the designs, this module
works out what the compiled loop (:mod:`rip_dash.sim.kernel`) reads: the law and its gains, the
feedback period and delay in samples, the discrete compensator that stands for an estimator
(its matrices, start and catch rule, as the exported firmware runs it), the PID cascade and
the swing-up, and writes them into a :data:`~rip_dash.sim.kernel_record.KERNEL_RECORD` by
field name. Compensators built from a design are kept in a small cache (a dashboard drags a
slider through the same few). The kernel's contract, the record's fields and units, is in
:mod:`rip_dash.sim.kernel_record`.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.controllers import REGISTRY, ControllerInfo, Law
from rip_dash.design import MAX_DELAY_SAMPLES, Designs
from rip_dash.design.estimator_spec import EstimatorSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.sim.kernel_record import (
    KERNEL_RECORD,
    MAX_COMP_STATES,
    VELOCITY_FILTER_WC,
    Comp,
    Model,
    packer,
)
from rip_dash.sim.spec import SimError, SimSpec

if TYPE_CHECKING:
    from rip_dash.design.compensator import Compensator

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
