"""The parts :func:`rip_dash.design.design_all` is made of, each cached on exactly its inputs.

The dashboard designs on every slider event, and one slider moves one part: ``q22``
changes the LQR and the discrete LQR and nothing else, yet the PID cascade alone is more
than half of ``design_all``'s time (``benchmarks/bench_design_cache.py`` times such events
with and without the cache). So each part of :data:`PARTS` names the :class:`DesignSpec`
fields it reads, and :func:`design_part` keys it on the plant and those fields only. The
part is computed on the *projected* spec, ``DesignSpec()`` with only those fields copied
in (:func:`project`), so the key is by construction its complete input: a part that read
a field missing from its list would see the default, not the caller's value. The tests
(``tests/test_design_cache.py``) check for every field that a change outside a part's
list leaves that part's fresh result unchanged, and that a change inside it does not.

The entries live in one :class:`~rip_dash.design.cache.LRUCache` of :data:`CACHE_SIZE`
entries shared by every caller and thread; their arrays are read-only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from rip_dash.design.cache import LRUCache
from rip_dash.design.discrete import c2d_delay, dfsf, discrete_lqr
from rip_dash.design.pid import pid_cascade
from rip_dash.design.results import DiscreteDesigns, PIDDesign, StateFeedback, SwingUpDesign
from rip_dash.design.spec import DesignError, DesignSpec
from rip_dash.design.statefbk import fsf, lqr
from rip_dash.design.swingup import swingup_pd
from rip_dash.errors import RipDashError
from rip_dash.plant.linearization import linearize
from rip_dash.plant.params import PlantParams

__all__ = ["CACHE", "CACHE_SIZE", "PARTS", "Part", "design_part", "linearization", "project"]

#: Entries kept. A PID entry, the largest, holds about 23 kB of arrays (the root locus and
#: the Bode data) and every other part under 1 kB, so the cache stays under ~7 MB however
#: many sessions design. A design is eight entries (seven parts and the linearisation),
#: so 256 keep 32 sessions' current designs even if no two share a part; and as each event
#: touches all of its design's entries, one session's unchanged parts outlive the entries
#: 30 sessions moving ``q22`` twice a second add (two per event) between its own events.
CACHE_SIZE = 256
#: The one cache every caller shares.
CACHE = LRUCache(CACHE_SIZE)

#: ``get(name)``: another part's result for the same spec (a part's inputs include those
#: of the parts it builds on).
Getter = Callable[[str], Any]


@dataclasses.dataclass(frozen=True, slots=True)
class Part:
    """One part of :func:`~rip_dash.design.design_all`.

    Attributes
    ----------
    label : str
        Names the design in a :class:`DesignError` ("... failed numerically").
    fields : tuple of str
        The :class:`DesignSpec` fields the part reads, with those of the parts it uses.
    design : callable
        ``design(params, A, B, spec, get)``: the part, from the plant, its linearisation
        ``(A, B)``, a spec and ``get`` for the parts it builds on.
    """

    label: str
    fields: tuple[str, ...]
    design: Callable[[PlantParams, np.ndarray, np.ndarray, DesignSpec, Getter], Any]


def _fsf(params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter) -> StateFeedback:
    return fsf(A, B, spec)


def _lqr(params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter) -> StateFeedback:
    return lqr(A, B, np.diag(spec.q), spec.R)


def _swingup(
    params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter
) -> SwingUpDesign:
    return swingup_pd(params, spec)


def _pid(params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter) -> PIDDesign:
    return pid_cascade(A, B, spec)


def _discrete_model(
    params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter
) -> tuple[np.ndarray, np.ndarray]:
    return c2d_delay(A, B, spec.ts_fb, spec.delay_samples)


def _discrete_fsf(
    params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter
) -> StateFeedback:
    Ad, Bd = get("discrete_model")
    cont = get("fsf")
    poles_s = cont.requested if cont.requested is not None else cont.poles
    return dfsf(Ad, Bd, poles_s, spec.ts_fb)


def _discrete_lqr(
    params: PlantParams, A: np.ndarray, B: np.ndarray, spec: DesignSpec, get: Getter
) -> StateFeedback:
    Ad, Bd = get("discrete_model")
    return discrete_lqr(Ad, Bd, spec)


_SWINGUP_FIELDS = (
    "zeta",
    "tp",
    "energy_gain",
    "energy_target",
    "accel_max",
    "centring",
    "centring_damping",
    "catch_enter_deg",
    "catch_exit_deg",
)
_DISCRETE = "discrete FSF/LQR design"  # one label for the three, as before the split

#: The parts, in the order :func:`~rip_dash.design.design_all` computes them (which fixes
#: which failure is reported when several parts fail).
PARTS: dict[str, Part] = {
    "fsf": Part("FSF design", ("omega0", "poles"), _fsf),
    "lqr": Part("LQR design", ("q", "R"), _lqr),
    "swingup": Part("swing-up PD design", _SWINGUP_FIELDS, _swingup),
    "pid": Part("PID design", ("ts", "pid_inner", "pid_outer"), _pid),
    "discrete_model": Part(_DISCRETE, ("ts_fb", "delay_samples"), _discrete_model),
    "discrete_fsf": Part(_DISCRETE, ("ts_fb", "delay_samples", "omega0", "poles"), _discrete_fsf),
    "discrete_lqr": Part(_DISCRETE, ("ts_fb", "delay_samples", "q", "R"), _discrete_lqr),
}

_DEFAULT_SPEC = DesignSpec()


def project(spec: DesignSpec, fields: tuple[str, ...]) -> DesignSpec:
    """``DesignSpec()`` with only ``fields`` taken from ``spec`` (validated as any spec).

    No validation rule spans two parts' fields (the catch angles' ``enter <= exit`` lies
    within the swing-up's), so a projection of a valid spec is valid.
    """
    return dataclasses.replace(_DEFAULT_SPEC, **{f: getattr(spec, f) for f in fields})


def _key(name: str, params_key: str, spec: DesignSpec, fields: tuple[str, ...]) -> tuple[str, str, str]:
    # repr, not the values themselves: 0.0 == -0.0 would share one entry, and a signed
    # zero can flip a sign choice inside LAPACK; a float's repr round-trips exactly.
    return name, params_key, repr(tuple(getattr(spec, f) for f in fields))


def linearization(params: PlantParams, *, cache: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of :func:`rip_dash.plant.model.linearize`, checked finite.

    Cached on the plant (the arrays read-only) unless ``cache=False``.
    """

    def compute() -> tuple[np.ndarray, np.ndarray]:
        A, B = numerically("the linearisation", linearize, params)  # e = a c - b^2 may underflow to 0
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise DesignError("the plant's linearisation is not finite (a parameter is too extreme)")
        return A, B

    return CACHE.get(("linearization", repr(params)), compute) if cache else compute()


def design_part(
    name: str, params: PlantParams, spec: DesignSpec, *, cache: bool = True, _params_key: str | None = None
) -> Any:
    """One part of :data:`PARTS` for a plant and a spec.

    Parameters
    ----------
    name : str
        A key of :data:`PARTS`.
    params : PlantParams
    spec : DesignSpec
    cache : bool
        True: the shared cache's entry for ``(params, the part's fields of spec)``,
        computed on the projected spec (:func:`project`) if missing; its arrays are
        read-only. False: computed afresh on ``spec`` itself, as is (the parts it builds
        on too), nothing stored.

    Raises
    ------
    DesignError
        As :func:`~rip_dash.design.design_all`.
    """
    part = PARTS[name]
    if not cache:
        A, B = linearization(params, cache=False)

        def fresh(dep: str) -> Any:
            return design_part(dep, params, spec, cache=False)

        return numerically(part.label, part.design, params, A, B, spec, fresh)
    params_key = repr(params) if _params_key is None else _params_key

    def compute() -> Any:
        projected = project(spec, part.fields)
        A, B = linearization(params)

        def cached(dep: str) -> Any:
            return design_part(dep, params, projected, _params_key=params_key)

        return numerically(part.label, part.design, params, A, B, projected, cached)

    return CACHE.get(_key(name, params_key, spec, part.fields), compute)


def numerically(what: str, design: Any, *args: Any) -> Any:
    """``design(*args)``, with a numerical failure (or a non-finite gain) as a one-line DesignError."""
    try:
        with np.errstate(all="ignore"):
            out = design(*args)
    except RipDashError:
        raise
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:  # numpy, scipy, python-control
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DesignError(f"{what} failed numerically for these inputs ({reason})") from None
    gains = [getattr(out, name) for name in ("K", "Kp", "Kd", "Ki", "Ko") if hasattr(out, name)]
    if isinstance(out, DiscreteDesigns):
        gains = [out.fsf.K, out.lqr.K]
    if isinstance(out, PIDDesign):
        gains.append(out.closed_loop_poles)
    if not all(np.all(np.isfinite(g)) for g in gains):
        raise DesignError(f"{what} failed numerically for these inputs (a gain or pole is not finite)")
    return out
