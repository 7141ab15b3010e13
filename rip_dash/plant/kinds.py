"""Which nonlinear model: the ids by which the compiled kernels name the plant's equations.

Two models (:mod:`rip_dash.plant.model` documents both): ``paper``, the paper's eq. 18–19 with
its typos mended, and ``full``, the complete Furuta model (Cazzolato & Prime 2011). This module
needs no numba, so the kernel's contract (:mod:`rip_dash.sim.kernel_record`), the design and
the export can name a model without compiling one.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["MODELS", "Model"]


class Model(IntEnum):
    """The nonlinear models (:mod:`rip_dash.plant.model`), by the integer id the compiled kernels use."""

    PAPER = 0
    FULL = 1


#: Model names, lower case, indexed by :class:`Model`.
MODELS: tuple[str, ...] = tuple(m.name.lower() for m in Model)
