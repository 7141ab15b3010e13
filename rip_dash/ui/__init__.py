"""The browser dashboard (the only part of rip_dash that imports viser).

``serve(host, port, preset, shared)`` runs it; :class:`DashApp` starts it
without blocking. See :mod:`rip_dash.ui.app`.

Each folder is a room of the page:

* :mod:`~rip_dash.ui.app`: the viser server, one session per tab or one shared;
* :mod:`~rip_dash.ui.launch`: ``rip-dash serve``'s loop, one process or a front and its workers;
* :mod:`~rip_dash.ui.session`: one session, the composition of the rooms below;
* :mod:`~rip_dash.ui.page`: the page's layout: the panels and the results panel's tabs;
* :mod:`rip_dash.ui.panel`: the left panel: the controls and their values (no viser),
  the widgets, the weight boxes, what the buttons do and the Export tab;
* :mod:`rip_dash.ui.playback`: the 3D rig, its playback state machine (no viser),
  the Playback folder and the animated glTF clips;
* :mod:`rip_dash.ui.results`: Responses, Poles & analysis and Table 1: the engine
  calls and run cache, the recompute pipeline, the run history, texts and plots;
* :mod:`rip_dash.ui.rig`: the Rig tab: a recording against the model, and its fit;
* :mod:`rip_dash.ui.analysis`: the Robustness, Region of attraction and Q landscape
  tabs (under Analysis) and their cancellable background sweeps;
* :mod:`rip_dash.ui.web`: the page's plumbing: small-window layout, tabs in two levels,
  upload buttons, network logs, the latest-wins recompute thread.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rip_dash.ui.launch import serve

if TYPE_CHECKING:
    from rip_dash.ui.app import DashApp

__all__ = ["DashApp", "serve"]


def __getattr__(name: str) -> Any:
    """``DashApp`` on first use: importing it loads viser, which the front process never needs."""
    if name == "DashApp":
        from rip_dash.ui.app import DashApp

        return DashApp
    raise AttributeError(f"module 'rip_dash.ui' has no attribute {name!r}")
