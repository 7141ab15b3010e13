"""Tabs in two levels: a panel's tabs, some holding inner tabs of their own.

A docked panel is a few hundred pixels wide (300 px on a 1024-px projector,
:mod:`rip_dash.ui.web.layout`), and viser wraps a tab list that does not fit onto more
rows. :class:`NestedTabs` keeps the top row short by grouping views under one tab with an
inner tab group (the three analyses under "Analysis"), while every view keeps its own key:
callers ask for the container of ``"Region of attraction"`` whatever tab it sits in, and
under whatever shorter label it is shown.

All tabs are made at construction, in the layout's order, so the order on screen never
depends on which part of the session asks for its tab first.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError

__all__ = ["NestedTabs", "TabSpec"]


@dataclass(frozen=True)
class TabSpec:
    """One tab of the top row.

    Attributes
    ----------
    label : str
        Its label on screen; also the key of its view when it has no inner tabs.
    inner : tuple of (str, str)
        Its inner tabs, as (view key, label on screen) pairs; empty for a plain tab.
    """

    label: str
    inner: tuple[tuple[str, str], ...] = ()


class NestedTabs:
    """The tabs of one tab group (a panel, or ``gui.add_tab_group()``) laid out from specs.

    Parameters
    ----------
    gui : viser.GuiApi
        Where inner tab groups are made.
    group : viser tab group or panel handle
        Has ``add_tab(label)``.
    specs : sequence of TabSpec
        The top row, in order.

    Raises
    ------
    RipDashError
        If two views share a key.
    """

    def __init__(self, gui: Any, group: Any, specs: Sequence[TabSpec]) -> None:
        self.group = group
        self.top: dict[str, Any] = {}  #: top-row label -> its tab
        self.groups: dict[str, Any] = {}  #: top-row label -> its inner tab group (grouping tabs only)
        self._tabs: dict[str, Any] = {}
        self._shown: dict[str, str] = {}
        for spec in specs:
            tab = group.add_tab(spec.label)
            self.top[spec.label] = tab
            if not spec.inner:
                self._add(spec.label, spec.label, tab)
                continue
            with tab:
                inner = gui.add_tab_group()
            self.groups[spec.label] = inner
            for key, shown in spec.inner:
                self._add(key, shown, inner.add_tab(shown))

    def _add(self, key: str, shown: str, tab: Any) -> None:
        if key in self._tabs:
            raise RipDashError(f"two tabs for the view {key!r}")
        self._tabs[key], self._shown[key] = tab, shown

    def __getitem__(self, key: str) -> Any:
        """The container of the view ``key`` (a context manager to build it in)."""
        try:
            return self._tabs[key]
        except KeyError:
            raise RipDashError(f"no tab for the view {key!r}; tabs: {', '.join(self._tabs)}") from None

    def __contains__(self, key: object) -> bool:
        return key in self._tabs

    def keys(self) -> list[str]:
        """The views' keys, in order on screen."""
        return list(self._tabs)

    def label(self, key: str) -> str:
        """The label the view ``key``'s tab shows."""
        self[key]  # the same error for an unknown key
        return self._shown[key]
