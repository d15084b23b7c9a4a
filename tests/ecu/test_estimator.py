"""The on-board sideslip estimator in closed loop, with the production sensor set's errors on:
max |beta_est - beta| over sine-with-dwell runs at the top of the R13-H range (where the car is at
its limit), on dry road and at mu 0.5."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ecu import node as ecu_node
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import controllers, settings
from hil.closedloop import InProcessLoop
from hil.r13h import swd_profile
from hil.testconfig import DEFAULT_PATH as TEST_CONFIG
from hil.testconfig import TestSettings
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import PlantNodeConfig
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams

A_DEG = 24.6
TEST = settings.load(TestSettings, TEST_CONFIG)


def estimator_error_deg(
    mu: float, amplitude_A: float, direction: str, controller: str = "implicit"
) -> tuple[float, float]:
    """Max |beta_est - beta| (deg) of one SWD run above 5 m/s, and the run's max |beta| (deg)."""
    try:
        ctrl = controllers.make_controller(controller)
    except controllers.ControllerUnavailable as exc:
        pytest.skip(str(exc))
    params = settings.load(PlantParams, PLANT_CONFIG)
    params = dataclasses.replace(
        params, environment=dataclasses.replace(params.environment, road_friction_scale=mu)
    )
    ecu = dataclasses.replace(settings.load(NodeConfig, ECU_CONFIG), sideslip_source="estimator")
    plant = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG)
    assert plant.sensors.enabled  # the production sensor set's errors
    loop = InProcessLoop(params, ctrl, TEST.closed_loop, plant_node_config=plant, ecu_node_config=ecu)
    profile = swd_profile(TEST.swd, TEST.criteria, amplitude_A * A_DEG, direction)
    ts = loop.run(profile, v0_mps=TEST.swd.speed_kph / 3.6)
    e = ecu_node.trace_arrays(loop.ecu.records)
    truth = np.interp(e["t_s"], ts.t_s, ts.beta_rad)
    speed = np.interp(e["t_s"], ts.t_s, np.hypot(ts.vx_mps, ts.vy_mps))
    err = np.degrees(np.abs(e["beta_est_rad"] - truth))[speed > 5.0]
    assert loop.runs[-1].ecu["degraded_ticks"] == 0
    return float(np.max(err)), float(np.degrees(np.max(np.abs(ts.beta_rad))))


@pytest.mark.parametrize(("mu", "limit_deg"), [(1.0, 1.0), (0.5, 2.0)])
def test_estimator_error_at_6_5A_explicit(mu: float, limit_deg: float) -> None:
    for direction in ("left", "right"):
        err, beta = estimator_error_deg(mu, 6.5, direction, "explicit")
        assert beta > 3.0  # a run at the limit, not a lane change
        assert err <= limit_deg, (mu, direction, err)


@pytest.mark.slow
@pytest.mark.parametrize(("mu", "limit_deg"), [(1.0, 1.0), (0.5, 2.0)])
def test_estimator_error_over_the_series_explicit(mu: float, limit_deg: float) -> None:
    for a in (1.5, 2.5, 3.5, 4.5, 5.5):
        for direction in ("left", "right"):
            err, _ = estimator_error_deg(mu, a, direction, "explicit")
            assert math.isfinite(err) and err <= limit_deg, (mu, a, direction, err)


def test_speed_leaves_out_a_spinning_wheel_and_the_braked_ones():
    from ecu.estimator import Estimator

    cfg = settings.load(NodeConfig, ECU_CONFIG).estimator
    est = Estimator(cfg, 0.02)
    w = 20.0 / cfg.wheel_radius_m  # 20 m/s, straight
    assert est.speed((w, w, w, w), 0.0)[0] == pytest.approx(20.0)
    # a driven inner wheel spinning up at 3x (an open differential): the others' speed
    assert est.speed((w, w, w, 3.0 * w), 0.0)[0] == pytest.approx(20.0)
    # two wheels locked by the brake: the two free ones
    assert est.speed((0.0, w, 0.0, w), 0.0)[0] == pytest.approx(20.0)
    # a spinning wheel beside a locked one
    assert est.speed((0.0, w, w, 3.0 * w), 0.0)[0] == pytest.approx(20.0)
    # wheels within the tolerance of each other are all real: the mean of the two fastest
    assert est.speed((w, w, w, 1.3 * w), 0.0)[0] == pytest.approx(23.0)
