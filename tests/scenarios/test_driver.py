"""The driver in the closed loop: path following on a straight and a circle, the ay-target steer."""

from __future__ import annotations

import math

import numpy as np

from hil.closedloop import InProcessLoop
from hil.driver import (
    AyTargetSteer,
    BrakeStep,
    Driver,
    DriverPath,
    PathFollower,
    PathFollowerSettings,
    PreviewSteer,
    SpeedHold,
    SteeringNoise,
    VehicleKnowledge,
)
from plant.params import PlantParams

G = 9.81


def test_follower_joins_and_holds_a_straight_path(
    passive_loop: InProcessLoop, plant_params: PlantParams
) -> None:
    """Started 1 m to the right of a straight path at 80 km/h, the driver joins it and stays on it."""
    v = 80.0 / 3.6
    path = DriverPath.straight(400.0, y_m=1.0)
    vk = VehicleKnowledge.of(plant_params)
    driver = Driver(PathFollower(path, vk, PathFollowerSettings()), 8.0, speed=SpeedHold(v, until_s=8.0))
    ts = passive_loop.run_driven(driver, v0_mps=v)
    err = path.lateral_errors(ts.x_m, ts.y_m)
    assert abs(err[0]) > 0.99  # it did start off the path
    assert np.max(np.abs(err[ts.t_s >= 4.0])) < 0.05
    assert abs(ts.vx_mps[-1] - v) < 0.3  # the speed controller held 80 km/h


def test_follower_tracks_a_circle(passive_loop: InProcessLoop, plant_params: PlantParams) -> None:
    """A 0.3 g circle (R = 168 m at 80 km/h) after a straight lead: lateral error bounded, ay reached."""
    v = 80.0 / 3.6
    radius = v**2 / (0.3 * G)
    path = DriverPath.circle(radius, lead_m=30.0, turns=0.5)
    vk = VehicleKnowledge.of(plant_params)
    driver = Driver(PathFollower(path, vk, PathFollowerSettings()), 10.0, speed=SpeedHold(v, until_s=10.0))
    ts = passive_loop.run_driven(driver, v0_mps=v)
    err = path.lateral_errors(ts.x_m, ts.y_m)
    assert np.max(np.abs(err)) < 0.3
    assert np.max(np.abs(err[ts.t_s >= 5.0])) < 0.2  # no integral action: a small steady offset
    ay = np.mean(ts.ay_mps2[ts.t_s >= 7.0]) / G
    assert abs(ay - 0.3) < 0.01


def test_preview_driver_joins_a_straight_path(passive_loop: InProcessLoop, plant_params: PlantParams) -> None:
    """The optimal-preview driver started 1 m right of a straight path at 60 km/h joins it (a short
    preview: a quick correction that swings less than a quarter of the offset across the path),
    settles on it and keeps the wheel still once there."""
    v = 60.0 / 3.6
    path = DriverPath.straight(300.0, y_m=1.0)
    steer = PreviewSteer(path, VehicleKnowledge.of(plant_params), PathFollowerSettings(), (0.1, 0.2, 0.3))
    ts = passive_loop.run_driven(Driver(steer, 6.0, speed=SpeedHold(v, until_s=6.0)), v0_mps=v)
    err = path.lateral_errors(ts.x_m, ts.y_m)
    assert err[0] < -0.99
    assert np.max(err) < 0.25
    late = ts.t_s >= 3.0
    assert np.max(np.abs(err[late])) < 0.02
    assert np.degrees(np.max(np.abs(ts.swa_rad[late]))) < 2.0  # no steering oscillation once on the path


def test_ay_target_steer_reaches_its_target(passive_loop: InProcessLoop, plant_params: PlantParams) -> None:
    """ISO 4138 constant speed: 0.5 g reached within 2 % and the wheel held still afterwards."""
    v = 80.0 / 3.6
    vk = VehicleKnowledge.of(plant_params)
    steer = AyTargetSteer(0.5 * G, vk, t_start_s=0.5, ramp_s=2.0, hold_from_s=6.0)
    ts = passive_loop.run_driven(Driver(steer, 8.0, speed=SpeedHold(v, until_s=8.0)), v0_mps=v)
    hold = ts.t_s >= 6.5
    assert abs(np.mean(ts.ay_mps2[hold]) / (0.5 * G) - 1.0) < 0.02
    assert np.ptp(ts.swa_rad[hold]) == 0.0


def test_driver_brake_reaches_the_calipers(passive_loop: InProcessLoop) -> None:
    """The driver's pressure step acts on every caliper (the passive ECU requests nothing)."""
    from hil.driver import OpenLoopSteer
    from hil.scenarios import _Zero

    driver = Driver(OpenLoopSteer(_Zero(), 0.001), 2.0, brake=BrakeStep(0.5, 40.0, 0.1))
    ts = passive_loop.run_driven(driver, v0_mps=20.0)
    assert np.all(ts.p_req_bar == 0.0)
    assert np.all(np.abs(ts.p_act_bar[-1] - 40.0) < 1.0)
    assert ts.ax_mps2[-1] < -2.0


def test_steering_noise_is_seeded_and_has_its_rms() -> None:
    a = SteeringNoise(math.radians(2.0), bandwidth_hz=2.0, seed=1, t_start_s=0.0, duration_s=10.0)
    b = SteeringNoise(math.radians(2.0), bandwidth_hz=2.0, seed=1, t_start_s=0.0, duration_s=10.0)
    c = SteeringNoise(math.radians(2.0), bandwidth_hz=2.0, seed=2, t_start_s=0.0, duration_s=10.0)
    assert np.array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    rms = math.degrees(float(np.sqrt(np.mean(a.values[a.t >= 0.5] ** 2))))
    assert 1.9 < rms < 2.1


def test_circle_with_a_clothoid_entry() -> None:
    """The clothoid entry: curvature 0 up to the origin, rising linearly over entry_m, then 1/R; the
    path tangent to X at the origin and its circle of the right radius."""
    r, entry = 100.0, 40.0
    path = DriverPath.circle(r, lead_m=20.0, turns=1.0, entry_m=entry)
    k = [path.curvature_at(s) for s in (10.0, 20.0 + 0.5 * entry, 20.0 + entry + 50.0)]
    assert abs(k[0]) < 1e-9
    assert abs(k[1] - 0.5 / r) < 2e-4
    assert abs(k[2] - 1.0 / r) < 1e-4
    i0 = int(np.argmin(np.abs(path.s - 20.0)))
    assert abs(path.x[i0]) < 1e-9 and abs(path.y[i0]) < 1e-9 and abs(path.heading[i0]) < 1e-3
    right = DriverPath.circle(r, lead_m=20.0, turns=1.0, entry_m=entry, left=False)
    assert np.allclose(right.y, -path.y)
