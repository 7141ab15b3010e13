"""The browser dashboard (the only part of rip_dash that imports viser).

``serve(host, port, preset, shared)`` runs it; :class:`DashApp` starts it
without blocking. See :mod:`rip_dash.ui.app`.
"""

from rip_dash.ui.app import DashApp, serve

__all__ = ["DashApp", "serve"]
