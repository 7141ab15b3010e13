"""Software in the loop: a firmware step function closed on rip_dash's own plant, :func:`run_sil`.

The plant is stepped by the simulator's kernel parts themselves (:func:`rip_dash.sim.kernel.integrate`:
``substeps`` RK4 steps per ``dt`` with the kernel's carried ``sin``/``cos`` of alpha,
resynchronised every :data:`rip_dash.sim.kernel.RESYNC_EVERY` samples), with the scenario's
measurement noise (same seed), encoder quantisation (round to the nearest count, as
:func:`rip_dash.sim.kernel.measure`) and delay line (the voltage applied at sample ``k`` is the one
commanded at ``k - delay``, 0 V before). The firmware is called every ``ts / dt`` samples and
its voltage held in between.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from rip_dash.firmware.spec import FirmwareError
from rip_dash.plant.model import PlantCoefficients
from rip_dash.sim.kernel import RESYNC_EVERY, diverged, integrate

if TYPE_CHECKING:
    from rip_dash.design import Designs
    from rip_dash.sim.simulate import SimSpec

__all__ = ["SilRun", "run_sil"]


class SilRun:
    """A software-in-the-loop trajectory: ``x`` (n+1, 4) [rad, rad, rad/s, rad/s], ``u`` applied [V],
    ``mode`` (the firmware's after each call, held), ``samples`` written."""

    def __init__(self, x: np.ndarray, u: np.ndarray, mode: np.ndarray, samples: int) -> None:
        self.x, self.u, self.mode, self.samples = x, u, mode, samples


def run_sil(
    step: Callable[[int, int], float],
    mode: Callable[[], int],
    designs: Designs,
    sim: SimSpec,
    ts: float,
) -> SilRun:
    """Close the loop of ``sim`` on the plant of ``designs`` with ``step(theta_counts, alpha_counts)``.

    ``mode()`` reads the firmware's mode after each call; ``ts`` [s] is the firmware's period,
    a whole multiple of ``sim.dt``. The scenario must quantise (the firmware reads counts)
    and have no tap.
    """
    from rip_dash.sim.simulate import kernel_constants

    if not sim.quantize:
        raise FirmwareError("software in the loop reads encoder counts: the scenario must quantise")
    if sim.impulse_time is not None:
        raise FirmwareError("software in the loop does not model the tap")
    every = int(round(ts / sim.dt))
    if every < 1 or abs(ts / sim.dt - every) > 1e-6:
        raise FirmwareError(f"ts = {ts:g} s is not a whole multiple of dt = {sim.dt:g} s")
    r = kernel_constants(designs.params, sim.replace(controller="none"), None)[0]
    n, dt, nsub, mid, qstep = (
        int(r["n"]),
        float(r["dt"]),
        int(r["substeps"]),
        int(r["model"]),
        float(r["encoder_step"]),
    )
    pc = PlantCoefficients.of(designs.params)
    friction = designs.params.Tc if designs.params.Tc > 0 else None
    delay = int(r["delay_steps"])
    noise = (
        np.random.default_rng(sim.seed).normal(0.0, sim.noise_std, size=(n + 1, 2))
        if sim.noise_std > 0
        else None
    )
    h = dt / nsub
    th, al, thd, ald = (float(v) for v in sim.x0)
    s_al, c_al = math.sin(al), math.cos(al)
    hist = np.zeros(delay + 1)
    X, U, M = np.zeros((n + 1, 4)), np.zeros(n + 1), np.zeros(n + 1, dtype=np.int64)
    V, m = 0.0, 0
    for k in range(n + 1):
        if k % RESYNC_EVERY == 0:
            s_al, c_al = math.sin(al), math.cos(al)
        thm, alm = th, al
        if noise is not None:
            thm, alm = thm + noise[k, 0], alm + noise[k, 1]
        if k % every == 0:
            V = step(math.floor(thm / qstep + 0.5), math.floor(alm / qstep + 0.5))
            m = mode()
        hist[k % (delay + 1)] = V
        Va = hist[(k - delay) % (delay + 1)] if k >= delay else 0.0
        X[k] = th, al, thd, ald
        U[k], M[k] = Va, m
        if k == n:
            break
        th, al, thd, ald, s_al, c_al = integrate(mid, th, al, thd, ald, s_al, c_al, Va, h, nsub, pc, friction)
        if diverged(thd, ald):
            return SilRun(X[: k + 1], U[: k + 1], M[: k + 1], k + 1)
    return SilRun(X, U, M, n + 1)
