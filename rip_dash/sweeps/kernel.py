"""The compiled loop of a sweep chunk: each record run by the kernel and summarised in place.

Each record of a chunk goes through :func:`rip_dash.sim.kernel.closed_loop`, the compiled
loop :func:`rip_dash.sim.simulate.run_kernel` runs (the same function, so each run is bitwise
the run ``run_kernel`` makes), and is summarised in the same compiled loop, so no
trajectory leaves the worker: final state, peak ``|V|``, first catch time, alpha's
settling time as :func:`rip_dash.results.metrics.step_metrics` defines it, and success by the
sweeps' definition (:mod:`rip_dash.sweeps.engine`). The records run on numba's threads
(``parallel=True``, a ``prange`` over the records) or one after the other on the calling
thread (what a process or Dask worker does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from rip_dash.results.metrics import SETTLING_BAND, TAIL_FRACTION
from rip_dash.sim.angles import wrap_deg
from rip_dash.sim.kernel import MAX_CATCHES, MODE_BALANCE, closed_loop

__all__ = ["SUCCESS_ALPHA_DEG", "SUCCESS_ALPHA_DOT_DEG", "Outcomes", "summarise_batch"]

SUCCESS_ALPHA_DEG = 1.0  # |alpha| at the end below this [deg]
SUCCESS_ALPHA_DOT_DEG = 10.0  # |alpha_dot| at the end below this [deg/s]


_F_COLS = 8  # final state (4), peak |V|, settling time, catch time, spare
_I_COLS = 3  # samples written, status (0 ok, 1 diverged), success


@njit(cache=True)
def _settling(X, M, m, dt, swingup, band, tail):
    """Alpha's settling time as :func:`rip_dash.results.metrics.step_metrics` defines it [s]."""
    start = 0
    if swingup:
        start = m
        for k in range(m):
            if M[k] == MODE_BALANCE:
                start = k
                break
    n = m - start
    if n < 3:
        return math.nan
    y = np.empty(n)  # alpha wrapped, in degrees, from the start of the response
    for k in range(n):
        y[k] = wrap_deg(X[start + k, 1])
    n_tail = max(1, int(math.ceil(tail * n)))
    y_ss = 0.0
    for k in range(n - n_tail, n):
        y_ss += y[k]
    y_ss /= n_tail
    peak, peak_dev = 0.0, 0.0
    for k in range(n):
        dv = y[k] - y_ss
        if abs(dv) > peak:  # the first largest deviation, as numpy's argmax
            peak, peak_dev = abs(dv), dv
    dev0 = y[0] - y_ss
    amplitude = dev0 if abs(dev0) >= 0.5 * peak else peak_dev  # step-like, else an excursion
    if amplitude == 0.0:
        return 0.0
    lim = band * abs(amplitude)
    last = -1
    for k in range(n - 1, -1, -1):
        if abs(y[k] - y_ss) > lim:
            last = k
            break
    if last < 0:
        return 0.0
    if last >= n - 1:
        return math.nan
    return (start + last + 1) * dt - start * dt


@njit(cache=True)
def _one(records, j, noise, noisy, F, I, alpha_tol, rate_tol, band, tail):
    rec = records[j : j + 1]
    n, dt = rec[0].n, rec[0].dt
    X = np.empty((n + 1, 4))
    U = np.empty(n + 1)
    M = np.empty(n + 1, dtype=np.int8)
    R = np.empty((n + 1, 2))  # the estimated rates (unread here)
    catches = np.empty(MAX_CATCHES)
    nz = noise[j, : n + 1] if noisy[j] else noise[j, :1]
    tc = rec[0].Tc  # as run_kernel: the friction case is chosen by type (None: no stick/slip)
    if tc > 0.0:
        m, status, _ = closed_loop(rec, nz, X, U, M, R, catches, tc)
    else:
        m, status, _ = closed_loop(rec, nz, X, U, M, R, catches, None)
    peak = 0.0
    catch_t = math.nan
    for k in range(m):
        peak = max(peak, abs(U[k]))
        if math.isnan(catch_t) and M[k] == MODE_BALANCE:
            catch_t = k * dt
    for c in range(4):
        F[j, c] = X[m - 1, c]
    F[j, 4] = peak
    F[j, 5] = _settling(X, M, m, dt, rec[0].swingup, band, tail)
    F[j, 6] = catch_t
    F[j, 7] = 0.0
    dv = 0 if status == 0 else 1
    ok = dv == 0 and m == n + 1
    al, ald = X[m - 1, 1], X[m - 1, 3]
    ok = ok and math.isfinite(al) and math.isfinite(ald)
    ok = ok and abs(wrap_deg(al)) < alpha_tol and abs(ald) * (180.0 / math.pi) < rate_tol
    I[j, 0] = m
    I[j, 1] = dv
    I[j, 2] = 1 if ok else 0


@njit(cache=True, parallel=True, nogil=True)
def _batch_parallel(records, noise, noisy, F, I, alpha_tol, rate_tol, band, tail):
    for j in prange(records.shape[0]):
        _one(records, j, noise, noisy, F, I, alpha_tol, rate_tol, band, tail)


@njit(cache=True, nogil=True)
def _batch_serial(records, noise, noisy, F, I, alpha_tol, rate_tol, band, tail):
    for j in range(records.shape[0]):
        _one(records, j, noise, noisy, F, I, alpha_tol, rate_tol, band, tail)


@dataclass(frozen=True)
class Outcomes:
    """Per-run summaries of a sweep (or a chunk of it), in run order.

    Attributes
    ----------
    success : ndarray of bool, (n,)
        The sweeps' success definition (module docstring).
    diverged : ndarray of bool, (n,)
    final_state : ndarray, (n, 4)
        The last state ``[theta, alpha, theta_dot, alpha_dot]`` [rad, rad/s] (alpha not wrapped).
    peak_voltage : ndarray, (n,)
        Largest ``|V|`` applied [V].
    settling_time : ndarray, (n,)
        Alpha's 2 % settling time [s] (:func:`rip_dash.results.metrics.step_metrics`); NaN if none.
    catch_time : ndarray, (n,)
        First sample in balance mode [s] (0 without swing-up); NaN if never.
    samples : ndarray of int, (n,)
        Samples simulated (fewer than ``duration / dt + 1`` when diverged).
    """

    success: np.ndarray
    diverged: np.ndarray
    final_state: np.ndarray
    peak_voltage: np.ndarray
    settling_time: np.ndarray
    catch_time: np.ndarray
    samples: np.ndarray

    def __len__(self) -> int:
        return int(self.success.size)

    @classmethod
    def _from_arrays(cls, F: np.ndarray, I: np.ndarray) -> Outcomes:
        return cls(
            success=I[:, 2].astype(bool),
            diverged=I[:, 1].astype(bool),
            final_state=F[:, :4].copy(),
            peak_voltage=F[:, 4].copy(),
            settling_time=F[:, 5].copy(),
            catch_time=F[:, 6].copy(),
            samples=I[:, 0].copy(),
        )

    @classmethod
    def concatenate(cls, parts: list[Outcomes]) -> Outcomes:
        """The outcomes of consecutive chunks as one."""
        names = cls.__dataclass_fields__
        return cls(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in names})

    def equal(self, other: Outcomes) -> bool:
        """Bitwise equality of every array (NaN equal to NaN)."""
        return all(
            np.array_equal(getattr(self, k), getattr(other, k), equal_nan=getattr(self, k).dtype.kind == "f")
            for k in self.__dataclass_fields__
        )


def summarise_batch(records: np.ndarray, noise: np.ndarray, noisy: np.ndarray, threads: int = 1) -> Outcomes:
    """Run and summarise a batch of kernel records.

    Parameters
    ----------
    records : ndarray of KERNEL_RECORD, (R,)
        From :func:`rip_dash.sim.kernel_constants.kernel_constants`, concatenated.
    noise : ndarray, (R, W, 2)
        Row ``j``'s first ``n + 1`` samples are record ``j``'s measurement noise [rad]
        when ``noisy[j]``; otherwise unused (``W`` may be 1).
    noisy : ndarray of bool, (R,)
    threads : int
        1: on the calling thread; more: numba's parallel loop on that many threads (not
        safe to call from two threads at once: :mod:`rip_dash.sweeps.engine` holds a lock).

    Returns
    -------
    Outcomes
    """
    F = np.empty((records.shape[0], _F_COLS))
    I = np.empty((records.shape[0], _I_COLS), dtype=np.int64)
    args = (
        records,
        noise,
        noisy,
        F,
        I,
        SUCCESS_ALPHA_DEG,
        SUCCESS_ALPHA_DOT_DEG,
        SETTLING_BAND,
        TAIL_FRACTION,
    )
    if threads <= 1:
        _batch_serial(*args)
    else:
        numba.set_num_threads(threads)
        numba.set_parallel_chunksize(1)  # runs differ in length (diverged ones stop early)
        _batch_parallel(*args)
    return Outcomes._from_arrays(F, I)
