"""The controller's estimated rates, recorded per sample (``SimResult.rate_estimate``): what the
dashboard plots against the true rates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_dash.design import default_design, design_all
from rip_dash.plant.params import preset_info
from rip_dash.sim.simulate import SimSpec, simulate

EVERY = 5  # samples of dt = 1 ms per controller sample (ts_fb = 5 ms)


@pytest.fixture(scope="module")
def qube():
    """qube-servo-2 as its rig runs (ts_fb 5 ms, the discrete LQR for one sample of delay),
    its 2048-count encoders quantising, balancing from alpha = 5 deg for 3 s."""
    info = preset_info("qube-servo-2")
    designs = design_all(info.params, default_design(info.params).replace(ts_fb=0.005, delay_samples=1))
    spec = SimSpec(
        controller="lqr",
        discrete=True,
        delay=0.005,
        counts=info.encoder_counts,
        quantize=True,
        duration=3.0,
        x0=(0.0, math.radians(5.0), 0.0, 0.0),
    )
    return designs, spec


def test_the_true_estimator_records_the_exact_rates(qube):
    designs, spec = qube
    run = simulate(designs, spec.replace(estimator="true"))
    assert run.balanced
    assert run.rate_estimate.shape == (run.t.size, 2) and run.rate_estimate.dtype == np.float64
    assert np.array_equal(run.rate_estimate, run.x[:, 2:4])


def test_the_derivative_records_the_filtered_derivative_of_the_quantised_angles(qube):
    """At each controller sample ``v[k] = beta v[k-1] + (1 - beta)/ts (y[k] - y[k-1])`` of the
    encoder angles, from the initial rates; held between the controller's samples."""
    designs, spec = qube
    spec = spec.replace(estimator="derivative")
    run = simulate(designs, spec)
    assert run.balanced
    q, ts = 2.0 * math.pi / spec.counts, EVERY * spec.dt
    y = q * np.floor(run.x[::EVERY, :2] / q + 0.5)
    beta = math.exp(-2.0 * math.pi * spec.filter_hz * ts)
    v = np.empty_like(y)
    v[0] = spec.x0[2:]
    for k in range(1, len(y)):
        v[k] = beta * v[k - 1] + (1.0 - beta) / ts * (y[k] - y[k - 1])
    np.testing.assert_allclose(run.rate_estimate[::EVERY], v, rtol=0, atol=1e-9)
    held = np.repeat(run.rate_estimate[::EVERY], EVERY, axis=0)[: run.t.size]
    assert np.array_equal(run.rate_estimate, held)
    assert np.abs(v[:, 1]).max() > 0.5  # the test sees a moving pendulum, not zeros


def test_the_kalman_estimate_tracks_the_true_alpha_dot(qube):
    """At its samples, past the first 0.1 s, the Kalman filter's alpha_dot is within 0.1 rad/s of
    the true one (RMS within 0.025 rad/s). Why that bound: one encoder count in one sample is a
    rate of ``q / ts = 0.61 rad/s``, the resolution of a difference of two readings; the raw
    filtered derivative's error here reaches 0.18 rad/s past 1 s. The filter, which averages
    over its model, is measured at 0.054 rad/s max and 0.013 rad/s RMS: the bound keeps a
    margin of about two on that and is still six times finer than one count per sample."""
    designs, spec = qube
    run = simulate(designs, spec.replace(estimator="kalman"))
    assert run.balanced
    start = int(round(0.1 / spec.dt))
    err = (run.rate_estimate[:, 1] - run.x[:, 3])[start::EVERY]
    assert np.abs(err).max() < 0.1
    assert math.sqrt(np.mean(err**2)) < 0.025
    assert np.abs(run.x[:, 3]).max() > 1.0  # it tracks a swing of over 1 rad/s, not a still pendulum
