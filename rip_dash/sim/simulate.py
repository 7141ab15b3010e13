"""Fast fixed-step simulation of the nonlinear pendulum under digital control.

The plant (:mod:`rip_dash.plant.model`) is integrated with the classical fourth-order
Runge-Kutta method; the controller runs sample-and-hold: it reads the
(optionally quantised and noisy) measurement at each sample, and the voltage it
computes, saturated at ``+-Vmax``, is held until the next sample. Because the
voltage is constant between samples the right-hand side is smooth inside every
integration step, which is what lets RK4 at 1 ms agree with a 1e-12-tolerance
integration to about 1e-9 rad (see ``tests/test_simulate.py``).

The loop as a rig runs it: the FSF and LQR compute a new voltage every ``ts_fb`` of the
design (a whole multiple of ``dt``; 1 ms by default, every sample) and the PID every its
``ts``, both counted from the catch (from the start in a run without swing-up). A
``delay`` of D samples applies at sample k the voltage made at sample k - D (a ring of
the last commanded voltages; 0 V before the first arrives). The discrete gains of a
delay-augmented design (:class:`rip_dash.design.DiscreteDesigns`) add
``-K[4:] [u(k-d), ..., u(k-1)]``, the voltages they commanded in their last d samples.
``quantize`` measures whole counts of ``2 pi / counts``.

The loop itself, the catch logic and the swing-up law are the compiled kernel of
:mod:`rip_dash.sim.kernel`; a scenario is a :class:`SimSpec` (:mod:`rip_dash.sim.spec`, which
checks it), its constants are packed into the kernel's record by :func:`kernel_constants`
(:mod:`rip_dash.sim.kernel_constants`), and this module runs the kernel and wraps the samples in
a :class:`SimResult`. It is the simulation's public face: the names above are importable from
here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rip_dash.controllers import NO_CONTROLLER, Law
from rip_dash.design import Designs
from rip_dash.plant.params import PlantParams
from rip_dash.sim.kernel_constants import kernel_constants, swing_rates
from rip_dash.sim.kernel_record import (
    CONTROLLERS,
    KERNEL_RECORD,
    MAX_CATCHES,
    MODE_BALANCE,
    MODE_NAMES,
    MODE_OFF,
    MODE_SWING,
    MODELS,
    Mode,
    Status,
)
from rip_dash.sim.spec import MAX_SAMPLES, SimError, SimSpec

__all__ = [
    "CONTROLLERS",
    "KERNEL_RECORD",
    "MAX_SAMPLES",
    "MODE_BALANCE",
    "MODE_NAMES",
    "MODE_OFF",
    "MODE_SWING",
    "Law",
    "Mode",
    "SimError",
    "SimResult",
    "SimSpec",
    "kernel_constants",
    "run_kernel",
    "simulate",
    "simulate_plant",
    "swing_rates",
    "warm_up",
]


@dataclass(frozen=True, slots=True)
class SimResult:
    """One simulated run, sampled at every controller sample.

    ``u[k]`` is the voltage applied, held from ``t[k]`` to ``t[k+1]`` (with a delay, the
    one the control law made at ``t[k] - delay`` from that sample's measurement; 0 V
    before); ``mode[k]`` is a
    :class:`Mode` value (it indexes :data:`MODE_NAMES`). ``status`` is ``'ok'``
    or ``'diverged'`` (the run then ends early, at the last finite state).
    ``balanced`` says whether the run ends in balance mode. ``rate_estimate[k]`` is the
    controller's estimate of ``[theta_dot, alpha_dot]`` at ``t[k]`` [rad/s]: its estimator's
    (as last read, held between the controller's samples), the filtered derivative where that
    is what the law reads (the PID, the swing-up of ``observer`` and ``kalman``), or the exact
    rates (``'true'``, unquantised).
    """

    t: np.ndarray  # (N,) [s]
    x: np.ndarray  # (N, 4) [rad, rad, rad/s, rad/s]
    u: np.ndarray  # (N,) [V]
    mode: np.ndarray  # (N,) int8
    status: str
    catch_times: tuple[float, ...]
    spec: SimSpec
    rate_estimate: np.ndarray  # (N, 2) [rad/s]

    @property
    def balanced(self) -> bool:
        return bool(self.mode.size and self.mode[-1] == MODE_BALANCE)

    @property
    def message(self) -> str:
        """One human sentence on how the run ended."""
        if self.status == "diverged":
            return f"the simulation diverged at t = {self.t[-1]:.3f} s"
        if self.balanced:
            when = f", caught at t = {self.catch_times[0]:.3f} s" if self.catch_times else ""
            return f"balanced at the end{when}"
        if self.spec.controller == NO_CONTROLLER:
            return "open loop (no controller)"
        return "not balanced at the end of the run"


def run_kernel(record: np.ndarray, spec: SimSpec) -> SimResult:
    """Run the compiled kernel on a record from :func:`kernel_constants`.

    Parameters
    ----------
    record : ndarray, shape (1,)
        The run's constants, built by :func:`kernel_constants` from ``spec``.
    spec : SimSpec
        The same scenario: it seeds the measurement noise and is kept in the result.

    Returns
    -------
    SimResult
    """
    n, dt = int(record["n"][0]), float(record["dt"][0])
    if spec.noise_std > 0:
        noise = np.random.default_rng(spec.seed).normal(0.0, spec.noise_std, size=(n + 1, 2))
    else:
        noise = np.zeros((1, 2))  # a (1, 2) array means no noise
    X = np.empty((n + 1, 4))
    U = np.empty(n + 1)
    M = np.empty(n + 1, dtype=np.int8)
    R = np.empty((n + 1, 2))
    catches = np.empty(MAX_CATCHES)
    Tc = float(record["Tc"][0])
    # the ahead-of-time kernel (no numba) when built, else numba's, loaded by the first run
    from rip_dash.sim.kernel_aot import closed_loop

    m, status, ncatch = closed_loop(record, noise, X, U, M, R, catches, Tc if Tc > 0.0 else None)
    return SimResult(
        t=np.arange(m) * dt,
        x=X[:m],
        u=U[:m],
        mode=M[:m],
        status="ok" if status == Status.OK else "diverged",
        catch_times=tuple(catches[: min(ncatch, MAX_CATCHES)]),
        spec=spec,
        rate_estimate=R[:m],
    )


def simulate(designs: Designs, spec: SimSpec | None = None) -> SimResult:
    """Run the nonlinear closed loop.

    Parameters
    ----------
    designs : Designs
        From :func:`rip_dash.design.design_all`; its plant is simulated and its
        gains are used.
    spec : SimSpec
        The scenario.

    Returns
    -------
    SimResult

    Raises
    ------
    SimError
        If the PID sample time is not a whole multiple of ``spec.dt``.
    """
    spec = SimSpec() if spec is None else spec
    return run_kernel(kernel_constants(designs.params, spec, designs), spec)


def simulate_plant(params: PlantParams, spec: SimSpec | None = None) -> SimResult:
    """Run the plant with no controller (``V = 0``), which needs no design.

    Any legal plant can be simulated so, an uncontrollable one too (``eta = 0``:
    a passive pendulum on a free arm).

    Parameters
    ----------
    params : PlantParams
        The plant.
    spec : SimSpec, optional
        The scenario; its controller must be ``'none'`` (default: ``SimSpec(controller='none')``).

    Returns
    -------
    SimResult

    Raises
    ------
    SimError
        If ``spec.controller`` is not ``'none'``.
    """
    spec = SimSpec(controller="none") if spec is None else spec
    if spec.controller != "none":
        raise SimError(
            f"simulate_plant runs the plant without a controller, got controller {spec.controller!r}; "
            "use simulate(design_all(params), spec)"
        )
    return run_kernel(kernel_constants(params, spec), spec)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel for both models now.

    Call at start-up so a user's first action never waits for the compiler.
    """
    from rip_dash.design import design_all

    d = design_all(PlantParams())
    for model in MODELS:
        simulate(d, SimSpec(model=model, duration=0.01))
    simulate_plant(PlantParams(Tc=0.01), SimSpec(controller="none", duration=0.01))  # the stick/slip kernel
