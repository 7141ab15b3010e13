"""The dashboard's controls: what each input is, its slider range, and where its value goes.

Every control of the dashboard is one :class:`Control` in :data:`CONTROLS`:
its label (the paper's symbol first), its range and where its value goes
(plant, design or simulation input); :data:`CONTROL_BY_NAME` keeps those the
engine has. Also declared here: the stabilisers (:data:`CONTROLLERS`), the
scenarios (:data:`SCENARIOS`), and which controls edit the plant
(:data:`PLANT_CONTROLS`) or scale with it (:data:`SCALED_CONTROLS`).
The values of the controls (defaults, ranges that follow a plant, checks, and
the conversion to and from the engine's inputs) are in :mod:`rip_dash.ui.panel.values`.
No viser, and no physics or design math.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

from rip_dash.controllers import LABELS
from rip_dash.design import MAX_DELAY_SAMPLES, DesignSpec
from rip_dash.design.estimator_spec import ESTIMATORS
from rip_dash.sim.simulate import SimSpec

__all__ = [
    "CONTROLLERS",
    "CONTROLS",
    "CONTROL_BY_NAME",
    "DESIGN_FIELDS",
    "ESTIMATOR_CHOICES",
    "ESTIMATOR_INPUTS",
    "PLANT_CONTROLS",
    "SCALED_CONTROLS",
    "SCENARIOS",
    "SIM_FIELDS",
    "TUPLE_FIELDS",
    "Control",
]

#: The stabilisers compared, in display order, with their display names (the registry's).
CONTROLLERS: dict[str, str] = dict(LABELS)

#: The estimators offered, in display order (the engine's names).
ESTIMATOR_CHOICES: tuple[str, ...] = ESTIMATORS
#: Which estimator reads each estimator control (the others hide it).
ESTIMATOR_INPUTS: dict[str, frozenset[str]] = {
    "filter_hz": frozenset({"derivative", "observer", "kalman"}),
    "observer_speed": frozenset({"observer"}),
    "process_noise": frozenset({"kalman"}),
}

#: Scenario names shown in the page.
SCENARIOS: dict[str, str] = {
    "balance": "Balance: release near upright",
    "swingup": "Swing-up: start hanging at rest",
}

Kind = Literal["slider", "log", "number"]
Target = Literal["design", "plant", "sim", "x0", "ui"]

#: The fields of the engine's input objects, which the controls' names refer to.
DESIGN_FIELDS = frozenset(f.name for f in fields(DesignSpec))
SIM_FIELDS = frozenset(f.name for f in fields(SimSpec))


@dataclass(frozen=True, slots=True)
class Control:
    """One numeric control of the dashboard.

    Parameters
    ----------
    name : str
        Key of the value (a ``DesignSpec`` or ``SimSpec`` field, or a key of
        the tuple fields such as ``q22`` or ``Ki``).
    label : str
        Label in the page, the paper's symbol first.
    lo, hi, step : float
        Slider range and step (for ``log`` controls: of ``log10`` of the value).
    hint : str
        Tooltip.
    folder : str
        Folder the control lives in.
    kind : {'slider', 'log', 'number'}
        A linear slider, a log-scale slider paired with a number box, or a
        number box alone.
    target : {'design', 'plant', 'sim', 'x0', 'ui'}
        Where the value goes.
    scale : float
        Factor from the displayed unit to the engine's unit (degrees to radians).
    minimum : float
        Smallest value a typed entry may have (``log`` controls, whose box
        accepts any value beyond the slider's range); ``-inf`` for none.
    exclusive_minimum : bool
        The value must be strictly above ``minimum`` (R > 0) rather than at
        least ``minimum`` (q >= 0).
    integer : bool
        The value must be a whole number (samples, encoder counts).
    """

    name: str
    label: str
    lo: float
    hi: float
    step: float
    hint: str
    folder: str
    kind: Kind = "slider"
    target: Target = "design"
    scale: float = 1.0
    minimum: float = -math.inf
    exclusive_minimum: bool = False
    integer: bool = False


_DEG = math.pi / 180.0

#: Tuple-valued design fields, split into one control per element.
TUPLE_FIELDS: dict[str, tuple[str, ...]] = {
    "q": ("q11", "q22", "q33", "q44"),
    "pid_inner": ("Ki", "za", "zb"),
    "pid_outer": ("Ko", "zc"),
}

CONTROLS: tuple[Control, ...] = (
    # FSF
    Control(
        "omega0",
        "ω0 (ITAE) [rad/s]",
        2.0,
        30.0,
        0.1,
        "Natural frequency of the 4th-order ITAE poles of the full state feedback (Ackermann).",
        "FSF",
    ),
    # LQR
    Control(
        "q11",
        "q11 (θ)",
        -3.0,
        3.0,
        0.05,
        "LQR weight on the arm angle θ (log10 slider; type any value >= 0 in the box, e.g. 0.001 or 1e-3).",
        "LQR",
        "log",
        minimum=0.0,
    ),
    Control(
        "q22", "q22 (α)", -3.0, 3.0, 0.05, "LQR weight on the pendulum angle α.", "LQR", "log", minimum=0.0
    ),
    Control(
        "q33", "q33 (θ̇)", -3.0, 3.0, 0.05, "LQR weight on the arm velocity θ̇.", "LQR", "log", minimum=0.0
    ),
    Control(
        "q44",
        "q44 (α̇)",
        -3.0,
        3.0,
        0.05,
        "LQR weight on the pendulum velocity α̇ (far left of the slider is 0.001; type 0 in the box).",
        "LQR",
        "log",
        minimum=0.0,
    ),
    Control(
        "R",
        "R (input) [1/V²]",
        -3.0,
        2.0,
        0.05,
        "LQR weight on the voltage; must be > 0.",
        "LQR",
        "log",
        minimum=0.0,
        exclusive_minimum=True,
    ),
    # PID
    Control(
        "Ki",
        "Ki (C1 gain) [V/rad]",
        -50.0,
        300.0,
        1.0,
        "Gain of C1(z) = Ki (z-za)(z-zb) / (z (z-1)) acting on α.",
        "PID",
    ),
    Control("za", "za (C1 zero)", -1.0, 1.0, 0.005, "First zero of C1(z).", "PID"),
    Control("zb", "zb (C1 zero)", -1.0, 1.0, 0.005, "Second zero of C1(z).", "PID"),
    Control(
        "Ko", "Ko (C2 gain) [V/rad]", -60.0, 20.0, 0.5, "Gain of C2(z) = Ko (z-zc) / z acting on θ.", "PID"
    ),
    Control("zc", "zc (C2 zero)", -1.0, 1.0, 0.005, "Zero of C2(z).", "PID"),
    Control(
        "ts",
        "T (sample time) [s]",
        0.001,
        0.05,
        0.001,
        "PID sample time; a whole number of milliseconds.",
        "PID",
    ),
    # swing-up and catch
    Control(
        "energy_gain",
        "μ (energy gain)",
        0.0,
        300.0,
        1.0,
        "Energy swing-up gain [rad/(s² J)].",
        "Swing-up & catch",
    ),
    Control(
        "energy_target",
        "Eᵣ (energy target) [J]",
        -0.05,
        0.5,
        0.005,
        "Pendulum energy aimed at (0 is upright at rest).",
        "Swing-up & catch",
    ),
    Control(
        "accel_max",
        "a_max (arm accel.) [rad/s²]",
        5.0,
        200.0,
        1.0,
        "Limit of the commanded arm acceleration during swing-up.",
        "Swing-up & catch",
    ),
    Control(
        "centring",
        "k_c (arm centring) [1/s²]",
        0.0,
        10.0,
        0.1,
        "Arm-centring stiffness during swing-up.",
        "Swing-up & catch",
    ),
    Control(
        "centring_damping",
        "k_d (arm damping) [1/s]",
        0.0,
        10.0,
        0.1,
        "Arm-velocity damping during swing-up.",
        "Swing-up & catch",
    ),
    Control(
        "zeta",
        "ζ (PD loop damping)",
        0.3,
        0.99,
        0.01,
        "Damping ratio of the paper's inner PD position loop (Kp, Kd).",
        "Swing-up & catch",
    ),
    Control(
        "tp",
        "t_p (PD peak time) [s]",
        0.03,
        0.5,
        0.005,
        "Peak time of the inner PD position loop.",
        "Swing-up & catch",
    ),
    Control(
        "catch_enter_deg",
        "catch: enter |α| < [°]",
        1.0,
        30.0,
        0.5,
        "Switch to the stabiliser when |α| is below this.",
        "Swing-up & catch",
    ),
    Control(
        "catch_exit_deg",
        "catch: exit |α| > [°]",
        2.0,
        60.0,
        0.5,
        "Give up balancing when |α| exceeds this (must be >= enter).",
        "Swing-up & catch",
    ),
    # FSF/LQR sampling (the discrete designs)
    Control(
        "ts_fb",
        "T_fb (FSF/LQR sample period) [ms]",
        1.0,
        20.0,
        1.0,
        "Sample period of the FSF/LQR loop; the discrete gains are designed at it (ZOH) and the "
        "simulation runs the FSF/LQR law every T_fb.",
        "Sampling",
        scale=1e-3,
        integer=True,
    ),
    Control(
        "delay_samples",
        "d (delay the discrete design assumes) [samples]",
        0.0,
        float(MAX_DELAY_SAMPLES),
        1.0,
        "Samples of T_fb between measuring and applying that the discrete designs are augmented for; "
        "their gains then act on the last d commanded voltages too.",
        "Sampling",
        integer=True,
    ),
    # the estimator of the FSF/LQR state (its choice is a dropdown of the panel)
    Control(
        "filter_hz",
        "f_c (derivative filter) [Hz]",
        1.0,
        100.0,
        0.5,
        "Cutoff of the filtered derivative of the measured angles: the derivative estimator's, and the "
        "swing-up's with the observer and the Kalman filter (and the PID's on quantised encoders).",
        "Estimator",
        target="sim",
    ),
    Control(
        "observer_speed",
        "observer speed [× closed loop]",
        0.5,
        10.0,
        0.1,
        "How many times faster than the closed-loop poles the observer's poles are (z_obs = z_cl^speed).",
        "Estimator",
        target="sim",
    ),
    Control(
        "process_noise",
        "Q_w (process noise) [V²]",
        -6.0,
        2.0,
        0.05,
        "Variance of the input disturbance the Kalman filter assumes, per sample; must be > 0. Larger: "
        "the filter trusts the encoders more (faster, noisier estimate).",
        "Estimator",
        "log",
        target="sim",
        minimum=0.0,
        exclusive_minimum=True,
    ),
    # scenario
    Control("theta0", "θ0 [°]", -90.0, 90.0, 0.5, "Initial arm angle.", "Scenario", target="x0", scale=_DEG),
    Control(
        "alpha0",
        "α0 [°]",
        -180.0,
        180.0,
        0.5,
        "Initial pendulum angle, 0 upright, ±180 hanging.",
        "Scenario",
        target="x0",
        scale=_DEG,
    ),
    Control("thetadot0", "θ̇0 [rad/s]", -10.0, 10.0, 0.1, "Initial arm velocity.", "Scenario", target="x0"),
    Control(
        "alphadot0", "α̇0 [rad/s]", -10.0, 10.0, 0.1, "Initial pendulum velocity.", "Scenario", target="x0"
    ),
    Control("duration", "duration [s]", 1.0, 30.0, 0.5, "Simulated time.", "Scenario", target="sim"),
    Control(
        "Vmax",
        "Vmax [V]",
        1.0,
        24.0,
        0.5,
        "Amplifier voltage limit (saturation).",
        "Scenario",
        target="plant",
    ),
    Control(
        "delay",
        "delay [samples of T_fb]",
        0.0,
        10.0,
        1.0,
        "Delay between measuring and applying, in samples of the FSF/LQR period T_fb. With the PID it "
        "must also be a whole number of the PID's samples T.",
        "Scenario",
        target="sim",
        integer=True,
    ),
    Control(
        "counts",
        "encoder counts [/rev]",
        2.0,
        2.0**31,
        1.0,
        "Encoder counts per revolution of both angles, used when the encoders are on.",
        "Scenario",
        kind="number",
        target="sim",
        minimum=2.0,
        integer=True,
    ),
    Control(
        "noise_std",
        "noise σ [°]",
        0.0,
        0.5,
        0.01,
        "White noise on each measured angle.",
        "Scenario",
        target="sim",
        scale=_DEG,
    ),
    # the plant's model effects (each 0 or the uniform rod on the paper's plant)
    Control(
        "lp",
        "lp (pivot to centre of mass) [m]",
        0.01675,
        0.335,
        0.001,
        "Distance from the pendulum's pivot to its centre of mass (uniform rod: L/2).",
        "Plant",
        target="plant",
    ),
    Control(
        "Jp",
        "Jp (inertia about the c.o.m.) [kg m²]",
        -6.0,
        -2.0,
        0.05,
        "Pendulum inertia about its centre of mass (uniform rod: m L²/12); type any value >= 0.",
        "Plant",
        "log",
        target="plant",
        minimum=0.0,
    ),
    Control(
        "Bp",
        "Bp (pendulum damping) [N m s/rad]",
        -6.0,
        -2.0,
        0.05,
        "Viscous damping at the pendulum pivot (far left of the slider: type 0 in the box).",
        "Plant",
        "log",
        target="plant",
        minimum=0.0,
    ),
    Control(
        "Tc",
        "Tc (arm Coulomb friction) [N m]",
        -5.0,
        -1.0,
        0.05,
        "Coulomb friction with stiction on the arm, arm side (0: none).",
        "Plant",
        "log",
        target="plant",
        minimum=0.0,
    ),
    Control(
        "tap",
        "tap Δα̇ [rad/s]",
        -10.0,
        10.0,
        0.5,
        "Size of the tap on the pendulum (a step in α̇).",
        "Scenario",
        target="ui",
    ),
)

#: Controls by name, restricted to the fields the engine currently has.
CONTROL_BY_NAME: dict[str, Control] = {}
for _c in CONTROLS:
    _parent = next((k for k, v in TUPLE_FIELDS.items() if _c.name in v), _c.name)
    if _c.target == "design" and _parent not in DESIGN_FIELDS:
        continue
    if _c.target == "sim" and _c.name not in SIM_FIELDS:
        continue
    CONTROL_BY_NAME[_c.name] = _c


#: Plant parameters the dashboard edits (the rest come from the preset or a loaded file).
PLANT_CONTROLS = ("Vmax", "lp", "Jp", "Bp", "Tc")
#: Swing-up inputs whose defaults and slider ranges scale with the plant (design.default_design).
SCALED_CONTROLS = ("energy_gain", "energy_target", "accel_max", "centring", "centring_damping")
