"""Loading a JSON export (or a preset file) back: preset, plant, design and simulation inputs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rip_dash.design import DesignError, DesignSpec
from rip_dash.export.payload import (
    ExportError,
)
from rip_dash.plant.params import ParamError, PlantParams
from rip_dash.results.stored import StoredDesign, StoredDesignError, stored_from_list

if TYPE_CHECKING:  # imported lazily: the simulator pulls in its numba kernel
    from rip_dash.sim.simulate import SimSpec

__all__ = ["LoadedState", "load_json"]


@dataclass(frozen=True, slots=True)
class LoadedState:
    """Everything :func:`load_json` restores from a JSON export.

    Attributes
    ----------
    preset : str
        Name of the preset the parameters came from (informational).
    params : PlantParams
        Plant parameters.
    design : DesignSpec
        Design inputs.
    sim : SimSpec
        Simulation inputs (defaults, with the file's model, when it had none).
    stored : tuple of StoredDesign
        The file's stored designs (:mod:`rip_dash.results.stored`; none in a file without a ``stored`` list).
    """

    preset: str
    params: PlantParams
    design: DesignSpec
    sim: SimSpec
    stored: tuple[StoredDesign, ...] = ()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def load_json(text: str) -> LoadedState:
    """Restore preset, parameters, design and simulation inputs from JSON.

    Reads what ``export_text("json", ...)`` (or ``rip-dash design --json``)
    writes; a preset file ``{"params": {...}}`` is accepted too, and its
    design and simulation inputs are then the defaults. Result fields of an
    export (gains, poles) are ignored: they are recomputed from the inputs.

    Raises
    ------
    ExportError
        Invalid JSON, a missing or malformed section, or an invalid value, with
        a one-line message.
    """
    from rip_dash.sim.simulate import SimError, SimSpec  # lazily: see the imports above

    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ExportError(f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    except (TypeError, ValueError) as exc:
        raise ExportError(f"not valid JSON: {_one_line(exc)}") from None
    if not isinstance(data, dict):
        raise ExportError("expected a JSON object with a 'params' section")
    if "params" not in data:
        raise ExportError("the JSON has no 'params' section (is it a rip-dash export or preset file?)")
    preset = data.get("preset", data.get("name", "custom"))
    if not isinstance(preset, str):
        raise ExportError(f"'preset' must be a string, got {preset!r}")
    sections: dict[str, Any] = {}
    for key in ("params", "design", "sim"):
        value = data.get(key)
        if value is not None and not isinstance(value, dict):
            raise ExportError(f"'{key}' must be a JSON object, got {type(value).__name__}")
        sections[key] = value
    model = data.get("model")
    if model is not None and not isinstance(model, str):
        raise ExportError(f"'model' must be a string, got {model!r}")
    try:
        params = PlantParams.from_dict(sections["params"])
    except (ParamError, TypeError, ValueError) as exc:
        raise ExportError(f"invalid params: {_one_line(exc)}") from None
    try:
        design = DesignSpec() if sections["design"] is None else DesignSpec.from_dict(sections["design"])
    except (DesignError, TypeError, ValueError) as exc:
        raise ExportError(f"invalid design inputs: {_one_line(exc)}") from None
    try:
        if sections["sim"] is not None:
            sim = SimSpec.from_dict(sections["sim"])
        else:
            sim = SimSpec() if model is None else SimSpec(model=model)
    except (SimError, TypeError, ValueError) as exc:
        raise ExportError(f"invalid simulation inputs: {_one_line(exc)}") from None
    seed = getattr(sim, "seed", 0)  # SimSpec leaves the noise seed unchecked; numpy would fail later
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ExportError(f"invalid simulation inputs: seed must be a whole number >= 0, got {seed!r}")
    try:
        stored = stored_from_list(data.get("stored"))
    except StoredDesignError as exc:
        raise ExportError(f"invalid stored designs: {_one_line(exc)}") from None
    return LoadedState(preset=preset, params=params, design=design, sim=sim, stored=stored)
