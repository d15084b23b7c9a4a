"""Shared fixtures: the default SUV settings and a helper to run held inputs."""

from __future__ import annotations

import pytest

from hil import settings
from plant.interface import Measurement, PlantInput
from plant.params import DEFAULT_PATH, PlantParams
from plant.vehicle import Plant


@pytest.fixture(scope="session")
def params() -> PlantParams:
    return settings.load(PlantParams, DEFAULT_PATH)


@pytest.fixture()
def plant(params: PlantParams) -> Plant:
    return Plant(params)


def _hold(plant: Plant, cmd: PlantInput, duration_s: float, step_s: float = 0.01) -> list[Measurement]:
    n = round(duration_s / step_s)
    return [plant.step(cmd, step_s) for _ in range(n)]


@pytest.fixture(scope="session")
def hold():
    """``hold(plant, cmd, duration_s)``: step with ``cmd`` held; every step's measurement."""
    return _hold
