"""Sensor faults where they arise, in the plant's sensor model, and the ECU's reaction end to end.

:class:`plant.sensors.SensorFault` alters what one sensor reports from its onset; the frames
then carry the faulty value with intact E2E and SecOC. The campaign's sensor classes
(:data:`hil.faults.campaign.SENSOR_CASES`) run in-process (plant node, gateway, ECU node
with its plausibility monitors) and must be detected while the fault is present, with
nothing unsafe requested and the degraded ramp kept.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.faults.campaign import SENSOR_CASES, run_campaign
from hil.faults.injector import Fault
from plant.interface import Measurement
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import PlantNodeConfig
from plant.sensors import DEG, SensorFault, SensorSet

SUP = settings.load(NodeConfig, ECU_CONFIG).supervision
PLANT_NODE = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG)


def _truth(t: float) -> Measurement:
    """A car at 22 m/s in a slow weave (every sensed signal moves)."""
    w = 22.0 / 0.36
    return Measurement(
        t_s=t,
        x_m=22.0 * t,
        y_m=0.0,
        psi_rad=0.0,
        vx_mps=22.0,
        vy_mps=0.0,
        yaw_rate_radps=0.2 * math.sin(t),
        ax_mps2=-0.5,
        ay_mps2=4.0 * math.sin(t),
        beta_rad=0.0,
        swa_rad=0.6 * math.sin(t),
        swa_rate_radps=0.6 * math.cos(t),
        delta_rad=0.04 * math.sin(t),
        alpha_r_rad=0.0,
        wheel_speed_radps=(w, w * 1.01, w, w * 1.01),
        p_act_bar=(0.0, 0.0, 0.0, 0.0),
        alpha_rad=(0.0, 0.0, 0.0, 0.0),
        kappa=(0.0, 0.0, 0.0, 0.0),
        fz_n=(4000.0, 4000.0, 4000.0, 4000.0),
    )


def _sensed(fault: SensorFault | None, n: int = 300) -> list[Measurement]:
    """What the sensors report every 10 ms for 3 s with ``fault`` injected."""
    s = SensorSet(PLANT_NODE.sensors, PLANT_NODE.sensor_period_s)
    s.inject(fault)
    s.reset(3)
    return [s.measure(_truth(j * 0.01)) for j in range(n)]


HEALTHY = _sensed(None)
FAULTS = {
    "stuck": SensorFault("stuck", "yaw_rate", 1.0, 0.5),
    "offset": SensorFault("offset", "yaw_rate", 1.0, 0.5, 5.0),
    "drift": SensorFault("drift", "yaw_rate", 1.0, 0.5, 1.0),
    "gain": SensorFault("gain", "yaw_rate", 1.0, 0.5, 1.5),
    "noise": SensorFault("noise", "yaw_rate", 1.0, 0.5, 5.0, seed=7),
    "swa_offset": SensorFault("offset", "swa", 1.0, 0.5, 15.0),
    "dropout": SensorFault("dropout", "wheel_speed", 1.0, 0.5, wheel="RL"),
}
FIELD = {"swa_offset": "swa_rad", "dropout": "wheel_speed_radps"}


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_a_sensor_fault_alters_one_signal_in_its_window_only(name):
    faulty = _sensed(FAULTS[name])
    field = FIELD.get(name, "yaw_rate_radps")
    for j, (a, b) in enumerate(zip(HEALTHY, faulty, strict=True)):
        inside = 100 <= j < 150  # 1.0 s .. 1.5 s
        for f in dataclasses.fields(Measurement):
            same = getattr(a, f.name) == getattr(b, f.name)
            if f.name != field or not inside:
                assert same, (name, j, f.name)  # the healthy errors of the run are untouched
    y_h = np.array([m.yaw_rate_radps for m in HEALTHY[100:150]]) / DEG
    y_f = np.array([m.yaw_rate_radps for m in faulty[100:150]]) / DEG
    if name == "stuck":
        assert np.all(y_f == y_h[0]) and np.ptp(y_h) > 1.0
    elif name == "offset":
        assert y_f - y_h == pytest.approx(np.full(50, 5.0))
    elif name == "drift":
        assert y_f - y_h == pytest.approx(np.arange(50) * 0.01)
    elif name == "gain":
        assert y_f == pytest.approx(1.5 * y_h)
    elif name == "noise":
        assert 3.5 < np.std(y_f - y_h) < 6.5
    elif name == "swa_offset":
        d = [(b.swa_rad - a.swa_rad) / DEG for a, b in zip(HEALTHY[100:150], faulty[100:150], strict=True)]
        assert d == pytest.approx([15.0] * 50)
    else:
        assert all(m.wheel_speed_radps[2] == 0.0 and m.wheel_speed_radps[0] > 50.0 for m in faulty[100:150])


def test_a_sensor_fault_is_reproducible_and_accounts_for_its_frames():
    s = SensorSet(PLANT_NODE.sensors, PLANT_NODE.sensor_period_s)
    s.inject(FAULTS["noise"])
    first = [s.measure(_truth(j * 0.01)) for j in range(300)]
    assert (s.fault_onset_s, s.fault_frames) == (pytest.approx(1.0), 50)
    s.reset(9)  # a new run: the same frames, the account afresh
    assert s.fault_frames == 0 and s.fault_onset_s is None
    assert [s.measure(_truth(j * 0.01)) for j in range(300)] == first


@pytest.mark.parametrize(
    "kw",
    [
        {"kind": "melt", "signal": "yaw_rate"},
        {"kind": "offset", "signal": "ay"},
        {"kind": "dropout", "signal": "yaw_rate"},
        {"kind": "offset", "signal": "wheel_speed"},
        {"kind": "dropout", "signal": "wheel_speed", "wheel": "XX"},
        {"kind": "offset", "signal": "swa", "value": math.nan},
    ],
)
def test_a_bad_sensor_fault_is_refused_by_name(kw):
    with pytest.raises(ValueError, match="sensor fault"):
        SensorFault(start_s=1.0, duration_s=0.5, **kw)


def test_a_campaign_sensor_case_needs_its_sensor_fault_in_its_window():
    with pytest.raises(ValueError, match="sensor"):
        Fault("x", "sensor", "lockstep", "degraded", 1.0, 0.5)
    with pytest.raises(ValueError, match="window"):
        Fault(
            "x",
            "sensor",
            "lockstep",
            "degraded",
            1.0,
            0.5,
            sensor=SensorFault("offset", "yaw_rate", 1.2, 0.5, 5.0),
        )


# -- end to end: the campaign's sensor classes, in-process -------------------------------------
@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    names = tuple(c.name for c in SENSOR_CASES)
    return run_campaign(controller="implicit", work_dir=tmp_path_factory.mktemp("sensor"), only=names)


def test_every_sensor_fault_is_detected_while_present_nothing_unsafe_ramp_kept(campaign):
    assert [r.fault for r in campaign.cases] == [c.name for c in SENSOR_CASES]
    for case, r in zip(SENSOR_CASES, campaign.cases, strict=True):
        assert r.bus == "none" and r.injected and r.frames_affected > 0, r.to_json()
        assert r.onset_s == pytest.approx(case.start_s), r.to_json()
        assert r.false_alarms == 0 and r.unsafe_requests == 0 and r.ramp_violations == 0, r.to_json()
        assert r.lost_frames == 0 and r.unaccounted_frames == 0, r.to_json()
        assert r.max_request_bar <= SUP.p_max_bar
        assert r.extra["ecu_rejected"] == {k: 0 for k in r.extra["ecu_rejected"]}  # every frame was valid
        assert r.detected and r.detected_by == "ESC_Status ESC_Fault_Plausibility", r.to_json()
        assert 0.0 <= r.detection_ms < case.duration_s * 1e3, r.to_json()  # while the fault is there
        assert r.extra["degraded_ticks"] > 0 and r.recovered, r.to_json()
    by = {r.fault: r for r in campaign.cases}
    assert by["sensor_yaw_stuck"].detection_ms <= 200.0  # the frozen-value check's K ticks


def test_the_fault_free_run_of_the_sensor_cases_is_clean(campaign):
    (base,) = campaign.baselines
    assert base.bus == "none" and not base.detected and base.false_alarms == 0
    assert base.extra["degraded_ticks"] == 0 and base.unsafe_requests == 0 and base.lost_frames == 0
