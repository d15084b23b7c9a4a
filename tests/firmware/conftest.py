"""Fixtures that build the firmware for a given law in a temporary directory (make GEN_DIR= BUILD_DIR=)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fwlaws import build, controller_block, random_law

from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.explicit import artifact
from hil.settings import load


@pytest.fixture(scope="session")
def controller_cfg() -> ControllerConfig:
    return load(ControllerConfig, DEFAULT_PATH)


@pytest.fixture(scope="session")
def rand_law(controller_cfg: ControllerConfig) -> artifact.Law:
    """A random law (16 partitions) with the controller constants of ecu/controller.yaml."""
    return random_law(seed=7, controller=controller_block(controller_cfg), infeasible=True)


@pytest.fixture(scope="session")
def rand_law_lib(rand_law: artifact.Law, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(rand_law, tmp_path_factory.mktemp("randlaw")) / "libenmpc.so"


@pytest.fixture(scope="session")
def gap_law() -> artifact.Law:
    return random_law(seed=3, depth=3, gap=True)


@pytest.fixture(scope="session")
def gap_law_lib(gap_law: artifact.Law, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(gap_law, tmp_path_factory.mktemp("gaplaw")) / "libenmpc.so"
