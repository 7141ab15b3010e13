"""The report's file names and sweep options, without the engine (the command line's parser reads them).

Importing this module loads nothing beyond the standard library and :mod:`rip_dash.errors`,
so ``rip-dash --help`` stays fast; :mod:`rip_dash.report.build` builds the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from rip_dash.errors import RipDashError

if TYPE_CHECKING:
    from rip_dash.sweeps.roa import GridSpec

__all__ = ["INPUTS_FILENAME", "REPORT_FILENAME", "ReportError", "SweepOptions"]

REPORT_FILENAME = "rip_dash_report.html"
INPUTS_FILENAME = "rip_report_inputs.json"


class ReportError(RipDashError):
    """A report request is invalid."""


@dataclass(frozen=True)
class SweepOptions:
    """Sizes of the report's robustness and region-of-attraction sweeps.

    The defaults are class attributes (``SweepOptions.samples`` is 200), readable without
    making one (which imports the sweep engine, to check the grids).

    Parameters
    ----------
    samples : int
        Perturbed plants of the Monte Carlo, >= 1.
    tolerance : float
        Half-width of the uniform perturbation of every parameter but ``g`` [% of nominal].
    seed : int
        Seed of the Monte Carlo samples, >= 0.
    alpha_deg, alpha_dot_deg : str
        Axes of each region-of-attraction map, ``'LO:HI:N'`` [deg, deg/s]
        (:func:`rip_dash.sweeps.roa.parse_grid`).
    """

    samples: int = 200
    tolerance: float = 10.0
    seed: int = 0
    alpha_deg: str = "-40:40:21"
    alpha_dot_deg: str = "-400:400:21"

    def __post_init__(self) -> None:
        self.grids()  # each a valid LO:HI:N
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise ReportError(f"samples must be a whole number >= 1, got {self.samples!r}")
        t = self.tolerance
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0 <= t < 100:
            raise ReportError(f"tolerance must be a percentage in [0, 100), got {t!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ReportError(f"seed must be a whole number >= 0, got {self.seed!r}")

    def grids(self) -> tuple[GridSpec, GridSpec]:
        """The alpha and alpha_dot axes of the maps."""
        from rip_dash.sweeps.roa import parse_grid

        return parse_grid(self.alpha_deg), parse_grid(self.alpha_dot_deg)

    def args(self) -> list[str]:
        """The ``rip-dash report`` options that ask for these sweeps."""
        return [
            f"--samples={self.samples}",
            f"--tolerance={float(self.tolerance)!r}",
            f"--seed={self.seed}",
            f"--alpha-deg={self.alpha_deg}",
            f"--alpha-dot-deg={self.alpha_dot_deg}",
        ]
