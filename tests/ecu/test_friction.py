"""The road-friction estimator (ecu/friction.py) on the plant: uniform, split and stepped friction.

Each scenario run drives the passive car (no ESC: what the estimator sees is the car and the
road alone) in the in-process loop with the production sensor set (plant/node.yaml sensors);
the ECU node's estimator runs on exactly the inputs the ECU's controller gets at each tick.
"Truth" is the road's friction in the controller's convention (the plant's friction scale; 1.0 = dry).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ecu.friction import (
    FrictionEstimate,
    FrictionEstimator,
    FrictionScheduled,
    VehicleGeometry,
    config_for_friction,
)
from ecu.interface import PassiveController, SensorData
from ecu.nodeconfig import DEFAULT_PATH as NODE_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import scenarios, settings
from hil.scenarios import RoadSpec, RunSpec

NODE = settings.load(NodeConfig, NODE_CONFIG)
CFG = NODE.friction
VEHICLE = VehicleGeometry.of(NODE.estimator, CFG.yaw_inertia_kgm2)


def run(monkeypatch, scenario: str, mu: float, amplitude: float | None = None, road: RoadSpec | None = None):
    """The passive car on ``scenario``; the ECU node's friction estimate at every tick (the
    estimator runs in the node on the controller's inputs, whatever the ECU's mode)."""
    m = scenarios.library()[scenario]
    if road is not None:
        m = replace(m, header=replace(m.header, road=road))
    log: list[tuple[float, FrictionEstimate]] = []
    step = FrictionEstimator.step

    def logged(self: FrictionEstimator, s: SensorData) -> FrictionEstimate:
        e = step(self, s)
        log.append((s.t_s, e))
        return e

    monkeypatch.setattr(FrictionEstimator, "step", logged)
    amp = m.header.amplitude
    spec = RunSpec(
        scenario,
        mu,
        "passive",
        m.header.speed_kph,
        amplitude if amplitude is not None else (amp.default if amp else None),
        amp.unit if amp else None,
    )
    scenarios.run_scenario(m, spec)
    t = np.array([x[0] for x in log])
    return t, [x[1] for x in log]


def test_straight_driving_keeps_the_nominal_friction_with_no_confidence():
    est = FrictionEstimator(CFG, VEHICLE, 0.02)
    v = 22.0
    s = SensorData(
        t_s=0.0,
        swa_rad=0.0,
        yaw_rate_radps=0.0,
        ay_mps2=0.0,
        ax_mps2=0.0,
        v_mps=v,
        wheel_speed_mps=(v, v, v, v),
    )
    out = [est.step(s) for _ in range(500)]
    assert all(e.mu == CFG.nominal_mu and e.confidence == 0.0 and e.source == "nominal" for e in out)


@pytest.mark.parametrize(("mu", "amplitude"), [(0.3, 3.0), (0.5, 5.0), (0.7, 5.0), (1.0, 3.0)])
def test_sine_with_dwell_converges_to_the_road_friction(monkeypatch, mu, amplitude):
    _, est = run(monkeypatch, "swd", mu, amplitude)
    mus = np.array([e.mu for e in est])
    excited = [i for i, e in enumerate(est) if e.source == "lateral"]
    assert excited, "the sine with dwell saturates the tyres"
    i_end = excited[-1]  # the estimate when the last saturation ends
    assert mus[i_end] == pytest.approx(mu, rel=0.12), (mu, mus[i_end])
    assert est[i_end].confidence == 1.0
    assert mus.min() >= 0.5 * mu  # no transient estimate far below the road


def test_no_saturation_in_moderate_driving_on_a_dry_road(monkeypatch):
    for scenario in ("steady_0.5g", "lane_change_1hz"):
        _, est = run(monkeypatch, scenario, 1.0)
        assert all(e.mu == CFG.nominal_mu for e in est), scenario  # the dry default is kept


def test_a_dry_car_following_its_unwinding_steer_is_not_saturated(monkeypatch):
    """At the end of a sine with dwell the car's |ay| follows the falling demand with a lag and falls
    short of the linear model's without any tyre at its limit: the dry default is kept at 1.5A (0.49 g
    of a road that offers about 1 g); on the ISO lane change the estimate stays near the dry road."""
    _, est = run(monkeypatch, "swd", 1.0, 1.5)
    assert all(e.mu == CFG.nominal_mu for e in est)
    _, est = run(monkeypatch, "double_lane_change", 1.0)
    assert min(e.mu for e in est) >= 0.8


def test_a_step_to_low_friction_is_found_at_the_next_saturation(monkeypatch):
    road = RoadSpec(friction="step", step_mode="time", step_at=0.5, after_left=0.3, after_right=0.3)
    t, est = run(monkeypatch, "swd", 1.0, 3.0, road=road)
    first = next(i for i, e in enumerate(est) if e.source == "lateral")
    within = next(i for i in range(first, len(est)) if abs(est[i].mu - 0.3) <= 0.1 * 0.3)
    assert t[within] - t[first] <= 1.5, (t[first], t[within])  # within 1.5 s of the first
    assert all(e.mu == CFG.nominal_mu for e in est[:first])  # dry until the tyres say otherwise


def test_split_friction_braking_measures_the_low_side_from_the_slipping_wheels(monkeypatch):
    _, est = run(monkeypatch, "split_mu_braking", 1.0)
    braked = [e for e in est if e.source == "brake"]
    assert braked, "the wheels on the 0.2 side slip under the driver's brake step"
    right = braked[-1].mu_side[1]
    assert right == pytest.approx(0.2, abs=0.05), right  # the right (0.2) side
    left = braked[-1].mu_side[0]
    assert math.isnan(left) or left > 0.5  # the high side never slips (or measures high)


def test_the_estimate_is_held_then_relaxes_to_nominal():
    est = FrictionEstimator(CFG, VEHICLE, 0.02)
    v = 20.0
    # a car that delivers 0.3 g where the linear model asks for far more: saturated
    sat = SensorData(
        t_s=0.0,
        swa_rad=math.radians(90.0),
        yaw_rate_radps=0.15,
        ay_mps2=2.94,
        ax_mps2=0.0,
        v_mps=v,
        wheel_speed_mps=(v, v, v, v),
    )
    for _ in range(100):
        e = est.step(sat)
    assert e.source == "lateral" and e.mu == pytest.approx(0.3 / CFG.peak_share, rel=0.02)
    straight = replace(sat, swa_rad=0.0, yaw_rate_radps=0.0, ay_mps2=0.0)
    held = [est.step(straight) for _ in range(round(CFG.hold_s / 0.02) - 5)]
    assert all(h.mu == pytest.approx(e.mu) for h in held)  # held for hold_s
    since = len(held) - 1 - max(i for i, h in enumerate([e, *held]) if h.source == "lateral") + 1
    assert held[-1].confidence == pytest.approx(math.exp(-(since * 0.02) / CFG.hold_s))
    later = [est.step(straight) for _ in range(round(3 * CFG.relax_tau_s / 0.02))]
    assert later[-1].source == "relax" and later[-1].mu > 0.9 * CFG.nominal_mu


def test_a_steering_reversal_is_not_straight_braking():
    """A braked wheel slipping as ay passes through 0 in a steering reversal (the ESC braking the
    outer front wheel on a 0.5 road) measures nothing: the tyres' lateral forces are at their peak
    there. Held straight for straight_hold_s, the same wheel measures the road."""
    v, dt = 20.0, 0.02
    est = FrictionEstimator(CFG, VEHICLE, dt)
    sat = SensorData(
        t_s=0.0, swa_rad=math.radians(90.0), yaw_rate_radps=0.25, ay_mps2=4.9, ax_mps2=0.0, v_mps=v,
        wheel_speed_mps=(v, v, v, v),
    )  # fmt: skip
    for _ in range(100):
        e = est.step(sat)
    assert e.source == "lateral" and e.mu < 0.6
    # the reversal: one tick with |ay| and |r| v below straight_ay_mps2, the front right wheel
    # braked at 70 bar and slipping 20 %, the car decelerating at 2.7 m/s^2
    slipping = (v, 0.8 * v, v, v)
    rev = replace(sat, swa_rad=0.0, yaw_rate_radps=0.01, ay_mps2=0.2, ax_mps2=-2.7, wheel_speed_mps=slipping,
                  p_act_bar=(0.0, 70.0, 0.0, 0.0))  # fmt: skip
    out = est.step(rev)
    assert out.source != "brake" and out.mu == pytest.approx(e.mu)
    held = [est.step(rev) for _ in range(round(CFG.straight_hold_s / dt) + 1)]
    assert held[-1].source == "brake"  # straight for straight_hold_s: the slipping wheel is read


class Member(PassiveController):
    def __init__(self, level: float, made: list[float]) -> None:
        self.level, self.resets = level, 0
        made.append(level)

    def reset(self) -> None:
        self.resets += 1

    def step(self, sensors: SensorData):
        return replace(super().step(sensors), diag={"member": self.level})


def _at(mu_est: float | None) -> SensorData:
    return SensorData(
        t_s=0.0, swa_rad=0.0, yaw_rate_radps=0.0, ay_mps2=0.0, ax_mps2=0.0, v_mps=20.0, mu_est=mu_est
    )


def test_the_scheduled_controller_takes_the_level_below_the_margin_with_hysteresis():
    made: list[float] = []
    sched = FrictionScheduled(lambda mu: Member(mu, made), margin=0.8, hysteresis=0.05, raise_ticks=3)
    assert made == [1.0] and sched.step(_at(None)).diag["member"] == 1.0  # dry without an estimate
    assert sched.step(_at(1.0)).diag["member"] == 1.0  # the nominal (dry) estimate: the dry member
    r = sched.step(_at(0.95))  # 0.76: the 0.7 member, at once when the estimate falls
    assert r.diag["member"] == 0.7 and r.diag["friction_switches"] == 1.0 and made == [1.0, 0.7]
    assert sched._members[0.7].resets == 1  # a member taken over starts afresh
    assert sched.step(_at(0.6)).diag["member"] == 0.3  # 0.48: below 0.5
    assert sched.step(_at(0.66)).diag["member"] == 0.3  # 0.528: above 0.5, not by the hysteresis
    assert [sched.step(_at(0.7)).diag["member"] for _ in range(3)] == [0.3, 0.3, 0.5]  # 0.56: clears
    # 0.5 + 0.05, for raise_ticks ticks in a row
    assert sched.step(_at(0.2)).diag["member"] == 0.3  # below every level: the lowest
    assert sched.step(_at(math.nan)).diag["member"] == 0.3  # an unusable estimate keeps the level
    sched.reset()
    assert sched.level == 1.0 and sched.switches == 0


def test_the_friction_config_scales_the_tyre_peaks_and_the_reference_limit():
    from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
    from ecu.config import ControllerConfig

    cfg = settings.load(ControllerConfig, CONTROLLER_CONFIG)
    low = config_for_friction(cfg, 0.3)
    assert low.tyre.mu_lateral == pytest.approx(0.3 * cfg.tyre.mu_lateral)
    assert low.tyre.mu_longitudinal == pytest.approx(0.3 * cfg.tyre.mu_longitudinal)
    assert low.references.ay_max_mps2 == pytest.approx(0.3 * cfg.references.ay_max_mps2)
    assert low.vehicle == cfg.vehicle and low.ocp == cfg.ocp


def test_the_scheduled_controller_returns_to_the_top_level_once_the_estimate_reaches_it():
    """The top level cannot be exceeded by the hysteresis (the estimate is capped there): an estimate
    at or above it for raise_ticks ticks in a row brings the top member back."""
    made: list[float] = []
    sched = FrictionScheduled(lambda mu: Member(mu, made), margin=0.8, hysteresis=0.05, raise_ticks=3)
    assert sched.step(_at(0.4)).diag["member"] == 0.3
    assert [sched.step(_at(1.0)).diag["member"] for _ in range(3)] == [0.3, 0.3, 1.0]
    assert sched.step(_at(0.4)).diag["member"] == 0.3
    steps = [sched.step(_at(mu)).diag["member"] for mu in (1.0, 1.0, 0.99, 1.0, 1.0, 1.2)]
    assert steps == [0.3, 0.3, 0.7, 0.7, 0.7, 1.0]  # 0.99 (0.792) clears 0.7; 1.0 counts afresh
