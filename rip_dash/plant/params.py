"""Physical parameters of the rotary inverted pendulum (Quanser SRV02 + ROTPEN).

One immutable :class:`PlantParams` holds the primary quantities, in SI units
and named as in Kumar & Rao's paper, plus four model effects that default to the
paper's plant: the pendulum's centre-of-mass distance ``lp`` and inertia ``Jp``
(absent, ``None``: the uniform rod, ``L/2`` and ``m L^2/12``), the pendulum-pivot
damping ``Bp`` and the arm's Coulomb friction ``Tc`` (both 0). Everything the
equations of motion use (``a, b, c, d, K1, K2, p, e``) is *derived* from them by
properties, so no number is stored twice (docs/model.md §2).

Why the ``paper`` preset differs from the paper's printed list
--------------------------------------------------------------
The paper never gives ``Jeq``; its efficiency ``eta = 0.87 x 0.85 = 0.7395``
does not reproduce its own gains; and its "L = 16.75 cm" is the centre-of-mass
distance, while its gains use the full length ``L = 0.335 m``. The preset keeps
every printed value it can and fits the two missing or inconsistent ones,
``Jeq = 0.00353458 kg m^2`` and ``eta = 0.616358``, which reproduce *both*
published gain vectors (FSF and LQR) to about 1e-4 relative. The ``paper-pid``
preset is the different plant behind the paper's section C; see
``docs/model.md`` §5 for the fits.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from rip_dash.errors import RipDashError

__all__ = [
    "OPTIONAL_PARAMS",
    "PARAM_INFO",
    "PRESETS",
    "ParamError",
    "PlantParams",
    "PresetInfo",
    "load_preset",
    "preset_info",
    "suggested_range",
]


class ParamError(RipDashError):
    """A plant parameter, preset or preset file is invalid."""


#: (unit, description, lower bound, upper bound, lower bound inclusive) per parameter.
PARAM_INFO: dict[str, tuple[str, str, float, float, bool]] = {
    "Rm": ("ohm", "armature resistance", 0.0, 1e3, False),
    "Km": ("V s/rad", "motor back-emf constant", 0.0, 10.0, False),
    "Kt": ("N m/A", "motor torque constant", 0.0, 10.0, False),
    "Kg": ("-", "total gear ratio", 0.0, 1e4, False),
    "eta": ("-", "combined motor and gearbox efficiency", 0.0, 1.0, True),
    "Jeq": ("kg m^2", "arm-side equivalent inertia of motor, gears and arm", 0.0, 10.0, False),
    "Beq": ("N m s/rad", "arm-side equivalent viscous friction", 0.0, 10.0, True),
    "r": ("m", "arm length, pivot to pendulum joint", 0.0, 10.0, False),
    "L": ("m", "FULL pendulum length (centre of mass at L/2)", 0.0, 10.0, False),
    "m": ("kg", "pendulum mass", 0.0, 100.0, False),
    "g": ("m/s^2", "gravitational acceleration", 0.0, 100.0, False),
    "Vmax": ("V", "amplifier voltage limit", 0.0, 1e3, False),
    "lp": ("m", "pivot to pendulum centre of mass (absent: L/2, the uniform rod)", 0.0, 10.0, False),
    "Jp": ("kg m^2", "pendulum inertia about its centre of mass (absent: m L^2/12)", 0.0, 10.0, True),
    "Bp": ("N m s/rad", "viscous damping at the pendulum pivot", 0.0, 10.0, True),
    "Tc": ("N m", "Coulomb friction (and stiction) on the arm, arm side", 0.0, 100.0, True),
}

#: Parameters that may be absent (``None``): the uniform rod's value is derived instead.
OPTIONAL_PARAMS: tuple[str, ...] = ("lp", "Jp")

#: Encoder counts per revolution of a preset that does not state its own (SRV02, ROTPEN).
DEFAULT_ENCODER_COUNTS = 4096


def _discover_presets() -> tuple[str, ...]:
    folder = resources.files("rip_dash") / "data" / "presets"
    return tuple(sorted(p.name[: -len(".json")] for p in folder.iterdir() if p.name.endswith(".json")))


#: Built-in presets: the JSON files of ``rip_dash/data/presets``, sorted by name.
PRESETS: tuple[str, ...] = _discover_presets()


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Primary plant parameters, SI units (see :data:`PARAM_INFO`).

    Construct with keywords; every value is checked to be finite and inside its
    physical range, and a bad one raises :class:`ParamError` naming it.
    Defaults are the ``paper`` preset.

    ``lp`` and ``Jp`` may be ``None`` (the default), meaning the uniform rod of full
    length ``L``: the properties :attr:`l_com` and :attr:`J_com` then give ``L/2`` and
    ``m L^2/12``, and ``b, c, d`` are bit-for-bit the paper's. A given ``lp`` must lie
    in ``(0, L]``. ``Bp`` and ``Tc`` default to 0, the paper's plant.
    """

    Rm: float = 2.6
    Km: float = 0.00767
    Kt: float = 0.00767
    Kg: float = 70.0
    eta: float = 0.616358
    Jeq: float = 0.00353458
    Beq: float = 0.004
    r: float = 0.215
    L: float = 0.335
    m: float = 0.125
    g: float = 9.8
    Vmax: float = 10.0
    lp: float | None = None
    Jp: float | None = None
    Bp: float = 0.0
    Tc: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            raw = getattr(self, f.name)
            if raw is None and f.name in OPTIONAL_PARAMS:
                continue
            value = _as_float(f.name, raw)
            unit, _, lo, hi, lo_incl = PARAM_INFO[f.name]
            ok = (lo <= value if lo_incl else lo < value) and value <= hi
            if not ok:
                bracket = "[" if lo_incl else "("
                raise ParamError(
                    f"parameter {f.name} = {raw!r} is out of range: allowed {bracket}{lo:g}, {hi:g}] {unit}"
                )
            object.__setattr__(self, f.name, value)
        if self.lp is not None and self.lp > self.L:
            raise ParamError(
                f"parameter lp = {self.lp:g} m is out of range: the centre of mass must lie on the "
                f"pendulum, (0, L = {self.L:g}] m"
            )

    # -- derived quantities (paper section II, docs/model.md §2) --------------
    @property
    def l_com(self) -> float:
        """Pivot to pendulum centre of mass: ``lp``, or ``L/2`` when absent [m]."""
        return self.L / 2.0 if self.lp is None else self.lp

    @property
    def J_com(self) -> float:
        """Pendulum inertia about its centre of mass: ``Jp``, or ``m L^2/12`` when absent [kg m^2]."""
        return self.m * self.L**2 / 12.0 if self.Jp is None else self.Jp

    @property
    def a(self) -> float:
        """Arm-axis inertia ``Jeq + m r^2`` [kg m^2]."""
        return self.Jeq + self.m * self.r**2

    @property
    def b(self) -> float:
        """Coupling inertia ``m lp r`` (the rod: ``m L r / 2``) [kg m^2]."""
        if self.lp is None:
            return self.m * self.L * self.r / 2.0
        return self.m * self.lp * self.r

    @property
    def c(self) -> float:
        """Pendulum inertia about its pivot ``Jp + m lp^2`` (the rod: ``m L^2 / 3``) [kg m^2]."""
        if self.lp is None and self.Jp is None:
            return self.m * self.L**2 / 3.0  # the paper's expression, bit for bit
        return self.J_com + self.m * self.l_com**2

    @property
    def d(self) -> float:
        """Gravity torque coefficient ``m g lp`` (the rod: ``m g L / 2``) [N m]."""
        if self.lp is None:
            return self.m * self.g * self.L / 2.0
        return self.m * self.g * self.lp

    @property
    def K1(self) -> float:
        """Voltage-to-torque gain ``eta Kt Kg / Rm`` [N m/V]."""
        return self.eta * self.Kt * self.Kg / self.Rm

    @property
    def K2(self) -> float:
        """Back-emf damping ``eta Kt Km Kg^2 / Rm`` [N m s/rad]."""
        return self.eta * self.Kt * self.Km * self.Kg**2 / self.Rm

    @property
    def p(self) -> float:
        """Total arm damping ``Beq + K2`` [N m s/rad]."""
        return self.Beq + self.K2

    @property
    def e(self) -> float:
        """Determinant of the mass matrix at upright, ``a c - b^2`` [kg^2 m^4]."""
        return self.a * self.c - self.b**2

    # -- convenience ---------------------------------------------------------
    def replace(self, **changes: Any) -> PlantParams:
        """Return a copy with some parameters changed (validated).

        Raises
        ------
        ParamError
            If a key is not a parameter or a value is invalid.
        """
        unknown = sorted(set(changes) - set(PARAM_INFO))
        if unknown:
            raise ParamError(f"unknown parameter {unknown[0]!r}; known: {', '.join(PARAM_INFO)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Every primary parameter as a plain ``{name: value}`` dict.

        An absent ``lp`` or ``Jp`` (the uniform rod) is left out, so every value is a
        number and :meth:`from_dict` restores the same object.
        """
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantParams:
        """Build from a mapping; missing keys keep the ``paper`` defaults."""
        if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
            raise ParamError("parameters must be a mapping of name to number")
        return cls().replace(**data)


def _as_float(name: str, raw: Any) -> float:
    if isinstance(raw, bool):
        raise ParamError(f"parameter {name} must be a number, got {raw!r}")
    try:
        value = float(raw)
    except (TypeError, ValueError):
        raise ParamError(f"parameter {name} must be a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise ParamError(f"parameter {name} must be finite, got {raw!r}")
    return value


def _read_preset_text(name_or_path: str | Path) -> tuple[str, str]:
    name = str(name_or_path)
    if name in PRESETS:
        res = resources.files("rip_dash") / "data" / "presets" / f"{name}.json"
        return name, res.read_text(encoding="utf-8")
    path = Path(name)
    if path.suffix == ".json" or path.exists():
        try:
            return path.stem, path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ParamError(f"cannot read preset file {name!r}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ParamError(f"preset file {name!r} is not a UTF-8 text file") from None
        except ValueError as exc:  # a NUL in the path
            raise ParamError(f"cannot read preset file {name!r}: {exc}") from None
    raise ParamError(f"unknown preset {name!r}; built-in presets: {', '.join(PRESETS)}")


def _preset_data(name_or_path: str | Path) -> tuple[str, Any]:
    label, text = _read_preset_text(name_or_path)
    try:
        return label, json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParamError(f"preset {label!r} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except RecursionError:
        raise ParamError(f"preset {label!r} is nested too deeply to be a preset") from None


def load_preset(name_or_path: str | Path = "paper") -> PlantParams:
    """Load a built-in preset by name or a user preset from a JSON file.

    A preset file is ``{"params": {"Rm": ..., ...}}`` (or the bare mapping);
    keys it omits take the ``paper`` values (``lp`` and ``Jp``: the uniform rod).
    Its other keys (``name``, ``description``, ``source``, ``encoder_counts``) are
    read by :func:`preset_info`.

    Raises
    ------
    ParamError
        Unknown preset, unreadable or malformed file, or an invalid value.
    """
    _, data = _preset_data(name_or_path)
    if isinstance(data, dict) and "params" in data:
        data = data["params"]
    return PlantParams.from_dict(data)


@dataclass(frozen=True, slots=True)
class PresetInfo:
    """What a preset file says besides its parameters.

    Attributes
    ----------
    name : str
        Preset name (a file's stem for a user file).
    description : str
        One sentence on the rig.
    source : tuple of dict
        Where the values come from: each ``{"title", "document", "section", "gives"}``.
    encoder_counts : int
        Encoder counts per revolution of both angles (``"encoder_counts"`` in the file;
        4096, the SRV02's and ROTPEN's, when the file does not say).
    params : PlantParams
        The plant.
    estimator : str
        The estimator its simulations give the FSF/LQR by default (``"estimator"`` in the
        file, a name of :data:`rip_dash.design.estimator_spec.ESTIMATORS`, checked where it
        is used): ``'true'`` (the exact state, the paper's idealisation) when the file does
        not say; the rig presets name ``'kalman'``.
    filter_hz : float
        The cutoff of its filtered derivative [Hz] (``"filter_hz"`` in the file, > 0; 10,
        Quanser's, when the file does not say): the derivative estimator's, and the swing-up's
        with the observer and the Kalman filter. ``qube-servo-2`` says 25: its small pendulum
        swings up with no estimator at 10 or 15 Hz, and with every one from 25 Hz
        (``tests/test_estimator_presets.py``).
    """

    name: str
    description: str
    source: tuple[dict[str, str], ...]
    encoder_counts: int
    params: PlantParams
    estimator: str = "true"
    filter_hz: float = 10.0


def preset_info(name_or_path: str | Path = "paper") -> PresetInfo:
    """The parameters, sources and encoder resolution of a preset.

    Raises
    ------
    ParamError
        As :func:`load_preset`, or a malformed ``encoder_counts`` (a whole number >= 1).
    """
    label, data = _preset_data(name_or_path)
    params = PlantParams.from_dict(data["params"] if isinstance(data, dict) and "params" in data else data)
    meta = data if isinstance(data, dict) and "params" in data else {}
    counts = meta.get("encoder_counts", DEFAULT_ENCODER_COUNTS)
    if isinstance(counts, bool) or not isinstance(counts, int) or not 1 <= counts <= 2**31:
        raise ParamError(f"preset {label!r}: encoder_counts must be a whole number >= 1, got {counts!r}")
    estimator = meta.get("estimator", "true")
    if not isinstance(estimator, str):
        raise ParamError(f"preset {label!r}: estimator must be a name, got {estimator!r}")
    filter_hz = meta.get("filter_hz", 10.0)
    if isinstance(filter_hz, bool) or not isinstance(filter_hz, int | float) or not 0 < filter_hz < math.inf:
        raise ParamError(f"preset {label!r}: filter_hz must be a number of Hz > 0, got {filter_hz!r}")
    source = meta.get("source", ())
    if isinstance(source, dict):
        source = (source,)
    return PresetInfo(
        name=str(meta.get("name", label)),
        description=str(meta.get("description", "")),
        source=tuple(dict(s) for s in source if isinstance(s, dict)),
        encoder_counts=counts,
        params=params,
        estimator=estimator,
        filter_hz=float(filter_hz),
    )


def suggested_range(params: PlantParams, name: str) -> tuple[float, float]:
    """A slider range for parameter ``name`` that follows the plant, ``(lo, hi)`` in its unit.

    The rule (so a preset's sliders neither pin its values to an edge nor span the
    paper's magnitudes on a rig ten times smaller):

    * ``eta``: ``[0, 1]``;
    * ``lp``: ``[L/20, L]``; ``Jp``: ``[0, m L^2/3]`` (zero is a point mass, ``m L^2/3``
      four times the rod's);
    * ``Beq``: ``[0, max(4 Beq, K2)]`` (up to the back-emf damping);
    * ``Bp``: ``[0, max(4 Bp, sqrt(c d) / 5)]``; ``sqrt(c d)`` is the damping scale of the
      pendulum (``Bp = 2 sqrt(c d)`` would be critical damping of the hanging pendulum);
    * ``Tc``: ``[0, max(4 Tc, K1 Vmax / 5)]``, up to a fifth of the stall torque;
    * every other (positive) parameter: ``[v/4, 4 v]`` around its value ``v``;

    each clipped to the parameter's allowed range (:data:`PARAM_INFO`).
    """
    if name not in PARAM_INFO:
        raise ParamError(f"unknown parameter {name!r}; known: {', '.join(PARAM_INFO)}")
    _, _, lo_ok, hi_ok, _ = PARAM_INFO[name]
    if name == "eta":
        lo, hi = 0.0, 1.0
    elif name == "lp":
        lo, hi = params.L / 20.0, params.L
    elif name == "Jp":
        lo, hi = 0.0, params.m * params.L**2 / 3.0
    elif name == "Beq":
        lo, hi = 0.0, max(4.0 * params.Beq, params.K2)
    elif name == "Bp":
        lo, hi = 0.0, max(4.0 * params.Bp, math.sqrt(params.c * params.d) / 5.0)
    elif name == "Tc":
        lo, hi = 0.0, max(4.0 * params.Tc, params.K1 * params.Vmax / 5.0)
    else:
        v = getattr(params, name)
        lo, hi = v / 4.0, 4.0 * v
    return max(lo, lo_ok), min(hi, hi_ok)
