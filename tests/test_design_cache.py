"""The per-part design cache of design_all: equal to fresh designs, keyed on exactly each part's inputs.

Equality here is exact (element for element, ``np.array_equal``, NaN equal to NaN): a cached
part is the same computation on the same numbers as a fresh one, so no tolerance applies.
"""

from __future__ import annotations

import dataclasses
import math
import random
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from rip_dash.design import DesignError, Designs, DesignSpec, design_all
from rip_dash.design.cache import LRUCache
from rip_dash.design.parts import CACHE, PARTS, design_part, project
from rip_dash.plant.params import PlantParams, load_preset

FIELDS = tuple(f.name for f in dataclasses.fields(DesignSpec))


def random_value(name: str, rng: random.Random, spec: DesignSpec) -> Any:
    """A valid value of one DesignSpec field, different from ``spec``'s (given the others)."""
    while True:
        value = _draw(name, rng, spec)
        if value != getattr(spec, name):
            return value


def _poles(rng: random.Random) -> tuple[complex, ...] | None:
    if rng.random() < 0.2:
        return None
    u = rng.uniform
    re, im = u(-12.0, -3.0), u(0.5, 6.0)
    return (complex(u(-20.0, -8.0)), complex(u(-8.0, -2.0)), complex(re, im), complex(re, -im))


#: A random value of each DesignSpec field, from the generator and the spec drawn so far.
_DRAWS: dict[str, Callable[[random.Random, DesignSpec], Any]] = {
    "omega0": lambda r, s: r.uniform(3.0, 30.0),
    "poles": lambda r, s: _poles(r),
    "q": lambda r, s: (
        r.uniform(0.5, 20.0),
        r.uniform(0.1, 10.0),
        r.uniform(0.0, 5.0),
        r.choice([0.0, r.uniform(0.0, 2.0)]),
    ),
    "R": lambda r, s: r.uniform(0.2, 5.0),
    "pid_inner": lambda r, s: (r.uniform(50.0, 110.0), r.uniform(0.7, 0.9), r.uniform(0.8, 0.95)),
    "pid_outer": lambda r, s: (r.uniform(-25.0, -5.0), r.uniform(0.85, 0.98)),
    "ts": lambda r, s: r.uniform(0.004, 0.02),
    "zeta": lambda r, s: r.uniform(0.4, 0.95),
    "tp": lambda r, s: r.uniform(0.05, 0.3),
    **dict.fromkeys(
        ("energy_gain", "accel_max", "centring", "centring_damping"), lambda r, s: r.uniform(1.0, 120.0)
    ),
    "energy_target": lambda r, s: r.uniform(0.0, 0.5),
    "catch_enter_deg": lambda r, s: r.uniform(1.0, s.catch_exit_deg),
    "catch_exit_deg": lambda r, s: r.uniform(s.catch_enter_deg, 60.0),
    "ts_fb": lambda r, s: r.uniform(2e-4, 5e-3),
    "delay_samples": lambda r, s: r.randint(0, 4),
}


def _draw(name: str, rng: random.Random, spec: DesignSpec) -> Any:
    assert name in _DRAWS, f"no generator for DesignSpec field {name!r}: add one"
    return _DRAWS[name](rng, spec)


def random_spec(rng: random.Random, base: DesignSpec, names: tuple[str, ...]) -> DesignSpec:
    spec = base
    for name in names:
        spec = spec.replace(**{name: random_value(name, rng, spec)})
    return spec


def assert_same(a: Any, b: Any, path: str = "designs") -> None:
    """Exact equality of two design results, recursively (arrays by value, dtype and shape)."""
    assert type(a) is type(b), path
    if isinstance(a, np.ndarray):
        assert a.shape == b.shape and a.dtype == b.dtype, path
        assert np.array_equal(a, b, equal_nan=True), path
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    else:
        assert a == b, path


def parts_of(d: Designs) -> dict[str, Any]:
    """Each cached part as design_all hands it out."""
    assert d.discrete is not None
    return {
        "fsf": d.fsf,
        "lqr": d.lqr,
        "swingup": d.swingup,
        "pid": d.pid,
        "discrete_model": d.discrete.Ad,
        "discrete_fsf": d.discrete.fsf,
        "discrete_lqr": d.discrete.lqr,
    }


def check_against_fresh(params: PlantParams, spec: DesignSpec) -> None:
    try:
        fresh = design_all(params, spec, cache=False)
    except DesignError as exc:
        with pytest.raises(DesignError) as got:
            design_all(params, spec)
        assert str(got.value) == str(exc)
        return
    assert_same(design_all(params, spec), fresh)


PLANTS = {"paper": load_preset("paper"), "paper-pid": load_preset("paper-pid")}


@pytest.mark.parametrize("name", FIELDS)
def test_one_field_changed_equals_fresh(name: str) -> None:
    rng = random.Random(f"one {name}")
    for plant in PLANTS.values():
        check_against_fresh(plant, DesignSpec())  # fill the cache with the base design
        for _ in range(4):
            check_against_fresh(plant, random_spec(rng, DesignSpec(), (name,)))


def test_several_fields_changed_equals_fresh() -> None:
    rng = random.Random(20261214)
    for i in range(30):
        plant = list(PLANTS.values())[i % 2]
        names = tuple(rng.sample(FIELDS, rng.randint(2, len(FIELDS))))
        check_against_fresh(plant, random_spec(rng, DesignSpec(), names))


def test_a_changed_plant_is_a_new_design() -> None:
    spec = DesignSpec()
    d1 = design_all(PlantParams(), spec)
    d2 = design_all(PlantParams(Rm=2.7), spec)
    assert_same(d2, design_all(PlantParams(Rm=2.7), spec, cache=False))
    assert d2.pid is not d1.pid and not np.array_equal(d2.lqr.K, d1.lqr.K)


def test_moving_q22_recomputes_only_the_lqrs() -> None:
    plant = PLANTS["paper"]
    d1 = design_all(plant, DesignSpec())
    d2 = design_all(plant, DesignSpec(q=(6.0, 1.7, 1.0, 0.0)))
    p1, p2 = parts_of(d1), parts_of(d2)
    for name in PARTS:
        if name in ("lqr", "discrete_lqr"):
            assert p2[name] is not p1[name], name
        else:
            assert p2[name] is p1[name], name
    assert d2.A is d1.A and d2.B is d1.B
    assert not np.array_equal(d2.lqr.K, d1.lqr.K) and not np.array_equal(d2.discrete.lqr.K, d1.discrete.lqr.K)
    assert_same(d2, design_all(plant, d2.spec, cache=False))


@pytest.mark.parametrize("name", FIELDS)
def test_each_field_moves_exactly_the_parts_that_read_it(name: str) -> None:
    """Changing a field makes a new entry of every part listing it and of no other part."""
    rng = random.Random(f"moves {name}")
    plant = PLANTS["paper"]
    base = DesignSpec(poles=None) if name == "omega0" else DesignSpec()
    d1 = design_all(plant, base)
    d2 = design_all(plant, base.replace(**{name: random_value(name, rng, base)}))
    p1, p2 = parts_of(d1), parts_of(d2)
    readers = {part for part, p in PARTS.items() if name in p.fields}
    assert readers, f"no part reads DesignSpec.{name}"
    assert {part for part in PARTS if p2[part] is not p1[part]} == readers


def test_every_field_is_read_by_some_part() -> None:
    assert set().union(*(p.fields for p in PARTS.values())) == set(FIELDS)


def test_a_part_lists_the_fields_of_the_parts_it_builds_on() -> None:
    assert set(PARTS["discrete_fsf"].fields) >= set(PARTS["fsf"].fields) | set(PARTS["discrete_model"].fields)
    assert set(PARTS["discrete_lqr"].fields) >= set(PARTS["discrete_model"].fields)


@pytest.mark.parametrize("part", list(PARTS))
def test_a_part_reads_no_field_outside_its_list(part: str) -> None:
    """Completeness of the projection: a fresh part, on the whole spec, ignores every other field."""
    rng = random.Random(f"complete {part}")
    plant = PLANTS["paper-pid"]
    others = [f for f in FIELDS if f not in PARTS[part].fields]
    for _ in range(3):
        base = random_spec(rng, DesignSpec(), FIELDS)
        ref = design_part(part, plant, base, cache=False)
        for name in others:
            moved = base.replace(**{name: random_value(name, rng, base)})
            assert_same(design_part(part, plant, moved, cache=False), ref, f"{part} with {name} moved")
        # and all of them at once
        moved = random_spec(rng, base, tuple(others))
        assert_same(design_part(part, plant, moved, cache=False), ref, f"{part} with every other field moved")


@pytest.mark.parametrize("part", list(PARTS))
def test_a_part_reads_every_field_in_its_list(part: str) -> None:
    """No field is listed for nothing: moving each listed field changes the fresh part."""
    rng = random.Random(f"needed {part}")
    plant = PLANTS["paper-pid"]
    for name in PARTS[part].fields:
        base = DesignSpec(poles=None) if name == "omega0" else DesignSpec()  # poles override omega0
        ref = design_part(part, plant, base, cache=False)
        moved = base.replace(**{name: random_value(name, rng, base)})
        with pytest.raises(AssertionError):
            assert_same(design_part(part, plant, moved, cache=False), ref)


def test_a_projection_is_valid_and_keeps_only_its_fields() -> None:
    rng = random.Random(7)
    for _ in range(20):
        spec = random_spec(rng, DesignSpec(), FIELDS)
        for part in PARTS.values():
            got = project(spec, part.fields)
            for name in FIELDS:
                want = getattr(spec, name) if name in part.fields else getattr(DesignSpec(), name)
                assert getattr(got, name) == want


def test_cached_arrays_are_read_only_and_fresh_ones_writable() -> None:
    d = design_all(PLANTS["paper"], DesignSpec(R=0.77))
    for name, value in parts_of(d).items():
        arrays = [value] if isinstance(value, np.ndarray) else []
        if dataclasses.is_dataclass(value):
            arrays = [getattr(value, f.name) for f in dataclasses.fields(value)]
            arrays = [a for a in arrays if isinstance(a, np.ndarray)]
        assert arrays, name
        for a in arrays:
            assert not a.flags.writeable, name
            with pytest.raises(ValueError):
                a[...] = 0.0
    assert not d.A.flags.writeable and not d.pid.G_alpha[0].flags.writeable
    assert design_all(PLANTS["paper"], DesignSpec(R=0.77), cache=False).lqr.K.flags.writeable


def test_signed_zero_is_its_own_key() -> None:
    d_pos = design_all(PLANTS["paper"], DesignSpec(q=(6.0, 1.0, 1.0, 0.0)))
    d_neg = design_all(PLANTS["paper"], DesignSpec(q=(6.0, 1.0, 1.0, -0.0)))
    assert d_neg.lqr is not d_pos.lqr
    assert math.copysign(1.0, d_neg.spec.q[3]) == -1.0


def test_a_failing_part_raises_each_time_and_stores_nothing() -> None:
    plant = PlantParams(eta=0.0)  # no motor authority: the FSF is impossible
    with pytest.raises(DesignError) as fresh:
        design_all(plant, DesignSpec(), cache=False)
    for _ in range(2):
        with pytest.raises(DesignError) as got:
            design_all(plant, DesignSpec())
        assert str(got.value) == str(fresh.value)


def test_threads_share_the_cache_and_agree_with_fresh_designs() -> None:
    rng = random.Random(99)
    plant = PLANTS["paper"]
    # few enough specs that threads hit and race on the same keys
    pool = [random_spec(rng, DesignSpec(), tuple(rng.sample(FIELDS, 3))) for _ in range(12)]
    fresh = [design_all(plant, s, cache=False) for s in pool]
    CACHE.clear()
    errors: list[BaseException] = []
    start = threading.Barrier(4)

    def worker(seed: int) -> None:
        r = random.Random(seed)
        start.wait()
        try:
            for _ in range(50):
                i = r.randrange(len(pool))
                assert_same(design_all(plant, pool[i]), fresh[i])
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[0]
    info = CACHE.info()
    assert info.hits > 0 and info.currsize <= info.maxsize


def test_lru_is_bounded_and_drops_the_least_recently_used() -> None:
    cache = LRUCache(3)
    calls: list[str] = []

    def make(k: str) -> Any:
        return lambda: calls.append(k) or np.arange(3.0)

    for k in "abc":
        cache.get(k, make(k))
    cache.get("a", make("a"))  # a is now the most recent
    cache.get("d", make("d"))  # drops b
    assert cache.info().currsize == 3
    cache.get("a", make("a"))
    cache.get("b", make("b"))
    assert calls == ["a", "b", "c", "d", "b"]
    assert not cache.get("a", make("a")).flags.writeable
    with pytest.raises(ValueError):
        LRUCache(0)
