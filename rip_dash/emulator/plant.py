"""The emulated rig's plant, stepped one device sample at a time: :class:`Plant`.

The physics are the simulator's own parts, in the order of software in the loop
(:func:`rip_dash.firmware.sil.run_sil`), so a voltage sequence gives the same trajectory bit for
bit:

* at sample ``k`` the encoders read the state plus the sample's measurement noise (one draw of
  ``N(0, noise_std)`` per angle per sample from ``numpy.random.default_rng(seed)``, the same
  stream ``run_sil`` and the simulator draw), rounded to the nearest count
  (``floor(angle / quantum + 0.5)``, ``quantum = 2 pi / counts``), alpha's count 0 upright;
* the voltage the device commands at sample ``k`` goes through a delay line of ``delay``
  samples (0 V before the first one arrives) and is held over the sample period;
* the period is ``substeps`` RK4 steps (:func:`rip_dash.sim.kernel.integrate`: Karnopp's stick/slip
  step when the plant has Coulomb friction ``Tc``), with ``sin``/``cos`` of alpha carried by the
  kernel and resynchronised every :data:`rip_dash.sim.kernel.RESYNC_EVERY` samples.

There is no divergence stop: a rig does not stop its physics, and the device's own arm-angle
limit is what ends a runaway (the voltage is bounded by the device's clamp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rip_dash.emulator.errors import EmulatorError
from rip_dash.plant.model import MODELS, PlantCoefficients, model_id
from rip_dash.plant.params import PlantParams
from rip_dash.sim.kernel import RESYNC_EVERY, integrate

__all__ = ["NOISE_BLOCK", "EmulatorError", "Plant", "PlantConfig"]

#: Measurement-noise samples drawn at once (the stream is the same as one draw of all of them).
NOISE_BLOCK = 4096
#: Longest delay line [samples].
MAX_DELAY = 1000


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """The emulated plant and its sensors.

    Parameters
    ----------
    params : PlantParams
        The plant (its friction ``Beq``, ``Bp``, ``Tc`` included).
    model : {'paper', 'full'}
        The nonlinear model integrated.
    ts : float
        Sample period [s]: the device's, a whole number of microseconds in [100 µs, 100 ms].
    substeps : int
        RK4 steps per sample period, 1 to 100.
    counts_theta, counts_alpha : int
        Encoder counts per revolution, >= 2.
    noise_std : float
        Standard deviation of the white noise on each measured angle [rad], >= 0.
    delay : int
        Samples from the device's command to the motor, 0 to :data:`MAX_DELAY`.
    seed : int
        Seed of the measurement noise, >= 0.
    x0 : 4 floats
        Initial state ``[theta, alpha, theta_dot, alpha_dot]`` [rad, rad, rad/s, rad/s]; the
        default is the pendulum hanging at rest.
    """

    params: PlantParams = field(default_factory=PlantParams)
    model: str = "paper"
    ts: float = 0.001
    substeps: int = 1
    counts_theta: int = 4096
    counts_alpha: int = 4096
    noise_std: float = 0.0
    delay: int = 0
    seed: int = 0
    x0: tuple[float, float, float, float] = (0.0, math.pi, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.params, PlantParams):
            raise EmulatorError("params must be a PlantParams")
        if self.model not in MODELS:
            raise EmulatorError(f"unknown model {self.model!r}; choose one of: {', '.join(MODELS)}")
        ts = self.ts
        if isinstance(ts, bool) or not isinstance(ts, int | float) or not 1e-4 <= ts <= 0.1:
            raise EmulatorError(f"the sample period must be in [1e-4, 0.1] s, got {ts!r}")
        if abs(ts * 1e6 - round(ts * 1e6)) > 1e-6:
            raise EmulatorError(f"the sample period {ts!r} s is not a whole number of microseconds")
        for name, lo, hi in (
            ("substeps", 1, 100),
            ("counts_theta", 2, 2**31),
            ("counts_alpha", 2, 2**31),
            ("delay", 0, MAX_DELAY),
            ("seed", 0, 2**63),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise EmulatorError(f"{name} must be a whole number in [{lo}, {hi}], got {v!r}")
        n = self.noise_std
        if isinstance(n, bool) or not isinstance(n, int | float) or not (math.isfinite(n) and n >= 0):
            raise EmulatorError(f"noise_std must be a finite number >= 0 rad, got {n!r}")
        try:
            x0 = tuple(float(v) for v in self.x0)
        except (TypeError, ValueError):
            raise EmulatorError(f"x0 must be 4 numbers, got {self.x0!r}") from None
        if len(x0) != 4 or not all(math.isfinite(v) for v in x0):
            raise EmulatorError(f"x0 must be 4 finite numbers [theta, alpha, theta_dot, alpha_dot], got {x0}")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "noise_std", float(n))
        object.__setattr__(self, "ts", float(ts))

    @property
    def ts_us(self) -> int:
        """The sample period [µs]."""
        return round(self.ts * 1e6)


class Plant:
    """The plant of a :class:`PlantConfig`, advanced one sample at a time.

    At each sample: read :attr:`state` and :meth:`counts`, then :meth:`step` with the voltage
    the device commanded, which returns the voltage applied over the period (after the delay)
    and integrates to the next sample.
    """

    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        p = config.params
        self._pc = PlantCoefficients.of(p)
        self._friction = p.Tc if p.Tc > 0 else None
        self._mid = int(model_id(config.model))
        self._h = config.ts / config.substeps
        self._q = (2.0 * math.pi / config.counts_theta, 2.0 * math.pi / config.counts_alpha)
        self._rng = np.random.default_rng(config.seed) if config.noise_std > 0 else None
        self._noise = np.zeros((0, 2))
        self._hist = [0.0] * (config.delay + 1)
        self.k = 0
        self._th, self._al, self._thd, self._ald = config.x0
        self._s, self._c = math.sin(self._al), math.cos(self._al)

    @property
    def state(self) -> tuple[float, float, float, float]:
        """``(theta, alpha, theta_dot, alpha_dot)`` at sample :attr:`k` [rad, rad, rad/s, rad/s]."""
        return self._th, self._al, self._thd, self._ald

    def _sample_noise(self) -> tuple[float, float]:
        j = self.k % NOISE_BLOCK
        if j == 0 or self._noise.shape[0] == 0:
            self._noise = self._rng.normal(0.0, self.config.noise_std, size=(NOISE_BLOCK, 2))
        return float(self._noise[j, 0]), float(self._noise[j, 1])

    def counts(self) -> tuple[int, int]:
        """The encoders' counts at sample :attr:`k`: noise, then the nearest count."""
        th, al = self._th, self._al
        if self._rng is not None:
            n0, n1 = self._sample_noise()
            th, al = th + n0, al + n1
        return math.floor(th / self._q[0] + 0.5), math.floor(al / self._q[1] + 0.5)

    def step(self, volts: float) -> float:
        """Take the voltage commanded at sample :attr:`k` [V]; integrate to ``k + 1``.

        Returns the voltage applied over this period [V]: the one commanded ``delay`` samples
        ago (0 V before).
        """
        k, hist = self.k, self._hist
        nh = len(hist)
        hist[k % nh] = float(volts)
        va = hist[(k - nh + 1) % nh] if k >= nh - 1 else 0.0
        if k % RESYNC_EVERY == 0:
            self._s, self._c = math.sin(self._al), math.cos(self._al)
        cfg = self.config
        self._th, self._al, self._thd, self._ald, self._s, self._c = integrate(
            self._mid, self._th, self._al, self._thd, self._ald, self._s, self._c, va, self._h,
            cfg.substeps, self._pc, self._friction,
        )  # fmt: skip
        self.k = k + 1
        return va
