"""Controller designs of the paper, on the linearisation at upright.

Every design uses the control law ``u = -K x`` on ``x = [theta, alpha,
theta_dot, alpha_dot]`` and reports its closed-loop poles. The package is split by job:

* :mod:`~rip_dash.design.spec` -- the inputs, :class:`DesignSpec` (checked once, at
  construction), :func:`default_design` and :class:`DesignError`;
* :mod:`~rip_dash.design.results` -- the immutable result records;
* :mod:`~rip_dash.design.statefbk` -- :func:`acker` / :func:`fsf` (full state feedback by
  Ackermann's formula, :func:`ackermann_gain`, with the ITAE poles of the paper's Fig. 5,
  :func:`itae_poles`, or any poles) and :func:`lqr` (``Q = diag(q)``, ``R``);
* :mod:`~rip_dash.design.swingup` -- :func:`swingup_pd`, the paper's inner PD position
  loop (eq. 21-23);
* :mod:`~rip_dash.design.discrete` -- :func:`c2d_zoh`, :func:`c2d_delay`, :func:`dare`, :func:`dlqr`,
  :func:`dfsf`: the discrete designs at the FSF/LQR sample period ``ts_fb``, optionally
  augmented by ``delay_samples`` samples of measurement-to-actuation delay;
* :mod:`~rip_dash.design.pid` -- :func:`pid_cascade`, the discrete two-degree-of-freedom
  PID cascade of section C at sample time ``ts``, with the inner loop's root locus and
  the outer loop's frequency response;
* :mod:`~rip_dash.design.estimators` -- :func:`estimator`: the state from the measured
  angles (filtered derivative, Luenberger observer, steady-state Kalman filter), chosen by
  :class:`EstimatorSpec`; :mod:`~rip_dash.design.compensator` -- its
  :func:`~rip_dash.design.compensator.compensator`, every stabiliser as one discrete
  compensator from the angles to the voltage (:class:`Compensator`);
* :mod:`~rip_dash.design.numeric` -- the numpy-only matrix exponential and Riccati solvers
  (``scipy.linalg``, 0.41 s to import, only as the Riccati solvers' fallback);
* :mod:`~rip_dash.design.parts` and :mod:`~rip_dash.design.cache` -- the parts of
  :func:`design_all`, each cached on exactly its inputs in an LRU shared by every caller;
* here, :func:`design_all`: every design for one plant and one spec.

Design failures raise :class:`DesignError`.

The dashboard redesigns on every slider event, so :func:`design_all` must stay
well under ~3 ms, and ``rip-dash design`` must start and finish in about a second.
Every step is hand-written on numpy, each with its measured figure
in a comment, and the tests check each against python-control (``control.acker``,
``control.c2d``, ``control.lqr``, ``control.dlqr``, ``ss2tf``, the margins, the root
locus). python-control is not imported by this package at all: the import alone takes
2.5 s (python-control 0.10.2 imports matplotlib.pyplot and scipy.signal;
``benchmarks/bench_startup.py``), more than the whole command-line budget.

The names below are loaded on first use (PEP 562): ``from rip_dash.design import
DesignSpec`` reads :mod:`~rip_dash.design.spec` alone, without numpy, scipy.linalg or the
model, so ``rip-dash --help`` and a bad argument (whose parsers show the design defaults)
do not pay for numpy and the designs; the first design loads the rest.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rip_dash.design.spec import MAX_DELAY_SAMPLES, DesignError, DesignSpec, default_design
from rip_dash.plant.params import PlantParams

if TYPE_CHECKING:
    from rip_dash.design.compensator import Compensator
    from rip_dash.design.discrete import c2d_delay, c2d_zoh, dare, dfsf, discrete_designs, dlqr
    from rip_dash.design.estimator_spec import ESTIMATORS, CompensatorError, EstimatorError, EstimatorSpec
    from rip_dash.design.estimators import Estimator, estimator
    from rip_dash.design.pid import dominant_pole_z, pid_cascade
    from rip_dash.design.results import Designs, DiscreteDesigns, PIDDesign, StateFeedback, SwingUpDesign
    from rip_dash.design.statefbk import (
        ITAE_TABLE,
        acker,
        ackermann_gain,
        care,
        controllable,
        fsf,
        itae_poles,
        lqr,
        sorted_eigvals,
    )
    from rip_dash.design.swingup import swingup_pd

__all__ = [
    "ESTIMATORS",
    "ITAE_TABLE",
    "MAX_DELAY_SAMPLES",
    "Compensator",
    "CompensatorError",
    "DesignError",
    "DesignSpec",
    "Designs",
    "DiscreteDesigns",
    "Estimator",
    "EstimatorError",
    "EstimatorSpec",
    "PIDDesign",
    "StateFeedback",
    "SwingUpDesign",
    "acker",
    "ackermann_gain",
    "c2d_delay",
    "c2d_zoh",
    "care",
    "controllable",
    "dare",
    "default_design",
    "design_all",
    "dfsf",
    "discrete_designs",
    "dlqr",
    "dominant_pole_z",
    "estimator",
    "fsf",
    "itae_poles",
    "lqr",
    "pid_cascade",
    "sorted_eigvals",
    "swingup_pd",
]

#: Submodule of each name loaded on first use.
_LAZY = {
    **dict.fromkeys(("c2d_delay", "c2d_zoh", "dare", "dfsf", "discrete_designs", "dlqr"), "discrete"),
    **dict.fromkeys(("dominant_pole_z", "pid_cascade"), "pid"),
    **dict.fromkeys(("Designs", "DiscreteDesigns", "PIDDesign", "StateFeedback", "SwingUpDesign"), "results"),
    **dict.fromkeys(
        ("ITAE_TABLE", "acker", "ackermann_gain", "care", "controllable", "fsf", "itae_poles", "lqr"),
        "statefbk",
    ),
    "sorted_eigvals": "statefbk",
    **dict.fromkeys(("ESTIMATORS", "CompensatorError", "EstimatorError", "EstimatorSpec"), "estimator_spec"),
    **dict.fromkeys(("Estimator", "estimator"), "estimators"),
    # not the function compensator(): rip_dash.design.compensator is its module's name
    "Compensator": "compensator",
    "swingup_pd": "swingup",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # the next lookup is an ordinary one
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def design_all(params: PlantParams, spec: DesignSpec | None = None, *, cache: bool = True) -> Designs:
    """Every design of the paper for one plant, and the discrete FSF and LQR at ``spec.ts_fb``.

    ``spec`` defaults to :func:`default_design` of the plant.

    Each part (the FSF, the LQR, the swing-up, the PID, the discrete model, FSF and LQR:
    :data:`~rip_dash.design.parts.PARTS`) is kept in a cache shared by every caller and
    thread, keyed on the plant and the spec fields that part reads, so a call that moves
    one input recomputes only the parts that read it: a ``q22`` change costs the two
    LQRs (``benchmarks/bench_design_cache.py``). The cached parts are shared objects, so
    their numpy arrays are read-only.

    Parameters
    ----------
    params : PlantParams
    spec : DesignSpec, optional
    cache : bool
        False computes every design afresh and stores nothing (the results' arrays are
        then writable); the results are equal either way, element for element.

    Raises
    ------
    DesignError
        If any design is impossible (e.g. an uncontrollable plant), or cannot be computed
        in floating point for these inputs (a plant so stiff that a matrix overflows, say):
        one line naming the design, never numpy's or python-control's own error.
    """
    from rip_dash.design.parts import PARTS, design_part, linearization, numerically
    from rip_dash.design.results import Designs, DiscreteDesigns

    spec = numerically("the swing-up defaults", default_design, params) if spec is None else spec
    if not cache:
        return _design_all_fresh(params, spec)
    A, B = linearization(params)
    key = repr(params)
    part = {name: design_part(name, params, spec, _params_key=key) for name in PARTS}  # in PARTS' order
    Ad, Bd = part["discrete_model"]
    disc = DiscreteDesigns(
        ts=spec.ts_fb,
        delay=spec.delay_samples,
        Ad=Ad,
        Bd=Bd,
        fsf=part["discrete_fsf"],
        lqr=part["discrete_lqr"],
    )
    return Designs(
        params=params,
        spec=spec,
        A=A,
        B=B,
        fsf=part["fsf"],
        lqr=part["lqr"],
        swingup=part["swingup"],
        pid=part["pid"],
        discrete=disc,
    )


def _design_all_fresh(params: PlantParams, spec: DesignSpec) -> Designs:
    """:func:`design_all` without the cache: each design in turn, on the whole spec."""
    import numpy as np

    from rip_dash.design.discrete import discrete_designs
    from rip_dash.design.parts import linearization, numerically
    from rip_dash.design.pid import pid_cascade
    from rip_dash.design.results import Designs
    from rip_dash.design.statefbk import fsf, lqr
    from rip_dash.design.swingup import swingup_pd

    A, B = linearization(params, cache=False)
    fsf_d = numerically("FSF design", fsf, A, B, spec)
    lqr_d = numerically("LQR design", lqr, A, B, np.diag(spec.q), spec.R)
    swing = numerically("swing-up PD design", swingup_pd, params, spec)
    pid = numerically("PID design", pid_cascade, A, B, spec)
    poles_s = fsf_d.requested if fsf_d.requested is not None else fsf_d.poles
    disc = numerically("discrete FSF/LQR design", discrete_designs, A, B, spec, poles_s)
    return Designs(
        params=params, spec=spec, A=A, B=B, fsf=fsf_d, lqr=lqr_d, swingup=swing, pid=pid, discrete=disc
    )
