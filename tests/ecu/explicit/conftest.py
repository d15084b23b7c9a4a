"""Shared fixtures: configurations and a reduced-box synthesis (computed once per session)."""

from __future__ import annotations

import dataclasses

import pytest

from ecu.config import DEFAULT_PATH as CONTROLLER_PATH
from ecu.config import ControllerConfig
from ecu.explicit import synth
from hil import settings


@pytest.fixture(scope="session")
def ccfg() -> ControllerConfig:
    return settings.load(ControllerConfig, CONTROLLER_PATH)


@pytest.fixture(scope="session")
def small_scfg() -> synth.SynthConfig:
    """A reduced box and loose tolerances: a few dozen boxes, seconds of CPU."""
    scfg = settings.load(synth.SynthConfig, synth.DEFAULT_PATH)
    box = synth.BoxConfig(
        e_max_radps=0.2, alpha_r_max_rad=0.03, v_min_mps=19.5, v_max_mps=20.5, delta_max_rad=0.03
    )
    tol = synth.ToleranceConfig(eps=0.05, rho=0.03, gamma=0.05)
    return dataclasses.replace(
        scfg, box=box, tolerances=tol, min_width=(0.02, 0.01, 1.0, 0.03), random_points=2, max_depth=10
    )


@pytest.fixture(scope="session")
def small_law(ccfg, small_scfg):
    law, rep = synth.synthesize(ccfg, small_scfg, "test-hash")
    assert law is not None
    return law, rep
