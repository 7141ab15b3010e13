"""Several recipes run as one sweep: :class:`Concat` (one progress bar, one cancel)."""

from __future__ import annotations

import bisect
import functools
import itertools
from dataclasses import dataclass
from typing import Any

from rip_dash.sweeps.base import Recipe, Run
from rip_dash.sweeps.kernel import Outcomes

__all__ = ["Concat"]


@dataclass(frozen=True)
class Concat:
    """Several recipes run as one sweep: the runs of the parts in order.

    Parameters
    ----------
    parts : tuple of Recipe
        The recipes joined; run ``i`` of the whole is run ``i - starts[k]`` of part ``k``.
    tag : object, optional
        Anything the caller wants back with the recipe (the inputs it was made from).
    """

    parts: tuple[Recipe, ...]
    tag: Any = None

    @functools.cached_property
    def starts(self) -> tuple[int, ...]:
        """The index of the first run of each part in the whole."""
        return tuple(itertools.accumulate((len(p) for p in self.parts[:-1]), initial=0))

    @functools.cached_property
    def total(self) -> int:
        """Runs of all the parts."""
        return sum(len(p) for p in self.parts)

    def __len__(self) -> int:
        return self.total

    def locate(self, i: int) -> tuple[int, int]:
        """``(part, index in that part)`` of run ``i``."""
        k = bisect.bisect_right(self.starts, i) - 1  # the last part starting at or before i
        return k, i - self.starts[k]

    def run(self, i: int) -> Run:
        k, j = self.locate(i)
        return self.parts[k].run(j)

    def runs(self, start: int, stop: int) -> list[Run]:
        """Runs ``start .. stop - 1``, each part's range built at once when it can."""
        out: list[Run] = []
        i = start
        while i < stop:
            k, j = self.locate(i)
            part = self.parts[k]
            end = min(stop - i, len(part) - j) + j
            batch = getattr(part, "runs", None)
            out.extend(batch(j, end) if callable(batch) else [part.run(m) for m in range(j, end)])
            i += end - j
        return out

    def split(self, outcomes: Outcomes) -> list[Outcomes]:
        """The outcomes of each part, from the outcomes of the whole."""
        names = Outcomes.__dataclass_fields__
        bounds = [*self.starts, len(self)]
        return [
            Outcomes(**{f: getattr(outcomes, f)[a:b] for f in names}) for a, b in itertools.pairwise(bounds)
        ]
