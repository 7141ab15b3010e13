"""What an identification gives: its progress reports, its result (:class:`Identification`,
with the fitted replay and the preset file), and the names that can be fitted.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from rip_dash.identify.replay import Comparison, IdentifyError, compare
from rip_dash.plant.params import PARAM_INFO, PlantParams
from rip_dash.recording import Recording

__all__ = [
    "FITTABLE",
    "X0_NAMES",
    "FitCancelled",
    "FitProgress",
    "Identification",
    "check_fit_names",
    "json_ready",
    "param_value",
]

#: Parameters that are never fitted, and why.
_NOT_FITTED: dict[str, str] = {
    "g": "g is not fitted: gravity is known",
    "Vmax": "Vmax is not fitted: the replay applies the recorded voltage, so the limit never acts",
}
#: Parameters :func:`identify` can fit: every :class:`PlantParams` field but ``g`` and ``Vmax``.
FITTABLE: tuple[str, ...] = tuple(name for name in PARAM_INFO if name not in _NOT_FITTED)

X0_NAMES = ("theta0", "alpha0", "theta_dot0", "alpha_dot0")


class FitCancelled(Exception):
    """The fit was stopped by its ``cancel`` callable."""


@dataclass(frozen=True, slots=True)
class FitProgress:
    """Where a running fit is, passed to the ``progress`` callable after each iteration.

    Attributes
    ----------
    iteration : int
        Jacobian evaluations so far (1 at the start point).
    evaluations : int
        Model runs (replays) so far.
    values : dict of str to float
        The current value of each fitted parameter, in its unit.
    rmse_theta, rmse_alpha : float
        RMSE of the current replay against the recording [rad].
    elapsed : float
        Seconds since the fit started.
    """

    iteration: int
    evaluations: int
    values: dict[str, float]
    rmse_theta: float
    rmse_alpha: float
    elapsed: float


@dataclass(frozen=True, slots=True)
class Identification:
    """The outcome of :func:`identify`.

    Attributes
    ----------
    names : tuple of str
        The fitted parameters, in the order asked.
    base, params : PlantParams
        The plant the fit started from, and the fitted plant (``base`` with the fitted values).
    std : dict of str to float
        Standard error of each fitted value, in its unit (``inf``: not identifiable).
    ci95 : dict of str to (float, float)
        95 % confidence interval of each fitted value.
    x0 : tuple of 4 float
        Initial state of the replay [rad, rad, rad/s, rad/s] (fitted unless ``x0_fitted`` is False).
    x0_fitted : bool
    horizon : float
        Replay horizon [s] (``inf``: the whole recording in one replay).
    segments : int
        Replays the recording was split into (each from its own fitted start).
    rmse_theta, rmse_alpha : float
        RMSE of the fitted replay against the recording [rad].
    model : str
    iterations, evaluations : int
        Jacobian evaluations and model runs.
    elapsed : float
        Seconds the fit took.
    message : str
        The optimiser's reason for stopping.
    warnings : tuple of str
    recording : str
        The recording's name; ``samples`` and ``duration`` [s] its size.
    segment_x0 : tuple of tuples of 4 float
        The start state of every replay segment (``x0`` is the first): with ``params``,
        ``horizon`` and ``model`` they reproduce the fitted replay (:meth:`compare`).
    """

    names: tuple[str, ...]
    base: PlantParams
    params: PlantParams
    std: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    x0: tuple[float, float, float, float]
    x0_fitted: bool
    horizon: float
    segments: int
    rmse_theta: float
    rmse_alpha: float
    model: str
    iterations: int
    evaluations: int
    elapsed: float
    message: str
    warnings: tuple[str, ...]
    recording: str
    samples: int
    duration: float
    segment_x0: tuple[tuple[float, float, float, float], ...] = ()

    @property
    def fitted(self) -> dict[str, float]:
        """Each fitted parameter's value, in its unit."""
        return {name: float(getattr(self.params, name)) for name in self.names}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping: ``fitted``, ``params`` (the whole set), ``rmse``, ``ci95``, ...

        ``fitted`` maps name to value, ``params`` is the fitted plant's
        :meth:`PlantParams.to_dict`, ``rmse`` has ``theta`` and ``alpha`` [rad]; ``ci95``
        maps name to ``[low, high]`` and ``std`` to the standard error.
        """
        return {
            "fitted": self.fitted,
            "params": self.params.to_dict(),
            "rmse": {"theta": self.rmse_theta, "alpha": self.rmse_alpha},
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "std": dict(self.std),
            "base": {name: param_value(self.base, name) for name in self.names},
            "x0": dict(zip(X0_NAMES, self.x0, strict=True)),
            "x0_fitted": self.x0_fitted,
            "horizon": self.horizon if math.isfinite(self.horizon) else None,
            "segments": self.segments,
            "model": self.model,
            "recording": {"name": self.recording, "samples": self.samples, "duration": self.duration},
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "elapsed": self.elapsed,
            "message": self.message,
            "warnings": list(self.warnings),
        }

    def to_preset(
        self, name: str, *, base_label: str = "", encoder_counts: int = 4096, when: datetime | None = None
    ) -> dict[str, Any]:
        """The fitted plant as a preset file's mapping (the format of ``rip_dash/data/presets``).

        :func:`rip_dash.plant.params.load_preset`, ``--params`` and the dashboard's load read it. Its
        ``source`` says it was identified from which recording, when, and what the fit gave;
        ``model`` names the model it was fitted on (``--params`` simulates that model);
        ``identified`` holds :meth:`to_dict` but the parameters.

        Parameters
        ----------
        name : str
            The preset's name.
        base_label : str
            What the fit started from (a preset name or file), for the description.
        encoder_counts : int
            Encoder counts per revolution of the rig (the base preset's).
        when : datetime, optional
            When it was identified (default: now, UTC).
        """
        when = datetime.now(UTC) if when is None else when
        stamp = when.isoformat(timespec="seconds")
        names = ", ".join(self.names)
        start = f" starting from {base_label!r}" if base_label else ""
        gives = "; ".join(
            f"{k} = {v:.6g} {PARAM_INFO[k][0]} (95 % CI {lo:.6g} to {hi:.6g})"
            for k, v in self.fitted.items()
            for lo, hi in [self.ci95[k]]
        )
        info = self.to_dict()
        del info["params"]
        return {
            "name": name,
            "description": (
                f"Identified by rip-dash identify from the recording {self.recording!r} "
                f"({self.samples} samples, {self.duration:g} s) on the {self.model!r} model{start}: "
                f"fitted {names}."
            ),
            "encoder_counts": encoder_counts,
            "source": [
                {
                    "title": "rip-dash identify",
                    "document": f"recording {self.recording}",
                    "section": f"least-squares fit of {names} ({self.model} model), {stamp}",
                    "gives": f"{gives}; RMSE theta {self.rmse_theta:.3g} rad, "
                    f"alpha {self.rmse_alpha:.3g} rad",
                }
            ],
            "model": self.model,
            "identified": {"when": stamp, **info},
            "params": self.params.to_dict(),
        }

    def to_preset_json(
        self, name: str, *, base_label: str = "", encoder_counts: int = 4096, when: datetime | None = None
    ) -> str:
        """:meth:`to_preset` as the text of a JSON file (what ``rip-dash identify -o`` writes).

        Non-finite numbers (the infinite interval of a parameter the recording does not
        determine) are written as ``null``: JSON has no infinity.
        """
        preset = self.to_preset(name, base_label=base_label, encoder_counts=encoder_counts, when=when)
        return json.dumps(json_ready(preset), indent=2, allow_nan=False) + "\n"

    def compare(self, recording: Recording) -> Comparison:
        """The fitted replay of ``recording`` and its RMSE (equal to :attr:`rmse_theta`, :attr:`rmse_alpha`).

        ``recording`` must be the one fitted (same samples); the replay restarts every
        :attr:`horizon` seconds from the fitted :attr:`segment_x0`.
        """
        if recording.n != self.samples or len(self.segment_x0) == 0:
            raise IdentifyError(
                f"{recording.name}: not the recording this fit was made on ({self.samples} samples)"
            )
        return compare(self.params, recording, x0=self.segment_x0, model=self.model, horizon=self.horizon)


def check_fit_names(names: str | Iterable[str]) -> tuple[str, ...]:
    """The parameter names to fit, checked: a comma-separated string or a sequence of names.

    Raises
    ------
    IdentifyError
        No name, an unknown name, ``g`` or ``Vmax`` (:data:`FITTABLE`), or a name twice.
    """
    if isinstance(names, str):
        names = [part.strip() for part in names.split(",")]
    try:
        out = tuple(names)
    except TypeError:
        raise IdentifyError("the parameters to fit must be names, e.g. Jeq,eta,Beq,Bp") from None
    out = tuple(n for n in out if n != "")
    if not out:
        raise IdentifyError(f"name at least one parameter to fit; fittable: {', '.join(FITTABLE)}")
    for n in out:
        if not isinstance(n, str):
            raise IdentifyError(f"parameter names must be strings, got {n!r}")
        if n in _NOT_FITTED:
            raise IdentifyError(_NOT_FITTED[n])
        if n not in PARAM_INFO:
            raise IdentifyError(f"unknown parameter {n!r} to fit; fittable: {', '.join(FITTABLE)}")
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise IdentifyError(f"parameter {dup[0]!r} is named twice in the parameters to fit")
    return out


def json_ready(value: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist"):  # numpy array or scalar
        return json_ready(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def param_value(params: PlantParams, name: str) -> float:
    """A parameter's value, an absent ``lp``/``Jp`` as the uniform rod's."""
    if name == "lp":
        return params.l_com
    if name == "Jp":
        return params.J_com
    return float(getattr(params, name))
