"""The dashboard's seam to the engine: :func:`compute` and :class:`Results`, without any viser.

Both are :mod:`rip_dash.results.evaluation`'s (the one path the lab's grading uses too). Sessions
look :func:`compute` up here when they are made, so tests and benchmarks may replace
``rip_dash.ui.results.state.compute``. The controls are in :mod:`rip_dash.ui.panel.controls`,
the markdown formatters in :mod:`rip_dash.ui.results.texts`.
"""

from __future__ import annotations

from rip_dash.results.evaluation import Results, compute

__all__ = ["Results", "compute"]
