"""The stabilisers, each declared once: id, label, colour, the design it reads, its kernel law.

Every list of controllers in rip_dash (the simulator's choices, the dashboard's checkboxes and
legends, the figures' colours, the sweeps and the report) is derived from :data:`REGISTRY`,
in its order. Adding a controller is one :class:`ControllerInfo` here and, if it needs one,
its own law in :mod:`rip_dash.sim.kernel`.

This module sits at the bottom of the import flow with :mod:`rip_dash.plant.params`: it imports
nothing from rip_dash, so the kernel, the simulator, the figures and the dashboard can all
read it.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "COLOURS",
    "LABELS",
    "NO_CONTROLLER",
    "REGISTRY",
    "STABILISERS",
    "STATE_FEEDBACK",
    "ControllerInfo",
    "Law",
    "Registry",
]

#: The controller id of a run without a controller (the plant alone, ``V = 0``).
NO_CONTROLLER = "none"


class Law(IntEnum):
    """The control law the compiled kernel runs in balance mode, by the integer it reads.

    ``OFF``: no controller, 0 V. ``STATE_FEEDBACK``: ``u = -K x`` (continuous gains held at
    ``ts_fb``, or discrete gains with their past-voltage terms). ``PID``: the discrete
    two-loop PID cascade.
    """

    OFF = 0
    STATE_FEEDBACK = 1
    PID = 2


@dataclass(frozen=True, slots=True)
class ControllerInfo:
    """One stabiliser, as every part of rip_dash knows it.

    Parameters
    ----------
    id : str
        Key in specs, results, files and the command line (``'lqr'``); lower case.
    label : str
        Name in legends, tables and the dashboard (``'LQR'``).
    colour : str
        ``#rrggbb`` of its traces and markers in every figure (dashboard, report, analysis).
    law : Law
        The kernel's law for balance mode.
    design : str
        Attribute of :class:`rip_dash.design.Designs` holding its continuous design:
        a state-feedback design (``.K``, ``.poles``) for ``Law.STATE_FEEDBACK``, the PID
        cascade for ``Law.PID``.
    discrete : str or None
        Attribute of :class:`rip_dash.design.DiscreteDesigns` holding its discrete gains
        (``SimSpec(discrete=True)``); None: it has none (the PID is discrete by design).
    catches : bool
        It can take over from the energy swing-up at the catch (balance mode after a swing).
    """

    id: str
    label: str
    colour: str
    law: Law
    design: str
    discrete: str | None = None
    catches: bool = True

    def __post_init__(self) -> None:
        if not self.id.isidentifier() or self.id != self.id.lower() or self.id == NO_CONTROLLER:
            raise ValueError(
                f"controller id must be a lower-case identifier other than 'none', got {self.id!r}"
            )
        if len(self.colour) != 7 or self.colour[0] != "#":
            raise ValueError(f"controller colour must be '#rrggbb', got {self.colour!r}")
        int(self.colour[1:], 16)  # a ValueError if not hexadecimal
        if self.law is Law.OFF:
            raise ValueError("a stabiliser needs a law other than Law.OFF")


class Registry(Mapping[str, ControllerInfo]):
    """The controllers by id, in declaration order (the order of every list and legend).

    Parameters
    ----------
    controllers : iterable of ControllerInfo
        Distinct ids.
    """

    def __init__(self, controllers: Iterable[ControllerInfo]) -> None:
        self._by_id: dict[str, ControllerInfo] = {}
        for c in controllers:
            if c.id in self._by_id:
                raise ValueError(f"controller {c.id!r} declared twice")
            self._by_id[c.id] = c

    def __getitem__(self, key: str) -> ControllerInfo:
        return self._by_id[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_id)

    def __len__(self) -> int:
        return len(self._by_id)

    def __repr__(self) -> str:
        return f"Registry({', '.join(self._by_id)})"


#: Every stabiliser, in display order.
REGISTRY = Registry(
    [
        ControllerInfo("fsf", "FSF", "#2563eb", Law.STATE_FEEDBACK, design="fsf", discrete="fsf"),
        ControllerInfo("lqr", "LQR", "#dc2626", Law.STATE_FEEDBACK, design="lqr", discrete="lqr"),
        ControllerInfo("pid", "PID", "#16a34a", Law.PID, design="pid"),
    ]
)

#: The stabiliser ids, in display order.
STABILISERS: tuple[str, ...] = tuple(REGISTRY)
#: Legend and table names by id.
LABELS: dict[str, str] = {k: c.label for k, c in REGISTRY.items()}
#: Trace colours by id.
COLOURS: dict[str, str] = {k: c.colour for k, c in REGISTRY.items()}
#: The state-feedback stabilisers (``u = -K x``), whose gains and s-plane poles are shown.
STATE_FEEDBACK: tuple[str, ...] = tuple(k for k, c in REGISTRY.items() if c.law is Law.STATE_FEEDBACK)
