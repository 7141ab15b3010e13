"""The ``your-rig`` lab's recording: a rig the student has not seen, made by rip_dash's own simulator.

The rig is the ``rotpen-srv02`` preset (Quanser's SRV02 + ROTPEN data) with four
parameters changed to :data:`RIG_PARAMS`, the values ``docs/labs.md`` documents for the
teacher (the lab's text does not show them). :func:`make_recording` runs it with
:func:`rip_dash.sim.simulate.simulate` -- the energy swing-up from just off hanging and the
LQR catch and balance, every design made for the rig itself, the loop measuring
quantised (4096 counts/rev) and noisy angles -- and writes what a rig's logger would:
the angles with white noise of :data:`NOISE_STD` then quantised to the encoder's counts,
and the voltage applied, at 1 kHz, in ``rip-dash identify``'s CSV format
(:mod:`rip_dash.recording`). Deterministic: fixed seeds, so ``scripts/make_your_rig.py``
regenerates the shipped ``rip_dash/data/labs/your-rig.csv`` (``tests/test_lab.py`` checks it).
"""

from __future__ import annotations

import math
from pathlib import Path

from rip_dash.plant.params import PlantParams, load_preset

__all__ = [
    "COUNTS",
    "DURATION",
    "NOISE_STD",
    "RIG_BASE",
    "RIG_CSV",
    "RIG_PARAMS",
    "make_recording",
    "rig_params",
]

#: The preset the rig is a variant of (the lab's preset, where the student's fit starts).
RIG_BASE = "rotpen-srv02"
#: The rig's own values of the parameters the lab identifies (SI: kg m^2, -, N m s/rad, N m s/rad).
RIG_PARAMS: dict[str, float] = {"Jeq": 0.0038, "eta": 0.58, "Beq": 0.0041, "Bp": 0.0016}
#: Encoder counts per revolution of both angles.
COUNTS = 4096
#: Standard deviation of the white noise on each recorded angle [rad], before quantisation.
NOISE_STD = 5e-4
#: Length of the recording [s] (1 kHz samples).
DURATION = 6.0
#: The start: arm at 0, pendulum 0.05 rad off hanging, at rest [rad, rad, rad/s, rad/s].
_X0 = (0.0, math.pi - 0.05, 0.0, 0.0)
_LOOP_SEED = 11  # the measurement noise the controller sees
_LOG_SEED = 3  # the noise on the recorded angles
#: The shipped recording.
RIG_CSV = Path(__file__).resolve().parent.parent / "data" / "labs" / "your-rig.csv"


def rig_params() -> PlantParams:
    """The rig's plant: :data:`RIG_BASE` with :data:`RIG_PARAMS`."""
    return load_preset(RIG_BASE).replace(**RIG_PARAMS)


def make_recording() -> str:
    """The text of the rig's recording (``t,theta,alpha,u``; ``#`` lines say what it is).

    Returns
    -------
    str
        The CSV file, identical on every call.
    """
    import numpy as np

    from rip_dash.design import default_design, design_all
    from rip_dash.sim.simulate import SimSpec, simulate

    plant = rig_params()
    spec = SimSpec(
        swingup=True,
        x0=_X0,
        duration=DURATION,
        quantize=True,
        counts=COUNTS,
        noise_std=NOISE_STD,
        seed=_LOOP_SEED,
    )
    res = simulate(design_all(plant, default_design(plant)), spec)
    rng = np.random.default_rng(_LOG_SEED)
    q = 2.0 * math.pi / COUNTS
    theta = q * np.round((res.x[:, 0] + rng.normal(0.0, NOISE_STD, res.t.size)) / q)
    alpha = q * np.round((res.x[:, 1] + rng.normal(0.0, NOISE_STD, res.t.size)) / q)
    lines = [
        "# your-rig: a rotary inverted pendulum, logged at 1 kHz while its controller swings the",
        "# pendulum up from hanging and balances it. Encoders 4096 counts/rev.",
        "# t [s], theta [rad], alpha [rad, 0 upright], u [V] applied until the next sample.",
        "# Made by rip_dash's simulator (scripts/make_your_rig.py); read by rip-dash identify.",
        "t,theta,alpha,u",
    ]
    lines += [
        f"{t:.3f},{th:.10g},{al:.10g},{u:.10g}"
        for t, th, al, u in zip(res.t, theta, alpha, res.u, strict=True)
    ]
    return "\n".join(lines) + "\n"
