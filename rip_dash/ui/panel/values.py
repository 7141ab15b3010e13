"""Control values and the engine's inputs: defaults, slider ranges, checks and conversions.

The controls themselves are declared in :mod:`rip_dash.ui.panel.controls`; this module
converts between their values (displayed units, as the widgets hold them) and the
engine's input objects. :func:`default_values` and :func:`preset_values` give the
values that follow a plant and :func:`control_ranges` its slider ranges;
:func:`specs_from_values` turns the current values into ``PlantParams``,
``DesignSpec`` and ``SimSpec`` (each value checked by :func:`check_value`) and
:func:`values_from_specs` does the inverse (loading a JSON export).
No viser, and no physics or design math: defaults come from
:mod:`rip_dash.design` and :mod:`rip_dash.plant.params`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from rip_dash.design import DesignSpec, default_design
from rip_dash.design.estimator_spec import EstimatorSpec
from rip_dash.design.estimators import measurement_variance
from rip_dash.errors import RipDashError
from rip_dash.plant.params import DEFAULT_ENCODER_COUNTS, PlantParams, suggested_range
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.panel.controls import (
    CONTROL_BY_NAME,
    CONTROLLERS,
    CONTROLS,
    DESIGN_FIELDS,
    SCALED_CONTROLS,
    SIM_FIELDS,
    TUPLE_FIELDS,
    Control,
)

__all__ = [
    "DEFAULT_FILTER_HZ",
    "ControlValueError",
    "check_value",
    "control_ranges",
    "default_values",
    "measurement_noise_markdown",
    "preset_values",
    "specs_from_values",
    "values_from_specs",
]

_X0_NAMES = ("theta0", "alpha0", "thetadot0", "alphadot0")
#: The derivative filter's cutoff unless a preset says [Hz] (the engine's default).
DEFAULT_FILTER_HZ: float = EstimatorSpec().filter_hz


def default_values(
    params: PlantParams | None = None,
    counts: int = DEFAULT_ENCODER_COUNTS,
    *,
    estimator: str = "true",
    filter_hz: float = DEFAULT_FILTER_HZ,
) -> dict[str, Any]:
    """Values of every control for the engine's defaults and ``params``.

    The design inputs are :func:`rip_dash.design.default_design` of the plant (the
    swing-up scaled to it), the encoder resolution ``counts`` [counts/rev], the
    estimator ``estimator`` (a preset's: :attr:`rip_dash.plant.params.PresetInfo.estimator`)
    with the derivative filter's cutoff ``filter_hz`` [Hz] and the engine's other
    estimator defaults.

    Returns
    -------
    dict
        ``{control name: value in displayed units}`` plus the non-numeric
        choices ``scenario``, ``model``, ``estimator``, ``quantize``, ``discrete``,
        ``uniform_rod`` and ``show_*``.

    Raises
    ------
    DesignError
        If the plant is so extreme that its swing-up defaults cannot be computed.
    SimError
        An unknown ``estimator`` or a ``filter_hz`` that is not > 0.
    """
    params = PlantParams() if params is None else params
    sim = SimSpec(counts=counts, estimator=estimator, filter_hz=filter_hz)
    values = values_from_specs(params, default_design(params), sim)
    values["tap"] = 3.0
    for key in CONTROLLERS:
        values[f"show_{key}"] = True
    return values


def preset_values(
    params: PlantParams,
    counts: int = DEFAULT_ENCODER_COUNTS,
    *,
    estimator: str | None = None,
    filter_hz: float | None = None,
) -> dict[str, Any]:
    """What choosing a plant changes: its parameters, its design defaults and its encoders,
    and a preset's own ``estimator`` and derivative cutoff ``filter_hz`` [Hz] when given.

    The scenario (initial state, duration, noise, model, the encoders and gains toggles),
    the loop's sampling (``ts_fb``, ``delay_samples``: the user's controller, not the
    plant) and, unless given, the estimator are left as they are.
    """
    values = default_values(
        params,
        counts,
        estimator="true" if estimator is None else estimator,
        filter_hz=DEFAULT_FILTER_HZ if filter_hz is None else filter_hz,
    )
    keep = {c.name for c in CONTROLS if c.target in ("design", "plant") and c.folder != "Sampling"}
    keep |= {"uniform_rod", "counts"}
    keep |= {"estimator"} if estimator is not None else set()
    keep |= {"filter_hz"} if filter_hz is not None else set()
    return {k: v for k, v in values.items() if k in keep}


def _nice_step(x: float) -> float:
    """``x`` rounded to 1, 2 or 5 times a power of ten."""
    power = 10.0 ** math.floor(math.log10(x))
    f = x / power
    return float(f"{power * (1 if f < 1.5 else 2 if f < 3.5 else 5 if f < 7.5 else 10):.3g}")


def _tidy(x: float) -> float:
    """``x`` without the float noise of a product (``16.400000000000002`` -> ``16.4``)."""
    return float(f"{x:.10g}")


def control_ranges(params: PlantParams) -> dict[str, tuple[float, float, float]]:
    """Slider ranges that follow the plant: ``{control name: (lo, hi, step)}``.

    * the swing-up inputs of :data:`~rip_dash.ui.panel.controls.SCALED_CONTROLS`: the paper's range
      and step, scaled by the ratio of the plant's default
      (:func:`rip_dash.design.default_design`) to the paper's (left out when the plant's
      defaults cannot be computed);
    * ``lp``: :func:`rip_dash.plant.params.suggested_range`, in about 200 steps;
    * ``Jp``, ``Bp``, ``Tc`` (log10 sliders): four decades up to the top of their
      :func:`~rip_dash.plant.params.suggested_range`.
    """
    out: dict[str, tuple[float, float, float]] = {}
    try:
        plant, paper = default_design(params), DesignSpec()
    except RipDashError:
        plant = None
    for name in SCALED_CONTROLS if plant is not None else ():
        ctl, ratio = CONTROL_BY_NAME[name], getattr(plant, name) / getattr(paper, name)
        step = _nice_step(ctl.step * ratio)
        out[name] = (
            _tidy(math.floor(ctl.lo * ratio / step) * step),
            _tidy(math.ceil(ctl.hi * ratio / step) * step),
            step,
        )
    lo, hi = suggested_range(params, "lp")
    step = _nice_step((hi - lo) / 200.0)
    out["lp"] = (_tidy(math.floor(lo / step) * step), _tidy(math.ceil(hi / step) * step), step)
    for name in ("Jp", "Bp", "Tc"):
        top = math.ceil(math.log10(suggested_range(params, name)[1]) * 20.0) / 20.0
        out[name] = (round(top - 4.0, 2), round(top, 2), 0.05)
    return out


def values_from_specs(params: PlantParams, design: DesignSpec, sim: SimSpec) -> dict[str, Any]:
    """Control values (displayed units) that reproduce the given engine inputs.

    An absent ``lp`` and ``Jp`` (the uniform rod) give ``uniform_rod = True`` and the
    rod's values; the simulated delay is given in samples of ``design.ts_fb``.
    """
    values: dict[str, Any] = {}
    for name in DESIGN_FIELDS:
        value = getattr(design, name)
        if name in TUPLE_FIELDS:
            values.update(dict(zip(TUPLE_FIELDS[name], value, strict=True)))
        elif name in CONTROL_BY_NAME:
            scale = CONTROL_BY_NAME[name].scale  # ts_fb in ms: 0.007 s shows as 7, not 7.000000000000001
            values[name] = float(value) if scale == 1.0 else round(float(value) / scale, 12)
    for name, value in zip(_X0_NAMES, sim.x0, strict=True):
        values[name] = float(value) / CONTROL_BY_NAME[name].scale
    values["duration"] = float(sim.duration)
    values["noise_std"] = float(sim.noise_std) / CONTROL_BY_NAME["noise_std"].scale
    values["Vmax"] = float(params.Vmax)
    values["uniform_rod"] = params.lp is None and params.Jp is None
    values["lp"], values["Jp"] = float(params.l_com), float(params.J_com)
    values["Bp"], values["Tc"] = float(params.Bp), float(params.Tc)
    values["delay"] = float(round(sim.delay / design.ts_fb))
    values["counts"] = float(sim.counts)
    values["discrete"] = bool(sim.discrete)
    values["model"] = sim.model
    values["quantize"] = bool(sim.quantize)
    values["scenario"] = "swingup" if sim.swingup else "balance"
    values["estimator"] = sim.estimator_name  # None's own choice made explicit: the same run
    for name in ("filter_hz", "observer_speed", "process_noise"):
        values[name] = float(getattr(sim, name))
    return {k: v for k, v in values.items() if k in CONTROL_BY_NAME or not isinstance(v, float)}


class ControlValueError(RipDashError):
    """A control's value is not a finite number (a hostile or broken client sent it)."""


def check_value(ctl: Control, value: Any) -> float:
    """``value`` as a float if it is a finite real number, else :class:`ControlValueError`.

    The browser's widgets send numbers, but anything can arrive over the websocket
    (``NaN``, ``±inf``, a string): this keeps such values away from the engine and
    names the control in the message the page shows. An ``integer`` control also
    needs a whole number.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ControlValueError(f"{ctl.label.strip()}: a number is needed, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise ControlValueError(f"{ctl.label.strip()} must be a finite number, got {x}")
    if ctl.integer and x != round(x):
        raise ControlValueError(f"{ctl.label.strip()} must be a whole number, got {x:g}")
    return x


def specs_from_values(
    values: Mapping[str, Any], params: PlantParams
) -> tuple[PlantParams, DesignSpec, SimSpec]:
    """Engine inputs from control values.

    Parameters
    ----------
    values : mapping
        Control values in displayed units (see :func:`default_values`).
    params : PlantParams
        The plant of the chosen preset (or a loaded file); ``Vmax``, ``Bp``, ``Tc``
        and (unless ``uniform_rod``) ``lp`` and ``Jp`` are taken from ``values``.
        Design inputs missing from ``values`` take :func:`~rip_dash.design.default_design`
        of the plant.

    Raises
    ------
    ValueError
        (``ParamError``, ``DesignError``, ``SimError``) naming a bad value;
        :class:`ControlValueError` for a value that is not a finite number.
    """
    for name, ctl in CONTROL_BY_NAME.items():
        if name in values:
            check_value(ctl, values[name])
    plant_changes: dict[str, Any] = {k: float(values[k]) for k in ("Vmax", "Bp", "Tc") if k in values}
    if "uniform_rod" in values:
        rod = bool(values["uniform_rod"])
        plant_changes["lp"] = None if rod else float(values.get("lp", params.l_com))
        plant_changes["Jp"] = None if rod else float(values.get("Jp", params.J_com))
    plant = params.replace(**plant_changes) if plant_changes else params
    changes: dict[str, Any] = {}
    for parent, names in TUPLE_FIELDS.items():
        if parent in DESIGN_FIELDS and all(n in values for n in names):
            changes[parent] = tuple(float(values[n]) for n in names)
    for name, ctl in CONTROL_BY_NAME.items():
        if ctl.target == "design" and name in DESIGN_FIELDS and name in values:
            x = float(values[name]) * ctl.scale
            changes[name] = int(round(x)) if name == "delay_samples" else x
    given = set(changes) | {"poles"}
    base = DesignSpec() if given >= DESIGN_FIELDS else default_design(plant)
    design = base.replace(**changes)
    x0 = tuple(float(values[n]) * CONTROL_BY_NAME[n].scale for n in _X0_NAMES)
    sim_changes: dict[str, Any] = {
        "x0": x0,
        "duration": float(values["duration"]),
        "model": values.get("model", "paper"),
        "swingup": values.get("scenario") == "swingup",
        "delay": int(round(float(values.get("delay", 0.0)))) * design.ts_fb,
        "counts": int(round(float(values.get("counts", DEFAULT_ENCODER_COUNTS)))),
        "discrete": bool(values.get("discrete", False)),
    }
    if "noise_std" in CONTROL_BY_NAME:
        sim_changes["noise_std"] = float(values.get("noise_std", 0.0)) * CONTROL_BY_NAME["noise_std"].scale
    if "quantize" in SIM_FIELDS:
        sim_changes["quantize"] = bool(values.get("quantize", False))
    sim_changes["estimator"] = values.get("estimator")  # absent: None, the loop before estimators
    for name in ("filter_hz", "observer_speed", "process_noise"):
        if name in values:
            sim_changes[name] = float(values[name])
    sim = SimSpec().replace(**sim_changes)
    return plant, design, sim


def measurement_noise_markdown(values: Mapping[str, Any]) -> str:
    """The Kalman filter's measurement noise for these control values, one read-only line.

    It is derived, not chosen: per angle ``r = quantum^2 / 12 + noise^2`` [rad^2] for the
    encoders' ``counts`` (whether or not the run quantises) and the noise σ
    (:func:`rip_dash.design.estimators.measurement_variance`, the engine's own figure).
    """
    try:
        given = values.get("counts", DEFAULT_ENCODER_COUNTS)
        counts = int(round(check_value(CONTROL_BY_NAME["counts"], given)))
        noise = check_value(CONTROL_BY_NAME["noise_std"], values.get("noise_std", 0.0))
        r = measurement_variance(counts, noise * CONTROL_BY_NAME["noise_std"].scale)
    except RipDashError as exc:
        return f"**Measurement noise** (derived): — ({exc})"
    return (
        f"**Measurement noise** (derived, per angle): r = {r:.3g} rad², "
        f"σ = {math.degrees(math.sqrt(r)):.3g}° "
        f"(encoders {counts}/rev, noise σ {noise:g}°)"
    )
