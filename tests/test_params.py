"""Plant parameters: validation, presets, derived quantities."""

from __future__ import annotations

import json
import math

import pytest

from rip_dash.plant.params import OPTIONAL_PARAMS, PARAM_INFO, PRESETS, ParamError, PlantParams, load_preset


def test_paper_preset_is_the_default_and_keeps_the_printed_values(paper):
    assert paper == PlantParams()
    # printed in the paper's section II
    assert (paper.Rm, paper.Km, paper.Kt, paper.Kg) == (2.6, 0.00767, 0.00767, 70.0)
    assert (paper.Beq, paper.r, paper.m, paper.g, paper.Vmax) == (0.004, 0.215, 0.125, 9.8, 10.0)
    # fitted (docs/model.md §5): the paper's L = 16.75 cm is the centre-of-mass distance
    assert paper.L == pytest.approx(2 * 0.1675)
    assert (paper.Jeq, paper.eta) == (0.00353458, 0.616358)


def test_every_preset_loads_and_differs(paper, paper_pid):
    assert set(PRESETS) == {"paper", "paper-pid", "qube-servo-2", "rotpen-srv02"}
    assert paper_pid.r == 0.19994 and paper_pid.L == 0.35029 and paper_pid.Jeq == 0.00194713


def test_derived_quantities_follow_the_paper():
    p = PlantParams()
    assert p.a == pytest.approx(p.Jeq + p.m * p.r**2, rel=1e-15)
    assert p.b == pytest.approx(p.m * p.L * p.r / 2)
    assert p.c == pytest.approx(p.m * p.L**2 / 3)
    assert p.d == pytest.approx(p.m * p.g * p.L / 2)
    assert p.K1 == pytest.approx(p.eta * p.Kt * p.Kg / p.Rm)
    assert p.K2 == pytest.approx(p.eta * p.Kt * p.Km * p.Kg**2 / p.Rm)
    assert p.e == pytest.approx(p.a * p.c - p.b**2)


def test_params_are_immutable():
    p = PlantParams()
    with pytest.raises(AttributeError):
        p.m = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("m", -0.1),
        ("m", 0.0),
        ("L", math.nan),
        ("Rm", math.inf),
        ("eta", 1.5),
        ("Vmax", 0),
        ("g", "abc"),
        ("r", True),
    ],
)
def test_bad_values_name_the_parameter_and_range(key, value):
    with pytest.raises(ParamError, match=key):
        PlantParams().replace(**{key: value})


def test_zero_friction_and_efficiency_are_allowed():
    p = PlantParams(Beq=0.0, eta=0.0)
    assert p.K1 == 0.0 and p.p == 0.0


def test_unknown_key_and_preset_are_rejected(tmp_path):
    with pytest.raises(ParamError, match="unknown parameter 'mass'"):
        PlantParams().replace(mass=1.0)
    with pytest.raises(ParamError, match="unknown preset"):
        load_preset("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ParamError, match="not valid JSON"):
        load_preset(bad)


def test_user_preset_file_overrides_some_keys(tmp_path):
    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"params": {"m": 0.2, "Vmax": 5}}))
    p = load_preset(f)
    assert p.m == 0.2 and p.Vmax == 5.0 and p.Rm == PlantParams().Rm
    assert PlantParams.from_dict(p.to_dict()) == p
    assert set(p.to_dict()) == set(PARAM_INFO) - set(OPTIONAL_PARAMS)  # absent lp, Jp: the rod


def test_bad_preset_files_and_mappings_are_param_errors(tmp_path):
    """Each raises ParamError (a RipDashError), never a bare ValueError, TypeError or OSError."""
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    folder = tmp_path / "folder.json"
    folder.mkdir()
    for source, match in (
        (binary, "not a UTF-8 text file"),
        (deep, "nested too deeply"),
        (folder, "cannot read preset file"),
        ("a\0b.json", "cannot read preset file"),
    ):
        with pytest.raises(ParamError, match=match):
            load_preset(source)
    for data in ({1: 2.0}, {"Rm": 2.0, 3: 1.0}, [("Rm", 2.0)], None):
        with pytest.raises(ParamError, match="mapping of name to number"):
            PlantParams.from_dict(data)
