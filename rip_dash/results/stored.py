"""Stored designs, compared side by side: what the dashboard's *Store design* keeps.

A :class:`StoredDesign` is an immutable snapshot of one design under a name: the design
inputs (:class:`~rip_dash.design.DesignSpec`), the scenario (:class:`~rip_dash.sim.simulate.SimSpec`)
and the plant (:class:`~rip_dash.plant.params.PlantParams` and the name of the preset it came from).
:func:`compare` evaluates a list of them through :func:`rip_dash.results.evaluation.compute` (the
dashboard's and the lab's one path, with its shared run cache) into :class:`ComparisonRow` s:
for each design the gains of the FSF, the LQR and the PID, their closed-loop poles and the
Table 1 metrics of each controller's run, in the order given.

:data:`PAPER_Q` holds the paper's four LQR weightings (section IV, the comparison behind its
Fig. 13) and :func:`paper_designs` makes them stored designs on given base inputs.

No viser: ``rip-dash compare``, ``rip-dash report --q`` and the dashboard's stored designs
(:mod:`rip_dash.ui.compare`) all use this module.
"""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rip_dash.controllers import STABILISERS
from rip_dash.design import DesignSpec
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams

if TYPE_CHECKING:  # imported lazily: the simulator pulls in its numba kernel
    from rip_dash.results.evaluation import Results
    from rip_dash.sim.simulate import SimSpec

__all__ = [
    "MAX_NAME",
    "MAX_STORED",
    "PAPER_Q",
    "PAPER_R",
    "ComparisonRow",
    "StoredDesign",
    "StoredDesignError",
    "check_name",
    "check_stored",
    "compare",
    "paper_designs",
    "stored_from_list",
    "stored_to_list",
]

#: Most designs stored (and compared) at once.
MAX_STORED = 8
#: Longest name of a stored design [characters], after trimming.
MAX_NAME = 32

#: The paper's four LQR weightings (Kumar & Rao, section IV; its Fig. 13): name -> Q diagonal.
PAPER_Q: tuple[tuple[str, tuple[float, float, float, float]], ...] = (
    ("Q1", (6.0, 1.0, 1.0, 0.0)),
    ("Q2", (1.0, 1.0, 1.0, 1.0)),
    ("Q3", (6.0, 10.0, 1.0, 0.0)),
    ("Q4", (5.0, 20.0, 1.0, 0.0)),
)
#: The paper's R of all four.
PAPER_R = 1.0


class StoredDesignError(RipDashError):
    """A stored design's name, a list of them or a saved one that is invalid (one-line message)."""


def check_name(name: Any, taken: Iterable[str] = ()) -> str:
    """``name`` trimmed (inner runs of white space made one space), if it can name a stored design.

    Raises
    ------
    StoredDesignError
        Not text, empty, longer than :data:`MAX_NAME`, holding control characters, or
        (compared without case) one of ``taken``.
    """
    if not isinstance(name, str):
        raise StoredDesignError(f"a design's name must be text, got {type(name).__name__}")
    text = " ".join(name.split())
    if not text:
        raise StoredDesignError("give the design a name")
    if len(text) > MAX_NAME:
        raise StoredDesignError(f"a design's name is at most {MAX_NAME} characters, got {len(text)}")
    if any(unicodedata.category(c).startswith("C") for c in text):
        raise StoredDesignError("a design's name cannot hold control characters")
    if text.casefold() in {t.casefold() for t in taken}:
        raise StoredDesignError(f"a design named {text!r} is already stored")
    return text


@dataclass(frozen=True, slots=True)
class StoredDesign:
    """One design kept under a name: design inputs, scenario and plant.

    Parameters
    ----------
    name : str
        Checked by :func:`check_name` (trimmed).
    design : DesignSpec
        Every design input (FSF, LQR, PID, swing-up, sampling).
    sim : SimSpec
        The scenario (its ``controller`` is replaced by each controller compared).
    params : PlantParams
        The plant.
    preset : str
        Name of the preset (or fitted, loaded plant) ``params`` came from (informational).
    """

    name: str
    design: DesignSpec
    sim: SimSpec
    params: PlantParams
    preset: str = "custom"

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", check_name(self.name))
        if not isinstance(self.design, DesignSpec) or not isinstance(self.params, PlantParams):
            raise StoredDesignError("a stored design needs a DesignSpec and a PlantParams")
        if not isinstance(self.preset, str):
            raise StoredDesignError(f"a stored design's preset must be text, got {self.preset!r}")

    def renamed(self, name: str) -> StoredDesign:
        """The same design under another name."""
        return StoredDesign(name, self.design, self.sim, self.params, self.preset)

    def on(self, params: PlantParams, sim: SimSpec, preset: str | None = None) -> StoredDesign:
        """The same design inputs on another plant and scenario."""
        return StoredDesign(self.name, self.design, sim, params, self.preset if preset is None else preset)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``name``, ``preset``, ``params``, ``design``, ``sim`` (the export's sections)."""
        return {
            "name": self.name,
            "preset": self.preset,
            "params": self.params.to_dict(),
            "design": self.design.to_dict(),
            "sim": self.sim.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Any) -> StoredDesign:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        StoredDesignError
            A missing or malformed section or an invalid value, naming the design.
        """
        from rip_dash.sim.simulate import SimSpec

        if not isinstance(data, Mapping):
            raise StoredDesignError(f"a stored design must be a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - {"name", "preset", "params", "design", "sim"})
        if unknown:
            raise StoredDesignError(f"unknown stored design key {str(unknown[0])[:40]!r}")
        name = check_name(data.get("name"))
        try:
            for key in ("params", "design", "sim"):
                if not isinstance(data.get(key), dict):
                    raise StoredDesignError(f"its '{key}' must be a JSON object")
            return cls(
                name,
                DesignSpec.from_dict(data["design"]),
                SimSpec.from_dict(data["sim"]),
                PlantParams.from_dict(data["params"]),
                data.get("preset", "custom"),
            )
        except (RipDashError, TypeError) as exc:
            raise StoredDesignError(f"stored design {name!r}: {' '.join(str(exc).split())}") from None


def check_stored(stored: Sequence[StoredDesign]) -> tuple[StoredDesign, ...]:
    """``stored`` as a tuple, if it is at most :data:`MAX_STORED` designs with distinct names.

    Raises
    ------
    StoredDesignError
        More than :data:`MAX_STORED` designs, something that is not a :class:`StoredDesign`, or
        two with the same name (compared without case).
    """
    items = tuple(stored)
    if len(items) > MAX_STORED:
        raise StoredDesignError(f"at most {MAX_STORED} designs can be stored, got {len(items)}")
    seen: list[str] = []
    for item in items:
        if not isinstance(item, StoredDesign):
            raise StoredDesignError(f"expected stored designs, got {type(item).__name__}")
        check_name(item.name, seen)
        seen.append(item.name)
    return items


def stored_to_list(stored: Sequence[StoredDesign]) -> list[dict[str, Any]]:
    """The JSON export's ``stored`` list."""
    return [s.to_dict() for s in check_stored(stored)]


def stored_from_list(data: Any) -> tuple[StoredDesign, ...]:
    """Stored designs from the JSON export's ``stored`` list (None: none).

    Raises
    ------
    StoredDesignError
        Not a list, more than :data:`MAX_STORED`, or an invalid entry.
    """
    if data is None:
        return ()
    if not isinstance(data, list):
        raise StoredDesignError(f"'stored' must be a list, got {type(data).__name__}")
    if len(data) > MAX_STORED:
        raise StoredDesignError(f"at most {MAX_STORED} designs can be stored, got {len(data)}")
    return check_stored([StoredDesign.from_dict(d) for d in data])


def paper_designs(
    params: PlantParams, design: DesignSpec, sim: SimSpec, preset: str = "custom"
) -> tuple[StoredDesign, ...]:
    """The paper's four Q matrices (:data:`PAPER_Q`, R = :data:`PAPER_R`) on ``design``'s other inputs."""
    return tuple(
        StoredDesign(name, design.replace(q=q, R=PAPER_R), sim, params, preset) for name, q in PAPER_Q
    )


@dataclass(frozen=True)
class ComparisonRow:
    """One stored design, evaluated.

    Attributes
    ----------
    stored : StoredDesign
        What was evaluated (its plant and scenario are the ones simulated).
    results : Results
        The engine's evaluation (designs, runs, Table 1 tables, problems).
    gains : dict
        ``fsf``, ``lqr``: K [V/rad, V/rad, V s/rad, V s/rad]; ``pid``: (Ki, za, zb, Ko, zc).
    poles : dict
        Closed-loop poles: ``fsf``, ``lqr`` in s [1/s], ``pid`` in z.
    metrics : dict
        Controller -> :func:`metric_row` of its run (each controller simulated).
    problems : dict
        Controller -> a one-line warning (a diverged run, one not simulated).
    """

    stored: StoredDesign
    results: Results
    gains: dict[str, tuple[float, ...]] = field(default_factory=dict)
    poles: dict[str, tuple[complex, ...]] = field(default_factory=dict)
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    problems: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.stored.name

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: name, q, R, gains, poles as ``[re, im]`` pairs, metrics (NaN as None), problems."""
        return {
            "name": self.name,
            "q": list(self.stored.design.q),
            "r": self.stored.design.R,
            "gains": {k: list(v) for k, v in self.gains.items()},
            "poles": {k: [[p.real, p.imag] for p in v] for k, v in self.poles.items()},
            "metrics": {k: {n: _finite(x) for n, x in m.items()} for k, m in self.metrics.items()},
            "problems": dict(self.problems),
        }


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _row(stored: StoredDesign, results: Results) -> ComparisonRow:
    d = results.designs
    pid = d.pid
    gains = {
        "fsf": tuple(float(k) for k in d.fsf.K),
        "lqr": tuple(float(k) for k in d.lqr.K),
        "pid": (float(pid.Ki), float(pid.za), float(pid.zb), float(pid.Ko), float(pid.zc)),
    }
    poles = {
        "fsf": tuple(complex(p) for p in d.fsf.poles),
        "lqr": tuple(complex(p) for p in d.lqr.poles),
        "pid": tuple(complex(p) for p in pid.closed_loop_poles),
    }
    from rip_dash.results.metrics import metric_row

    metrics = {k: metric_row(results.tables[k], run) for k, run in results.runs.items()}
    return ComparisonRow(stored, results, gains, poles, metrics, dict(results.problems))


def compare(
    stored: Sequence[StoredDesign],
    *,
    controllers: Iterable[str] = STABILISERS,
    params: PlantParams | None = None,
    sim: SimSpec | None = None,
    compute: Callable[..., Results] | None = None,
) -> list[ComparisonRow]:
    """Evaluate stored designs, one :class:`ComparisonRow` each, in the order given.

    Parameters
    ----------
    stored : sequence of StoredDesign
        At most :data:`MAX_STORED`, with distinct names.
    controllers : iterable of str
        The controllers simulated for each design (default: every stabiliser).
    params, sim : optional
        Evaluate every design on this plant and scenario instead of its own (the dashboard
        compares stored designs on the current ones).
    compute : callable, optional
        ``compute(params, design, sim, controllers) -> Results``; default
        :func:`rip_dash.results.evaluation.compute` (the dashboard passes its own seam).

    Raises
    ------
    StoredDesignError
        Too many designs, a duplicate name, or a design that fails (named).
    """
    if compute is None:
        from rip_dash.results.evaluation import compute  # numba kernel: only when something is compared
    items = check_stored(stored)
    ctl = tuple(controllers)
    rows = []
    for item in items:
        if params is not None or sim is not None:
            item = item.on(item.params if params is None else params, item.sim if sim is None else sim)
        try:
            results = compute(item.params, item.design, item.sim, ctl)
        except RipDashError as exc:
            raise StoredDesignError(f"design {item.name!r}: {' '.join(str(exc).split())}") from None
        rows.append(_row(item, results))
    return rows


#: The comparison's Table 1 columns: flat metric name -> (header, decimals).
METRIC_COLUMNS: dict[str, tuple[str, int]] = {
    "theta_settling": ("θ settling [s]", 3),
    "alpha_settling": ("α settling [s]", 3),
    "alpha_overshoot": ("α overshoot [%]", 1),
    "alpha_rise": ("α rise [s]", 3),
    "alpha_ss_error": ("α ss error [°]", 4),
    "peak_V": ("peak |V| [V]", 2),
}


def comparison_cells(
    rows: Sequence[ComparisonRow], controllers: Iterable[str] = STABILISERS
) -> tuple[list[str], list[list[str]]]:
    """The comparison as text cells (for the dashboard's markdown and the report's HTML, unescaped).

    One row per design and controller: the design's name (on its first row), the controller,
    its gains (K, or the PID's Ki, za, zb; Ko, zc), its closed-loop poles (each conjugate pair
    once; PID in z), then :data:`METRIC_COLUMNS` of its run ("—" when not simulated).
    """
    from rip_dash.controllers import LABELS
    from rip_dash.display import fixed, pole_list

    header = ["design", "", "gains", "closed-loop poles", *(h for h, _ in METRIC_COLUMNS.values())]
    out: list[list[str]] = []
    for row in rows:
        for i, key in enumerate(controllers):
            g = row.gains[key]
            gains = (
                f"Ki {g[0]:.4g}, za {g[1]:.4g}, zb {g[2]:.4g}; Ko {g[3]:.4g}, zc {g[4]:.4g}"
                if key == "pid"
                else ", ".join(f"{k:.4f}" for k in g)
            )
            poles = pole_list(row.poles[key], 3) + (" (z)" if key == "pid" else "")
            m = row.metrics.get(key)
            cells = [fixed(m[n], d) if m else "—" for n, (_, d) in METRIC_COLUMNS.items()]
            out.append([row.name if i == 0 else "", LABELS[key], gains, poles, *cells])
    return header, out
