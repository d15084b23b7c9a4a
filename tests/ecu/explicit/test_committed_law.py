"""The committed law artifact: valid, and made from the current configuration."""

from __future__ import annotations

import numpy as np
import pytest

from ecu.config import DEFAULT_PATH as CONTROLLER_PATH
from ecu.config import ControllerConfig
from ecu.explicit import artifact, synth
from hil import settings


@pytest.fixture(scope="module")
def committed() -> artifact.Law:
    try:
        return artifact.load(synth.LAW_PATH)
    except artifact.LawError as exc:
        pytest.fail(f"{exc}")


def test_committed_law_matches_the_configuration(committed):
    ccfg = settings.load(ControllerConfig, CONTROLLER_PATH)
    scfg = settings.load(synth.SynthConfig, synth.DEFAULT_PATH)
    expected = settings.config_hash(ccfg, scfg)
    if committed.config_hash != expected:
        pytest.fail(
            f"{synth.LAW_PATH} was made from configuration {committed.config_hash}, but "
            f"controller.yaml + synth.yaml hash to {expected}: run brakehil synth (and commit law.json)"
        )


def test_committed_law_covers_the_configured_box(committed):
    scfg = settings.load(synth.SynthConfig, synth.DEFAULT_PATH)
    assert committed.box_lo == scfg.box.lo and committed.box_hi == scfg.box.hi
    # its complexity is judged by the firmware's budgets (a brake-ECU-class MCU), not by a region
    # count: tests/firmware/test_fw_committed.py checks the table bytes and the worst case of the
    # generated tables
    assert committed.controller == synth.controller_constants(
        settings.load(ControllerConfig, CONTROLLER_PATH)
    )


def test_committed_law_has_an_output_almost_everywhere(committed):
    """Gaps exist only in boxes accepted at the minimum size with an incomplete explicit solution."""
    rng = np.random.default_rng(11)
    pts = rng.uniform(committed.box_lo, committed.box_hi, size=(2000, 4))
    missing = sum(committed.evaluate(x).u is None for x in pts)
    assert missing <= 10, f"{missing} of 2000 points without a region"
