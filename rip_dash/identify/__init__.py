"""Identification of plant parameters from a recording of the rig (``rip-dash identify``).

The problem
-----------
Given a :class:`rip_dash.recording.Recording` (time ``t_k``, measured angles
``theta_k, alpha_k`` and the voltage ``u_k`` applied from ``t_k`` to ``t_{k+1}``) and a
base plant, find the named parameters ``P`` (any :class:`rip_dash.plant.params.PlantParams`
field but ``g`` and ``Vmax``) that minimise

    S(P, x0) = sum_k (theta_sim,k - theta_k)^2 + wrap(alpha_sim,k - alpha_k)^2      [rad^2]

where ``theta_sim, alpha_sim`` is an **open-loop replay**: the nonlinear model
(``paper`` or ``full``, docs/model.md §2-3.1) driven by the recorded voltage, held
between samples (zero-order hold, as the simulator applies it), from the initial state
``x0``. The alpha residual is wrapped to ``(-pi, pi]``, so a recording whose alpha is
wrapped (jumping between ``-pi`` and ``pi`` around hanging) fits as well as a continuous
one. Both angles are weighted alike (the same encoder resolution on both axes).

The replay (:func:`replay`) is a small numba loop over the samples that calls the
simulator's own compiled RK4 step, :func:`rip_dash.plant.model.rk4_step`, or with ``Tc > 0``
Karnopp's :func:`rip_dash.plant.model.stick_slip_step`: the same physics and the same step as
``rip_dash.sim.simulate``, which cannot replay a voltage array (its kernel computes the voltage
from a control law). Each sample interval is split into equal RK4 steps of at most
``max_step`` (1 ms). A time base uniform to within 2 us (what printing ``t`` to 1 us leaves)
is taken as exactly uniform. The replay of a ``simulate --csv`` file so retraces the
simulated run (``tests/test_identify.py``).

Decisions
---------
* **Initial state.** The four components of ``x0`` are fitted with the parameters, as
  nuisance unknowns, started from a quadratic least-squares fit of the first 20 ms of each
  angle (value and slope at ``t_0``). A single quantised sample cannot give a velocity
  (one count in 1 ms is 1.5 rad/s), and an error in ``x0`` would otherwise be absorbed by
  the damping parameters. ``fit_x0=False`` keeps the estimate instead.
* **Horizon (multiple shooting).** A recording of the balanced pendulum cannot be replayed
  open loop in one piece: the upright is unstable (+7.5 rad/s on the ``paper`` plant), so a
  1e-10 error grows e^60 times over 8 s. When the pendulum is ever in the upper half
  (``|alpha| < pi/2``) the replay therefore restarts every ``3/lambda`` seconds
  (:func:`default_horizon`; ``lambda`` the unstable pole of the base plant, so an error grows
  at most e^3 = 20 times within a segment), each segment from its own fitted state (estimated
  from the 20 ms that follow its start). A recording that stays hanging is replayed whole.
  ``horizon`` sets it by hand. Segments are independent given the parameters, so one replay
  with a component of every segment's start perturbed gives all those Jacobian columns: a
  Jacobian costs ``len(P) + 4`` replays however many segments there are.
* **Scaling.** Each parameter is fitted as ``z = P / s`` with ``s`` its base value (or, for a
  base value of 0, a tenth of the top of its slider range,
  :func:`rip_dash.plant.params.suggested_range`), so every unknown is of order 1; the initial state
  as offsets from its estimate in 1e-3 rad and 0.1 rad/s. ``least_squares`` (trust-region
  reflective) runs with ``x_scale='jac'`` on top.
* **Bounds.** The physical range of each parameter (:data:`rip_dash.plant.params.PARAM_INFO`:
  ``eta`` in ``[0, 1]``, inertias and lengths above 0, dampings and friction at least 0).
* **Jacobian.** Forward differences of the replay, step 1e-7 of each scaled unknown. With
  segments it is block-sparse; it is solved densely (exact trust-region steps) up to 6e6
  entries, and by LSMR beyond.
* **Coulomb friction.** ``Tc`` can be named, but Karnopp's switch makes the replay a
  non-smooth function of ``Tc`` (a stop moves by whole steps): in tests the fit of
  ``Tc`` with the other four stalled in local minima (errors of 5 to 50 %), a shorter
  ``horizon`` (1 s) helped only in part. Fit ``Tc`` with care and check the RMSE.
* **Confidence intervals.** From the Jacobian at the solution, ``cov = s^2 (J^T J)^-1``
  with ``s^2 = S / (2N - n)`` (N samples, n unknowns, the initial states included), each
  parameter's interval ``P +- t_0.975 sqrt(cov_ii)``. They assume independent residuals of
  equal variance: quantisation and noise nearly are; a model error is not, and then the
  intervals are too narrow. A singular ``J^T J`` (parameters the recording cannot tell
  apart, e.g. ``eta`` and ``Kt``, which enter only as their product) gives infinite
  intervals and a warning.

The API for a dashboard
-----------------------
:func:`identify` takes ``progress``, called after every iteration with a
:class:`FitProgress` (the iteration, the model runs so far, the current values and
RMSE), and ``cancel``, a callable polled before every model run (e.g.
``threading.Event().is_set``); when it returns True the fit stops with
:class:`FitCancelled`. The replay is compiled with ``nogil``, so a fit in a worker thread
leaves a server's other threads running. :func:`compare` (or :func:`replay` and :func:`rmse`)
overlays a recording on any plant without fitting, and :meth:`Identification.compare` on the
fitted one; :meth:`Identification.to_preset_json` is the preset file ``-o`` writes.

Modules: :mod:`~rip_dash.identify.replay` (the replay and its segments),
:mod:`~rip_dash.identify.fit` (the fit), :mod:`~rip_dash.identify.result` (progress and result).
"""

from __future__ import annotations

from rip_dash.identify.fit import identify
from rip_dash.identify.replay import (
    Comparison,
    IdentifyError,
    compare,
    default_horizon,
    initial_state,
    replay,
    rmse,
    segment_starts,
)
from rip_dash.identify.result import FITTABLE, FitCancelled, FitProgress, Identification, check_fit_names

__all__ = [
    "FITTABLE",
    "Comparison",
    "FitCancelled",
    "FitProgress",
    "Identification",
    "IdentifyError",
    "check_fit_names",
    "compare",
    "default_horizon",
    "identify",
    "initial_state",
    "replay",
    "rmse",
    "segment_starts",
]
