"""The results table an answer expression reads: one step's designs, runs and Table 1 metrics.

A step's inputs are a preset and its ``set`` (:func:`step_specs`); :func:`results_table`
computes them with the dashboard's own engine call, :func:`rip_dash.results.evaluation.compute`
(every design, each stabiliser's run of the scenario and its Table 1, through the run
cache the dashboard's sessions share). The table is nested mappings of floats and
tuples (complex numbers for poles); ``docs/labs.md`` lists every name with its unit.

A step's ``sweep`` (:func:`check_sweep`) adds the sweep's results, computed with the
dashboard's sweep engine (:func:`rip_dash.sweeps.robustness.robustness`,
:func:`rip_dash.sweeps.roa.region_of_attraction`, on the local backend): ``robustness.<controller>``
or ``roa``. A lab's sweeps are kept small (:data:`MAX_SWEEP_RUNS` runs) so a lab check stays quick.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rip_dash.controllers import STABILISERS
from rip_dash.design import DesignSpec, default_design
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PARAM_INFO, PRESETS, PlantParams, load_preset, preset_info

__all__ = [
    "ALIASES",
    "DESIGN_NAMES",
    "EXTRA_NAMES",
    "IDENTIFIED",
    "IDENTIFY_FIT",
    "MAX_SWEEP_RUNS",
    "SIM_NAMES",
    "LabInputError",
    "check_identify",
    "check_sweep",
    "identification",
    "identify_table",
    "results_table",
    "set_names",
    "step_specs",
]


class LabInputError(RipDashError):
    """A step's ``set`` that does not make valid engine inputs."""


#: Design inputs (the JSON export's ``design`` section, DesignSpec's fields).
DESIGN_NAMES: tuple[str, ...] = tuple(DesignSpec.__dataclass_fields__)
#: Scenario inputs (the JSON export's ``sim`` section, SimSpec's fields; ``substeps`` left out).
SIM_NAMES: tuple[str, ...] = (
    "controller",
    "swingup",
    "model",
    "x0",
    "duration",
    "dt",
    "impulse_time",
    "impulse",
    "quantize",
    "noise_std",
    "seed",
    "delay",
    "counts",
    "discrete",
    "estimator",
    "filter_hz",
    "observer_speed",
    "process_noise",
)
#: Command-line option names that differ from the export's: ``--r`` is the LQR's R, ``--noise``.
ALIASES: dict[str, str] = {"r": "R", "noise": "noise_std"}
#: The lab's own names: a preset per step, the plant parameters (a table, like the export's
#: ``params`` section), the dashboard's scenario choice and the initial pendulum angle.
EXTRA_NAMES: tuple[str, ...] = ("preset", "params", "scenario", "alpha0_deg")


#: ``params = "identified"`` in a step's ``set``: the plant its lab's identify step fitted.
IDENTIFIED = "identified"
#: The parameters an identify step fits unless it says (``rip-dash identify --fit``).
IDENTIFY_FIT: tuple[str, ...] = ("Jeq", "eta", "Beq", "Bp")
_IDENTIFY_KEYS = {"recording", "fit", "model"}
_RECORDING_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}\.csv$")

#: Largest sweep a lab step may ask for [runs].
MAX_SWEEP_RUNS = 600
_SWEEP_KEYS = {
    "robustness": {"kind", "samples", "tolerance", "seed", "controllers"},
    "roa": {"kind", "controller", "controllers", "alpha_deg", "alpha_dot_deg", "theta_dot_deg"},
}


def _whole(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise LabInputError(f"sweep {name} must be a whole number from {lo} to {hi}, got {value!r}")
    return value


def _grid(value: Any, name: str) -> tuple[float, float, int]:
    parts = str(value).split(":") if isinstance(value, str) else []
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    except (IndexError, ValueError):
        raise LabInputError(
            f"sweep {name} must be a grid 'LO:HI:N', e.g. '-30:30:9', got {value!r}"
        ) from None
    if len(parts) != 3 or not (math.isfinite(lo) and math.isfinite(hi) and hi > lo and 2 <= n <= 100):
        raise LabInputError(f"sweep {name}: 'LO:HI:N' with finite LO < HI and N from 2 to 100, got {value!r}")
    return lo, hi, n


def _roa_controllers(sweep: Mapping[str, Any]) -> tuple[str, ...]:
    """A roa sweep's ``controllers`` list (empty: the one ``controller``), checked."""
    if "controllers" in sweep:
        if "controller" in sweep:
            raise LabInputError("a roa sweep takes 'controller' (one map) or 'controllers', not both")
        ctls = sweep["controllers"]
        ok = isinstance(ctls, list) and ctls and set(ctls) <= set(STABILISERS)
        if not ok or len(set(ctls)) < len(ctls):
            raise LabInputError(f"sweep controllers must be a list of distinct {', '.join(STABILISERS)}")
        return tuple(ctls)
    controller = sweep.get("controller", "lqr")
    if controller not in STABILISERS:
        raise LabInputError(f"sweep controller must be one of {', '.join(STABILISERS)}, got {controller!r}")
    return ()


def check_sweep(sweep: Any) -> dict[str, Any]:
    """A step's ``sweep`` table, checked and with its defaults.

    ``{kind = "robustness", samples = 40, tolerance = 20, seed = 0, controllers = [...]}``
    (tolerance in %, every stabiliser by default) or ``{kind = "roa", controller = "lqr",
    alpha_deg = "-40:40:9", alpha_dot_deg = "-400:400:9", theta_dot_deg = 0}`` (the grids
    in deg and deg/s).

    Raises
    ------
    LabInputError
        Not a table, an unknown kind or key, a bad value or more than :data:`MAX_SWEEP_RUNS` runs.
    """
    if not isinstance(sweep, Mapping):
        raise LabInputError('sweep must be a table such as { kind = "robustness", samples = 40 }')
    kind = sweep.get("kind")
    if kind not in _SWEEP_KEYS:
        raise LabInputError(f"sweep kind must be 'robustness' or 'roa', got {kind!r}")
    unknown = sorted(set(sweep) - _SWEEP_KEYS[kind])
    if unknown:
        raise LabInputError(
            f"unknown {kind} sweep key {unknown[0]!r}; the keys: {', '.join(sorted(_SWEEP_KEYS[kind]))}"
        )
    if kind == "robustness":
        ctls = sweep.get("controllers", list(STABILISERS))
        if not isinstance(ctls, list) or not ctls or not set(ctls) <= set(STABILISERS):
            raise LabInputError(f"sweep controllers must be a list of {', '.join(STABILISERS)}")
        samples = _whole(sweep.get("samples", 40), "samples", 1, MAX_SWEEP_RUNS // len(ctls))
        tol = sweep.get("tolerance", 20)
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not 0 <= tol < 100:
            raise LabInputError(f"sweep tolerance must be a percentage from 0 to 99, got {tol!r}")
        seed = _whole(sweep.get("seed", 0), "seed", 0, 2**31 - 1)
        return {
            "kind": kind,
            "samples": samples,
            "tolerance": float(tol),
            "seed": seed,
            "controllers": tuple(ctls),
        }
    controllers = _roa_controllers(sweep)
    alpha = _grid(sweep.get("alpha_deg", "-40:40:9"), "alpha_deg")
    alpha_dot = _grid(sweep.get("alpha_dot_deg", "-400:400:9"), "alpha_dot_deg")
    runs = alpha[2] * alpha_dot[2] * max(len(controllers), 1)
    if runs > MAX_SWEEP_RUNS:
        raise LabInputError(f"the sweep has {runs} runs (cells x controllers), more than {MAX_SWEEP_RUNS}")
    theta_dot = sweep.get("theta_dot_deg", 0.0)
    if isinstance(theta_dot, bool) or not isinstance(theta_dot, int | float) or not math.isfinite(theta_dot):
        raise LabInputError(f"sweep theta_dot_deg must be a number, got {theta_dot!r}")
    return {
        "kind": kind,
        "controller": sweep.get("controller", "lqr") if not controllers else None,
        "controllers": controllers,
        "alpha_deg": alpha,
        "alpha_dot_deg": alpha_dot,
        "theta_dot_deg": float(theta_dot),
    }


def _sweep_table(designs: Any, sim: Any, sweep: Mapping[str, Any]) -> dict[str, Any]:
    import numpy as np

    if sweep["kind"] == "robustness":
        from rip_dash.sweeps.robustness import robustness

        summary = robustness(
            designs,
            sim,
            sweep["controllers"],
            samples=sweep["samples"],
            tolerance=sweep["tolerance"],
            seed=sweep["seed"],
        )
        return {
            "robustness": {
                name: {
                    "success_rate": float(r["success_rate"]),
                    "successes": float(r["successes"]),
                    "n": float(r["n"]),
                    "settling_median": _none_nan(r["settling_time"]["median"]),
                    "peak_V_median": _none_nan(r["peak_voltage"]["median"]),
                }
                for name, r in summary.items()
            }
        }
    from rip_dash.sweeps.roa import region_of_attraction

    (a0, a1, na), (d0, d1, nd) = sweep["alpha_deg"], sweep["alpha_dot_deg"]

    def one(controller: str) -> dict[str, float]:
        region = region_of_attraction(
            designs,
            controller,
            np.linspace(a0, a1, na),
            np.linspace(d0, d1, nd),
            theta_dot_deg=sweep["theta_dot_deg"],
            spec=sim,
        )
        return {"area": float(region.area), "fraction": float(region.fraction), "cells": float(na * nd)}

    if sweep.get("controllers"):
        return {"roa": {c: one(c) for c in sweep["controllers"]}}
    return {"roa": one(sweep["controller"])}


def check_identify(value: Any, folder: Path) -> dict[str, Any]:
    """A step's ``identify`` table, checked: ``{recording = "rig.csv", fit = [...], model = "paper"}``.

    ``recording`` is a file name (letters, digits, ``_ . -``, ending ``.csv``; no folder)
    looked up in ``folder``, the lab file's own; ``fit`` the parameters fitted (a list or a
    comma-separated string, default :data:`IDENTIFY_FIT`), ``model`` the model replayed.

    Returns
    -------
    dict
        ``recording`` (the file's path), ``fit`` (tuple of names) and ``model``.

    Raises
    ------
    LabInputError
        Not a table, an unknown key, a bad name, a file that is not there.
    """
    if not isinstance(value, Mapping):
        raise LabInputError('identify must be a table such as { recording = "your-rig.csv" }')
    unknown = sorted(set(value) - _IDENTIFY_KEYS)
    if unknown:
        keys = ", ".join(sorted(_IDENTIFY_KEYS))
        raise LabInputError(f"unknown identify key {unknown[0]!r}; the keys: {keys}")
    name = value.get("recording")
    if not isinstance(name, str) or not _RECORDING_NAME.match(name):
        raise LabInputError(
            f"identify recording must be the name of a .csv file next to the lab (no folder), got {name!r}"
        )
    path = Path(folder) / name
    if not path.is_file():
        raise LabInputError(f"identify recording {name!r} is not next to the lab (in {folder})")
    fit = value.get("fit", list(IDENTIFY_FIT))
    if isinstance(fit, list) and not all(isinstance(n, str) for n in fit):
        raise LabInputError('identify fit must be a list of parameter names, e.g. ["Jeq", "eta"]')
    from rip_dash.identify.result import check_fit_names  # numba: only when a lab has an identify step

    try:
        names = check_fit_names(fit if isinstance(fit, str | list) else [fit])
    except RipDashError as exc:
        raise LabInputError(f"identify fit: {exc}") from None
    model = value.get("model", "paper")
    if model not in ("paper", "full"):
        raise LabInputError(f"identify model must be 'paper' or 'full', got {model!r}")
    return {"recording": path, "fit": names, "model": model}


@functools.lru_cache(maxsize=8)
def _fit(path: str, stamp: tuple[int, int], fit: tuple[str, ...], model: str, base: PlantParams) -> Any:
    from rip_dash.identify import identify
    from rip_dash.recording import read_recording

    return identify(read_recording(path), fit, base, model=model)


def identification(spec: Mapping[str, Any], base: PlantParams) -> Any:
    """The :class:`rip_dash.identify.Identification` of a checked identify step (:func:`check_identify`)
    from the plant ``base``, as ``rip-dash identify RECORDING --fit ...`` computes it.

    Kept for the process (the last 8, keyed by the file's path, size and modification time),
    so a lab's later steps and the dashboard do not fit again.

    Raises
    ------
    LabInputError
        The recording cannot be read or fitted.
    """
    path = Path(spec["recording"])
    try:
        st = path.stat()
        return _fit(str(path), (st.st_mtime_ns, st.st_size), tuple(spec["fit"]), spec["model"], base)
    except OSError as exc:
        raise LabInputError(f"identify: cannot read {path.name!r}: {exc.strerror or exc}") from None
    except RipDashError as exc:
        raise LabInputError(f"identify failed: {' '.join(str(exc).split())}") from None


def identify_table(fit: Any) -> dict[str, Any]:
    """The ``identify`` names of a step's results table (docs/labs.md): the fitted plant's
    ``params``, each fitted parameter's ``base``, ``std`` and ``ci95``, and the ``fit``'s quality."""
    from rip_dash.identify.result import param_value

    return {
        "params": {k: float(v) for k, v in fit.params.to_dict().items() if v is not None},
        "base": {n: float(param_value(fit.base, n)) for n in fit.names},
        "std": {n: float(fit.std[n]) for n in fit.names},
        "ci95": {n: (float(fit.ci95[n][0]), float(fit.ci95[n][1])) for n in fit.names},
        "fit": {
            "rmse_theta": float(fit.rmse_theta),
            "rmse_alpha": float(fit.rmse_alpha),
            "iterations": float(fit.iterations),
            "segments": float(fit.segments),
            "samples": float(fit.samples),
            "duration": float(fit.duration),
            "warnings": float(len(fit.warnings)),
        },
    }


def _none_nan(x: Any) -> float:
    return math.nan if x is None else float(x)


def set_names() -> tuple[str, ...]:
    """Every name a step's ``set`` accepts."""
    return DESIGN_NAMES + SIM_NAMES + tuple(ALIASES) + EXTRA_NAMES


def _canonical(settings: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in settings.items():
        name = ALIASES.get(key, key)
        if name in out:
            raise LabInputError(f"set gives {name!r} twice (as {key!r} too)")
        out[name] = value
    return out


def _seq(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def step_specs(
    preset: str, settings: Mapping[str, Any], *, identified: PlantParams | None = None
) -> tuple[str, PlantParams, DesignSpec, Any]:
    """The preset, plant, design and scenario of a step: ``preset`` changed by ``settings``.

    Unset design inputs are :func:`~rip_dash.design.default_design` of the plant, the
    scenario is the default one with the preset's encoder counts (as ``rip-dash simulate``).
    ``params = "identified"`` in ``settings`` makes ``identified`` the plant (the lab's
    identify step's fit: :func:`rip_dash.lab.grade.step_inputs` finds it).

    Raises
    ------
    LabInputError
        An unknown name or a value the engine refuses.
    """
    from rip_dash.sim.simulate import SimSpec  # numba kernel: only when a step is computed

    s = _canonical(settings)
    unknown = sorted(set(s) - set(set_names()))
    if unknown:
        raise LabInputError(f"unknown set name {unknown[0]!r}")
    preset = s.pop("preset", preset)
    if preset not in PRESETS:
        raise LabInputError(f"unknown preset {preset!r}; the presets: {', '.join(PRESETS)}")
    try:
        params = load_preset(preset)
        plant = s.pop("params", {})
        if plant == IDENTIFIED:
            if identified is None:
                raise LabInputError('params = "identified" needs an identify step at or before this step')
            params, plant = identified, {}
        if not isinstance(plant, Mapping) or not set(plant) <= set(PARAM_INFO):
            raise LabInputError(
                f'params must be "identified" or a table of plant parameters: {", ".join(PARAM_INFO)}'
            )
        if plant:
            params = params.replace(**dict(plant))
        design = default_design(load_preset(preset))
        design_changes = {k: _seq(v) for k, v in s.items() if k in DESIGN_NAMES}
        if design_changes.get("poles") is not None:
            design_changes["poles"] = tuple(
                complex(*p) if isinstance(p, tuple) else p for p in design_changes["poles"]
            )
        design = design.replace(**design_changes) if design_changes else design
        sim_changes = {k: _seq(v) for k, v in s.items() if k in SIM_NAMES}
        scenario = s.get("scenario")
        if scenario is not None:
            if scenario not in ("balance", "swingup"):
                raise LabInputError(f"scenario must be 'balance' or 'swingup', got {scenario!r}")
            sim_changes["swingup"] = scenario == "swingup"
        sim = SimSpec(counts=preset_info(preset).encoder_counts)
        if "alpha0_deg" in s:
            x0 = list(sim_changes.get("x0", sim.x0))
            x0[1] = math.radians(float(s["alpha0_deg"]))
            sim_changes["x0"] = tuple(x0)
        sim = sim.replace(**sim_changes) if sim_changes else sim
    except LabInputError:
        raise
    except (RipDashError, TypeError, ValueError) as exc:
        raise LabInputError(" ".join(str(exc).split())) from None
    return preset, params, design, sim


def _num(x: Any) -> Any:
    c = complex(x)
    return c.real if c.imag == 0.0 else c


def _vec(a: Any) -> tuple[Any, ...]:
    import numpy as np

    return tuple(_num(v) for v in np.asarray(a).ravel())


def _mat(a: Any) -> tuple[tuple[Any, ...], ...]:
    import numpy as np

    return tuple(_vec(row) for row in np.atleast_2d(np.asarray(a)))


def _gains(sf: Any) -> dict[str, Any]:
    return {"K": _vec(sf.K), "poles": _vec(sf.poles)}


def _design_tables(designs: Any) -> dict[str, Any]:
    import numpy as np

    from rip_dash.design import sorted_eigvals

    ol = sorted_eigvals(designs.A)
    pid, su, disc = designs.pid, designs.swingup, designs.discrete
    table: dict[str, Any] = {
        "plant": {
            "A": _mat(designs.A),
            "B": _vec(designs.B),
            "open_loop_poles": _vec(ol),
            "unstable_pole": float(np.max(np.real(ol))),
            "params": {k: float(v) for k, v in designs.params.to_dict().items() if v is not None},
        },
        "fsf": {**_gains(designs.fsf), "omega0": float(designs.spec.omega0)},
        "lqr": {**_gains(designs.lqr), "q": _vec(designs.spec.q), "R": float(designs.spec.R)},
        "pid": {
            **{k: float(getattr(pid, k)) for k in ("ts", "Ki", "za", "zb", "Ko", "zc")},
            **{
                k: float(getattr(pid, k))
                for k in ("gain_margin_db", "phase_margin_deg", "w_gain_cross", "w_phase_cross")
            },
            "closed_loop_poles": _vec(pid.closed_loop_poles),
            "inner_poles": _vec(pid.inner_poles),
            "spectral_radius": float(np.max(np.abs(pid.closed_loop_poles))),
            "stable": 1.0 if pid.stable else 0.0,
        },
        "swingup": {
            **{k: float(getattr(su, k)) for k in ("Kp", "Kd", "wn", "energy_gain", "energy_target")},
            "poles": _vec(su.poles),
            "catch_enter_deg": float(designs.spec.catch_enter_deg),
            "catch_exit_deg": float(designs.spec.catch_exit_deg),
            "accel_max": float(designs.spec.accel_max),
        },
    }
    if disc is not None:
        table["discrete"] = {
            "ts": float(disc.ts),
            "delay": float(disc.delay),
            "fsf": _gains(disc.fsf),
            "lqr": _gains(disc.lqr),
        }
    return table


def results_table(
    params: PlantParams,
    design: DesignSpec,
    sim: Any,
    sweep: Mapping[str, Any] | None = None,
    identified: Any = None,
) -> dict[str, Any]:
    """The table of one step: ``plant``, ``fsf``, ``lqr``, ``pid``, ``swingup``, ``discrete``,
    ``metrics.<controller>`` (each stabiliser that could be simulated), ``problems``, with
    a ``sweep`` (checked by :func:`check_sweep`) ``robustness`` or ``roa``, and with an
    :func:`identification` ``identified`` its :func:`identify_table` as ``identify``.

    Raises
    ------
    LabInputError
        If the design fails.
    """
    from rip_dash.results.evaluation import compute  # numba kernel: only when a step is computed

    try:
        results = compute(params, design, sim)
    except RipDashError as exc:
        raise LabInputError(f"design failed: {' '.join(str(exc).split())}") from None
    designs = results.designs
    table = _design_tables(designs)
    from rip_dash.results.metrics import metric_row

    metrics = {key: metric_row(results.tables[key], run) for key, run in results.runs.items()}
    problems = {key: results.problems[key] for key in STABILISERS if key not in results.runs}
    table["metrics"] = metrics
    table["problems"] = problems
    if identified is not None:
        table["identify"] = identify_table(identified)
    if sweep is not None:
        try:
            table.update(_sweep_table(designs, sim, sweep))
        except RipDashError as exc:
            raise LabInputError(f"sweep failed: {' '.join(str(exc).split())}") from None
    return table
