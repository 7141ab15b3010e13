"""Open-loop voltage sequences for identifying a rig: steps, a PRBS and a chirp.

Each function returns the voltage [V] of every sample, ``n = round(duration / ts)`` of them,
for :meth:`rip_dash.link.client.RigLink.play_open_loop` (``rip-dash rig record``). The device
plays one per sample period ``ts`` and clamps them to its own Vmax.

On a rig the arm has to stay within the device's arm-angle limit, and an open-loop voltage
with a non-zero mean turns the arm without bound (its velocity settles at ``K1 V / p``, about
1.8 rad/s per volt on the ``paper`` preset). So the steps come in *doublets* (``+a`` then ``-a``
for the same time) and the PRBS is Manchester-coded (each bit ``b`` is ``+b`` then ``-b``):
every pair has zero mean and brings the arm back near where it started, up to friction. The
chirp is a sine, whose arm excursion is largest at its lowest frequency, about
``K1 A / (p 2 pi f0)`` (1.7 rad at 3 V from 0.5 Hz on ``paper``): choose the amplitude for the
rig.

=========  ====================================================================================
``steps``  doublets: a level ``a`` drawn in ``[A/2, A]`` with a random sign, held ``T`` drawn in
           ``[0.3, 1.2]`` s, then ``-a`` for ``T``
``prbs``   a pseudo-random binary sequence of ``+-A``, Manchester-coded, each half held 50 ms
``chirp``  ``A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))``, a linear sweep from ``f0 = 0.5`` to
           ``f1 = 4`` Hz over the duration ``T``
=========  ====================================================================================
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rip_dash.errors import RipDashError

__all__ = ["EXPERIMENTS", "ExperimentError", "chirp", "experiment", "prbs", "steps"]

#: Most samples of one experiment (10^7, a recording's limit).
MAX_SAMPLES = 10**7


class ExperimentError(RipDashError):
    """An experiment's inputs are invalid (one-line message)."""


def _samples(amplitude: float, duration: float, ts: float) -> int:
    for name, v in (("amplitude", amplitude), ("duration", duration), ("sample period", ts)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
            raise ExperimentError(f"the experiment's {name} must be a finite number > 0, not {v!r}")
    n = int(round(duration / ts))
    if not 1 <= n <= MAX_SAMPLES:
        raise ExperimentError(
            f"the experiment has {n} samples ({duration:g} s at {ts:g} s); it needs 1 to {MAX_SAMPLES:.0e}"
        )
    return n


def steps(
    amplitude: float,
    duration: float,
    ts: float,
    seed: int = 0,
    *,
    hold: tuple[float, float] = (0.3, 1.2),
) -> np.ndarray:
    """Step doublets (module docstring).

    Parameters
    ----------
    amplitude : float
        Largest level ``A`` [V], > 0.
    duration : float
        Length [s], > 0.
    ts : float
        Sample period [s], > 0.
    seed : int
        Seed of the levels and holds.
    hold : (float, float)
        Shortest and longest hold of one half of a doublet [s].

    Returns
    -------
    ndarray, shape (n,)
        The voltages [V].
    """
    n = _samples(amplitude, duration, ts)
    lo, hi = (float(h) for h in hold)
    if not (0 < lo <= hi):
        raise ExperimentError(f"the steps' holds must satisfy 0 < shortest <= longest, not {hold!r}")
    rng = np.random.default_rng(seed)
    out = np.zeros(n)
    k = 0
    while k < n:
        a = amplitude * rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0])
        m = max(1, int(round(rng.uniform(lo, hi) / ts)))
        out[k : k + m] = a
        out[k + m : k + 2 * m] = -a
        k += 2 * m
    return out


def prbs(amplitude: float, duration: float, ts: float, seed: int = 0, *, hold: float = 0.05) -> np.ndarray:
    """A Manchester-coded pseudo-random binary sequence of ``+-amplitude`` [V] (module docstring).

    ``hold`` [s] is the time of each half bit; the other parameters as :func:`steps`.
    """
    n = _samples(amplitude, duration, ts)
    if not (isinstance(hold, int | float) and math.isfinite(hold) and hold > 0):
        raise ExperimentError(f"the PRBS hold must be a finite number of seconds > 0, not {hold!r}")
    m = max(1, int(round(hold / ts)))
    bits = np.random.default_rng(seed).choice([-1.0, 1.0], n // (2 * m) + 1)
    halves = np.column_stack([bits, -bits]).ravel()
    return amplitude * np.repeat(halves, m)[:n]


def chirp(
    amplitude: float, duration: float, ts: float, seed: int = 0, *, f0: float = 0.5, f1: float = 4.0
) -> np.ndarray:
    """A linear chirp of ``amplitude`` [V] from ``f0`` to ``f1`` [Hz] over ``duration`` (module
    docstring); ``seed`` is not used (the chirp is deterministic), other parameters as :func:`steps`."""
    n = _samples(amplitude, duration, ts)
    if not (0 < f0 <= f1 and math.isfinite(f1)):
        raise ExperimentError(f"the chirp's frequencies must satisfy 0 < f0 <= f1, not {f0!r}, {f1!r}")
    t = np.arange(n) * ts
    return amplitude * np.sin(2.0 * np.pi * (f0 * t + (f1 - f0) / (2.0 * duration) * t**2))


#: The experiments by name.
EXPERIMENTS: dict[str, Callable[..., np.ndarray]] = {"steps": steps, "prbs": prbs, "chirp": chirp}


def experiment(name: str, amplitude: float, duration: float, ts: float, seed: int = 0) -> np.ndarray:
    """The voltages of experiment ``name`` (:data:`EXPERIMENTS`) [V]; ExperimentError if unknown."""
    fn = EXPERIMENTS.get(name)
    if fn is None:
        raise ExperimentError(f"unknown experiment {name!r}; choose one of: {', '.join(EXPERIMENTS)}")
    return fn(amplitude, duration, ts, seed)
