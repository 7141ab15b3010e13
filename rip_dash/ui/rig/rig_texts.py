"""The Rig tab's text: the comparison line, the fit's progress and its table (markdown).

Pure functions of the engine's results (:class:`rip_dash.identify.Comparison`,
:class:`~rip_dash.identify.FitProgress`, :class:`~rip_dash.identify.Identification`);
nothing here computes a model.
"""

from __future__ import annotations

import math
import re

from rip_dash.identify import Comparison, FitProgress, Identification
from rip_dash.plant.params import PARAM_INFO
from rip_dash.recording import Recording

__all__ = [
    "comparison_markdown",
    "escape",
    "fit_markdown",
    "fit_percent",
    "progress_markdown",
    "rig_name",
    "safe_name",
    "unit",
]

_SHOWN_NAME = 80  # an uploaded file's name is shown at most this long
_MARKDOWN = re.compile(r"([\\`*_\[\]<>|#])")
_UNITS = {"kg m^2": "kg m²", "-": ""}


def safe_name(name: object) -> str:
    """An uploaded file's name fit to show: printable, one line, at most 80 characters."""
    text = "".join(c if c.isprintable() else " " for c in str(name)).strip() or "recording"
    return text if len(text) <= _SHOWN_NAME else text[:_SHOWN_NAME] + "…"


def escape(text: str) -> str:
    """``text`` with markdown's special characters escaped (a file name, an error message)."""
    return _MARKDOWN.sub(r"\\\1", text)


def rig_name(recording_name: str) -> str:
    """The name of the preset fitted to a recording: ``rig-<file stem>``, in ``[A-Za-z0-9._-]``."""
    stem = recording_name.rsplit("/", 1)[-1]
    stem = stem[: -len(".csv")] if stem.lower().endswith(".csv") else stem
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._-")[:40] or "recording"
    return f"rig-{stem}"


def unit(name: str) -> str:
    """A parameter's unit as the page shows it (``kg m²``; empty for a pure number)."""
    unit = PARAM_INFO[name][0]
    return _UNITS.get(unit, unit)


def _rad(x: float) -> str:
    return f"{x:.3g} rad ({math.degrees(x):.3g}°)"


def comparison_markdown(label: str, recording: Recording, cmp: Comparison) -> str:
    """Sim against hardware: the current plant's replay of the recording and its RMSE."""
    how = (
        "one open-loop replay from the recorded initial state"
        if cmp.segments == 1
        else f"replayed in {cmp.segments} segments of {recording.duration / cmp.segments:.3g} s, each from "
        "the recorded state at its start (the pendulum is upright: one open-loop replay would diverge)"
    )
    return (
        f"**{escape(recording.name)}**: {recording.n} samples over {recording.duration:.4g} s. "
        f"The current plant ({escape(label)}, {cmp.model} model) driven by the recorded voltage: "
        f"RMSE θ = {_rad(cmp.rmse_theta)}, α = {_rad(cmp.rmse_alpha)}; {how}."
    )


def fit_percent(iteration: int) -> float:
    """The progress bar of a running fit [%]: an estimate, as the optimiser's iterations are not
    known in advance (a fit takes about 5 to 15): 63 % after 5 iterations, never above 95 % until
    the fit ends (then 100)."""
    return min(95.0, 100.0 * (1.0 - math.exp(-max(iteration, 0) / 5.0)))


def progress_markdown(names: tuple[str, ...], p: FitProgress) -> str:
    """The status line of a running fit: iteration, cost (as RMSE), model runs, time."""
    return (
        f"⏳ fitting {', '.join(names)}: iteration {p.iteration}, cost RMSE θ {p.rmse_theta:.3g} rad, "
        f"α {p.rmse_alpha:.3g} rad; {p.evaluations} model runs, {p.elapsed:.1f} s"
    )


def _interval(value: float, lo: float, hi: float) -> str:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "not determined"
    rel = (hi - lo) / 2 / abs(value) * 100 if value != 0 else math.inf
    spread = f" (±{rel:.2g} %)" if math.isfinite(rel) else ""
    return f"[{lo:.5g}, {hi:.5g}]{spread}"


def fit_markdown(res: Identification, before: Comparison, base_label: str) -> str:
    """The fitted values with their 95 % intervals, the RMSE before and after, the warnings."""
    start = res.to_dict()["base"]
    lines = [
        f"**Fit of {escape(res.recording)}** ({res.model} model, from {escape(base_label)}): "
        f"{res.iterations} iterations, {res.evaluations} model runs, {res.elapsed:.1f} s.",
        "",
        "| | start | fitted | 95 % interval | unit |",
        "|---|---|---|---|---|",
    ]
    for name, value in res.fitted.items():
        lo, hi = res.ci95[name]
        lines.append(
            f"| {name} | {start[name]:.5g} | **{value:.5g}** | {_interval(value, lo, hi)} | {unit(name)} |"
        )
    lines += [
        "",
        f"RMSE θ: {before.rmse_theta:.3g} → **{res.rmse_theta:.3g}** rad; "
        f"α: {before.rmse_alpha:.3g} → **{res.rmse_alpha:.3g}** rad (current plant → fitted).",
    ]
    lines += [f"⚠ {escape(w)}" for w in res.warnings]
    return "\n".join(lines)
