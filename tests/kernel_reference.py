"""The scenarios of the stored reference trajectories (tests/data/kernel_reference.npz).

``python tests/kernel_reference.py`` (with ``PYTHONPATH`` on the worktree) rewrites the file
from the kernel as it is; ``tests/test_simulate.py`` checks each scenario's run against it.
Rewrite it only when a change of the loop's behaviour is meant.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

PATH = Path(__file__).parent / "data" / "kernel_reference.npz"
EVERY = 5  # samples kept: every 5th, and the last

#: name: (preset, SimSpec keyword arguments, PlantParams overrides)
SCENARIOS: dict[str, tuple[str, dict, dict]] = {
    "fsf_balance": ("paper", {"controller": "fsf", "duration": 2.0}, {}),
    "lqr_balance_full": ("paper", {"controller": "lqr", "model": "full", "duration": 2.0}, {}),
    "pid_balance": ("paper", {"controller": "pid", "duration": 2.0}, {}),
    "lqr_swingup": (
        "paper",
        {"controller": "lqr", "swingup": True, "x0": (0.0, math.pi, 0.0, 0.0), "duration": 8.0},
        {},
    ),
    "fsf_swingup_qube": (
        "qube-servo-2",
        {"controller": "fsf", "swingup": True, "x0": (0.0, math.pi, 0.0, 0.0), "duration": 8.0},
        {},
    ),
    "pid_swingup_impulse": (
        "paper",
        {
            "controller": "pid",
            "swingup": True,
            "x0": (0.0, 3.0, 0.0, 0.0),
            "duration": 6.0,
            "impulse_time": 4.0,
            "impulse": 4.0,
        },
        {},
    ),
    "lqr_quantised_noisy": (
        "paper",
        {"controller": "lqr", "quantize": True, "noise_std": 0.002, "seed": 3, "duration": 2.0},
        {},
    ),
    "fsf_discrete_delay": (
        "paper",
        {"controller": "fsf", "discrete": True, "delay": 0.002, "duration": 2.0},
        {},
    ),
    "lqr_delay_continuous": ("paper", {"controller": "lqr", "delay": 0.003, "duration": 2.0}, {}),
    "lqr_friction_substeps": (
        "paper",
        {"controller": "lqr", "substeps": 3, "duration": 2.0},
        {"Tc": 0.002, "Bp": 1e-5},
    ),
    "none_plant": ("paper", {"controller": "none", "x0": (0.1, 0.3, 0.0, 1.0), "duration": 2.0}, {}),
    "none_friction": (
        "paper",
        {"controller": "none", "x0": (0.0, 0.5, 2.0, 0.0), "duration": 2.0},
        {"Tc": 0.01},
    ),
}


def run(name: str):
    """The scenario's :class:`rip_dash.sim.simulate.SimResult`."""
    from dataclasses import replace

    from rip_dash.design import design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.sim.simulate import SimSpec, simulate, simulate_plant

    preset, kw, over = SCENARIOS[name]
    params = replace(load_preset(preset), **over) if over else load_preset(preset)
    spec = SimSpec(**kw)
    return simulate_plant(params, spec) if spec.controller == "none" else simulate(design_all(params), spec)


def kept(n: int) -> np.ndarray:
    """Indices of the stored samples of a run of ``n`` samples."""
    return np.unique(np.r_[np.arange(0, n, EVERY), n - 1])


def main() -> None:
    out = {}
    for name in SCENARIOS:
        r = run(name)
        k = kept(r.t.size)
        out[f"{name}.x"], out[f"{name}.u"], out[f"{name}.mode"] = r.x[k], r.u[k], r.mode[k]
        out[f"{name}.n"] = np.array(r.t.size)
        out[f"{name}.catches"] = np.array(r.catch_times)
        print(name, r.t.size, r.status, r.catch_times[:3])
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **out)


if __name__ == "__main__":
    main()
