"""Stored designs in the dashboard: the panel (:mod:`.compare_panel`) and its state (:mod:`.shelf`)."""

from rip_dash.ui.compare.compare_panel import ComparePanel
from rip_dash.ui.compare.shelf import Overlay, Shelf

__all__ = ["ComparePanel", "Overlay", "Shelf"]
