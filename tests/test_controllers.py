"""The controller registry (rip_dash.controllers): one declaration per controller, every list
of controllers derived from it, in its order."""

from __future__ import annotations

import dataclasses

import pytest

from rip_dash.controllers import (
    COLOURS,
    LABELS,
    NO_CONTROLLER,
    REGISTRY,
    STABILISERS,
    STATE_FEEDBACK,
    ControllerInfo,
    Law,
    Registry,
)


def test_the_registry_keeps_declaration_order_and_its_entries_are_frozen():
    assert list(REGISTRY) == ["fsf", "lqr", "pid"] == list(STABILISERS)
    assert [c.id for c in REGISTRY.values()] == list(REGISTRY)
    assert LABELS == {"fsf": "FSF", "lqr": "LQR", "pid": "PID"}
    assert COLOURS == {"fsf": "#2563eb", "lqr": "#dc2626", "pid": "#16a34a"}
    assert STATE_FEEDBACK == ("fsf", "lqr")
    assert REGISTRY["pid"].law is Law.PID and REGISTRY["pid"].discrete is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        REGISTRY["lqr"].colour = "#000000"  # type: ignore[misc]
    assert all(c.catches for c in REGISTRY.values())


def test_every_list_of_controllers_is_the_registry():
    """The kernel's, the simulator's, the dashboard's, the figures', the sweeps' and the report's."""
    from rip_dash.figures import analysis, data
    from rip_dash.report import html
    from rip_dash.sim import kernel, simulate
    from rip_dash.sweeps import robustness
    from rip_dash.ui.panel import controls

    assert kernel.CONTROLLERS == simulate.CONTROLLERS == (NO_CONTROLLER, *STABILISERS)
    assert controls.CONTROLLERS == LABELS and list(controls.CONTROLLERS) == list(STABILISERS)
    assert data.LABELS is LABELS and data.COLORS is COLOURS and html.LABELS is LABELS
    assert robustness.STABILISERS == STABILISERS
    assert analysis.COLOURS is COLOURS


def test_the_kernel_law_and_the_design_read_come_from_the_registry(designs):
    from rip_dash.sim.simulate import SimSpec, kernel_constants

    for key, info in REGISTRY.items():
        r = kernel_constants(designs.params, SimSpec(controller=key), designs)[0]
        assert r["law"] == info.law
        if info.law is Law.STATE_FEEDBACK:
            assert list(r["K"]) == list(getattr(designs, info.design).K)
            rd = kernel_constants(designs.params, SimSpec(controller=key, discrete=True), designs)[0]
            assert list(rd["K"]) == list(getattr(designs.discrete, info.discrete).K[:4])
        else:
            assert r["pid_Ki"] == getattr(designs, info.design).Ki


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"id": "LQR"}, "lower-case"),
        ({"id": "none"}, "other than 'none'"),
        ({"id": "two words"}, "identifier"),
        ({"colour": "red"}, "rrggbb"),
        ({"colour": "#zzzzzz"}, "invalid literal"),
        ({"law": Law.OFF}, "Law.OFF"),
    ],
)
def test_a_bad_declaration_is_refused(kwargs, match):
    good = {"id": "kf", "label": "KF", "colour": "#123456", "law": Law.STATE_FEEDBACK, "design": "lqr"}
    with pytest.raises(ValueError, match=match):
        ControllerInfo(**(good | kwargs))


def test_a_controller_declared_twice_is_refused():
    c = ControllerInfo("kf", "KF", "#123456", Law.STATE_FEEDBACK, design="lqr")
    with pytest.raises(ValueError, match="declared twice"):
        Registry([c, c])
    assert list(Registry([c])) == ["kf"] and len(Registry([c])) == 1
