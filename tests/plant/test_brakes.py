"""Electro-hydraulic caliper dynamics: delay, first-order lag, rate limits, saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.interface import PlantInput
from plant.params import PlantParams
from plant.vehicle import Plant

Quad = tuple[float, float, float, float]


def _pressure_trace(plant: Plant, request: Quad, duration_s: float) -> np.ndarray:
    """Pressures after every internal step (t = dt, 2 dt, ...) with ``request`` held."""
    dt = plant.params.integration.dt_s
    n = round(duration_s / dt)
    return np.array([plant.step(PlantInput(0.0, request), dt).p_act_bar for _ in range(n)])


def test_step_shows_configured_delay_and_time_constant(params: PlantParams) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    brakes, dt = params.brakes, params.integration.dt_s
    target = 20.0  # small: initial slope target/tau stays below the build-up rate limit
    assert target / brakes.time_constant_s < brakes.build_rate_bar_per_s
    p = _pressure_trace(plant, (target, 0.0, 0.0, 0.0), 0.5)[:, 0]
    t = dt * np.arange(1, len(p) + 1)
    delay_steps = round(brakes.transport_delay_s / dt)
    assert np.all(p[:delay_steps] == 0.0), "pressure moved before the transport delay elapsed"
    assert p[delay_steps] > 0.0
    # exact first-order response after the delay
    expected = target * (1.0 - np.exp(-(t - brakes.transport_delay_s) / brakes.time_constant_s))
    after = t >= brakes.transport_delay_s
    np.testing.assert_allclose(p[after], expected[after], rtol=1e-9, atol=1e-9)
    i63 = round((brakes.transport_delay_s + brakes.time_constant_s) / dt) - 1
    assert p[i63] == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=1e-6)


def test_only_the_requested_caliper_moves(params: PlantParams) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=20.0)
    p = _pressure_trace(plant, (0.0, 0.0, 0.0, 35.0), 0.3)
    assert np.all(p[:, :3] == 0.0)
    assert p[-1, 3] > 30.0


def test_build_up_and_release_rate_limits(params: PlantParams) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    brakes, dt = params.brakes, params.integration.dt_s
    delay_steps = round(brakes.transport_delay_s / dt)
    p = _pressure_trace(plant, (150.0, 0.0, 0.0, 0.0), 0.6)[:, 0]
    slope_up = np.diff(p) / dt
    assert slope_up.max() == pytest.approx(brakes.build_rate_bar_per_s, rel=1e-9)
    # a large step is rate-limited from the start: 10 ms after the delay exactly rate * 10 ms
    assert p[delay_steps + 9] == pytest.approx(brakes.build_rate_bar_per_s * 0.010, rel=1e-9)
    assert p[-1] == pytest.approx(150.0, rel=1e-3)
    q = _pressure_trace(plant, (0.0, 0.0, 0.0, 0.0), 0.6)[:, 0]
    slope_down = np.diff(np.concatenate(([p[-1]], q))) / dt
    assert slope_down.min() == pytest.approx(-brakes.release_rate_bar_per_s, rel=1e-9)
    assert q[-1] == pytest.approx(0.0, abs=0.05)
    assert np.all(q >= 0.0)


def test_saturation_at_p_max_and_zero(params: PlantParams) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    p_max = params.brakes.p_max_bar
    p = _pressure_trace(plant, (1000.0, -50.0, p_max, 0.0), 1.0)
    assert p.max() <= p_max
    assert p[-1, 0] == pytest.approx(p_max, rel=1e-4)
    assert np.all(p[:, 1] == 0.0)
    np.testing.assert_allclose(p[:, 0], p[:, 2], rtol=0, atol=1e-12)  # beyond p_max == p_max


def test_moderate_braking_deceleration_follows_the_torque_gains(params: PlantParams) -> None:
    """Below the grip limit all brake torque reaches the road: m_eff a = sum(k p) / R + resistances."""
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    p_bar = 30.0
    cmd = PlantInput(0.0, (p_bar,) * 4)
    for _ in range(80):  # 0.8 s: pressure settled (tau = 60 ms), slip states settled
        a = plant.step(cmd, 0.01)
    for _ in range(50):
        b = plant.step(cmd, 0.01)
    decel = (a.vx_mps - b.vx_mps) / (b.t_s - a.t_s)
    v = 0.5 * (a.vx_mps + b.vx_mps)
    k, w, e, body = params.brakes, params.wheels, params.environment, params.body
    brake_force = 2.0 * (k.gain_front_nm_per_bar + k.gain_rear_nm_per_bar) * p_bar / w.radius_m
    resistance = 0.5 * e.air_density_kgpm3 * e.drag_area_m2 * v * v + (
        w.rolling_resistance_coeff * body.mass_kg * e.gravity_mps2
    )
    m_eff = body.mass_kg + 2.0 * (w.inertia_front_kgm2 + w.inertia_rear_kgm2) / w.radius_m**2
    assert b.p_act_bar == pytest.approx((p_bar,) * 4, rel=1e-6)
    assert decel == pytest.approx((brake_force + resistance) / m_eff, rel=0.01)
    assert all(-0.05 < kappa < 0.0 for kappa in b.kappa)  # well inside the linear slip range
