"""Shared fixtures: the paper's plants and their designs (computed once per session)."""

from __future__ import annotations

import pytest

from rip_dash.design import Designs, design_all
from rip_dash.params import PlantParams, load_preset


@pytest.fixture(scope="session")
def paper() -> PlantParams:
    return load_preset("paper")


@pytest.fixture(scope="session")
def paper_pid() -> PlantParams:
    return load_preset("paper-pid")


@pytest.fixture(scope="session")
def designs(paper: PlantParams) -> Designs:
    return design_all(paper)


@pytest.fixture(scope="session")
def designs_pid(paper_pid: PlantParams) -> Designs:
    return design_all(paper_pid)
