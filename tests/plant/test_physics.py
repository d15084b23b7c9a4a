"""The plant against textbook physics computed here, independently of its integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.interface import PlantInput
from plant.params import PlantParams
from plant.vehicle import Plant


def _mf52_ky(tyre, fz: float) -> float:
    # MF 5.2 cornering stiffness K_y = pKy1 Fz0 sin(2 atan(Fz / (pKy2 Fz0))), written out again here
    return tyre.pky1 * tyre.fz_nominal_n * math.sin(2.0 * math.atan(fz / (tyre.pky2 * tyre.fz_nominal_n)))


def _single_track_yaw_gain(params: PlantParams, v: float) -> float:
    """Steady-state yaw rate per road-wheel angle of the linear single-track model."""
    b = params.body
    g = params.environment.gravity_mps2
    length = b.lf_m + b.lr_m
    fz_f = b.mass_kg * g * b.lr_m / length / 2.0
    fz_r = b.mass_kg * g * b.lf_m / length / 2.0
    c_f = 2.0 * _mf52_ky(params.tyre_front, fz_f)
    c_r = 2.0 * _mf52_ky(params.tyre_rear, fz_r)
    c_f_eff = c_f / (1.0 + params.steering.compliance_rad_per_n * c_f)  # compliance in series
    k_us = b.mass_kg / length * (b.lr_m / c_f_eff - b.lf_m / c_r)
    return v / (length + k_us * v * v)


def test_axle_cornering_stiffness_helper_matches_mf52(params: PlantParams) -> None:
    fz_f, fz_r = params.static_wheel_loads()
    assert fz_f == pytest.approx(5659.0, abs=1.0)  # DESIGN.md static loads
    assert fz_r == pytest.approx(3965.0, abs=1.0)
    c_f, c_r = params.axle_cornering_stiffness()
    assert c_f == pytest.approx(2.0 * _mf52_ky(params.tyre_front, fz_f), rel=1e-12)
    assert c_r == pytest.approx(2.0 * _mf52_ky(params.tyre_rear, fz_r), rel=1e-12)
    # a 255/55 R18 SUV tyre: ~155 kN/rad at 7 kN (DESIGN.md)
    assert _mf52_ky(params.tyre_front, 7000.0) == pytest.approx(155e3, rel=0.05)


@pytest.mark.parametrize("v_kph", [50.0, 80.0, 110.0])
def test_linear_yaw_rate_gain_matches_single_track_model(params: PlantParams, hold, v_kph: float) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=v_kph / 3.6)
    swa = math.radians(8.0) * (80.0 / v_kph) ** 2  # ~0.1 g at every speed: linear range
    meas = hold(plant, PlantInput(swa_rad=swa), 4.0)[-1]
    assert 0.05 * 9.81 < abs(meas.ay_mps2) < 0.15 * 9.81
    delta = swa / params.steering.ratio
    expected = _single_track_yaw_gain(params, meas.vx_mps) * delta  # quasi-steady at the current speed
    assert meas.yaw_rate_radps == pytest.approx(expected, rel=0.05)
    assert abs(meas.yaw_rate_radps - expected) / expected < 0.03  # in practice much tighter than 5 %


def test_suv_understeers_in_the_linear_range(params: PlantParams, hold) -> None:
    """The SUV understeers in the linear range: yaw gain below the kinematic v/L."""
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    swa = math.radians(8.0)
    meas = hold(plant, PlantInput(swa_rad=swa), 4.0)[-1]
    kinematic = meas.vx_mps / params.wheelbase_m * swa / params.steering.ratio
    assert 0.5 * kinematic < meas.yaw_rate_radps < kinematic


def test_coasting_deceleration_is_drag_plus_rolling_resistance(params: PlantParams, hold) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=100.0 / 3.6)
    hold(plant, PlantInput(swa_rad=0.0), 1.0)  # let the slip states settle
    a = plant.step(PlantInput(swa_rad=0.0), 0.01)
    hold(plant, PlantInput(swa_rad=0.0), 0.99)
    b = plant.step(PlantInput(swa_rad=0.0), 0.01)
    decel = (a.vx_mps - b.vx_mps) / (b.t_s - a.t_s)
    v = 0.5 * (a.vx_mps + b.vx_mps)
    e, w, body = params.environment, params.wheels, params.body
    drag = 0.5 * e.air_density_kgpm3 * e.drag_area_m2 * v * v
    resistance = drag + w.rolling_resistance_coeff * body.mass_kg * e.gravity_mps2
    # the wheels' spin inertia decelerates with the body: effective mass m + sum(I) / R^2
    m_eff = body.mass_kg + 2.0 * (w.inertia_front_kgm2 + w.inertia_rear_kgm2) / w.radius_m**2
    assert decel == pytest.approx(resistance / m_eff, rel=0.01)
    assert b.ax_mps2 == pytest.approx(-decel, rel=0.02)
    assert b.yaw_rate_radps == 0.0 and b.vy_mps == 0.0


def _mf52_fx_locked(tyre, fz: float, mu: float) -> float:
    """MF 5.2 pure longitudinal force at kappa = -1 (locked wheel), magnitude."""
    dfz = (fz - tyre.fz_nominal_n) / tyre.fz_nominal_n
    d = (tyre.pdx1 + tyre.pdx2 * dfz) * mu * fz
    k = fz * (tyre.pkx1 + tyre.pkx2 * dfz) * math.exp(tyre.pkx3 * dfz)
    bx = k / (tyre.pcx1 * d)
    e = (tyre.pex1 + tyre.pex2 * dfz + tyre.pex3 * dfz**2) * (1.0 + tyre.pex4)
    return d * math.sin(tyre.pcx1 * math.atan(-bx + e * (bx - math.atan(bx)))) * -1.0


def test_full_pressure_stop_from_80_kph_decelerates_near_mu_g(params: PlantParams, hold) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    p_max = params.brakes.p_max_bar
    cmd = PlantInput(swa_rad=0.0, p_req_bar=(p_max,) * 4)
    samples = hold(plant, cmd, 6.0)
    vx = np.array([m.vx_mps for m in samples])
    t = np.array([m.t_s for m in samples])
    omega = np.array([m.wheel_speed_radps for m in samples])
    assert np.all(omega >= 0.0), "brake torque drove a wheel backwards"
    assert np.all(np.isfinite(vx))
    # mean deceleration from 70 to 10 km/h (the pressure has built up by then)
    i0 = np.argmax(vx < 70.0 / 3.6)
    i1 = np.argmax(vx < 10.0 / 3.6)
    decel = (vx[i0] - vx[i1]) / (t[i1] - t[i0])
    g = params.environment.gravity_mps2
    mu = params.environment.road_friction_scale
    fz_f, fz_r = params.static_wheel_loads()
    tyre = params.tyre_front
    fz0 = tyre.fz_nominal_n
    mu_peak = max(tyre.pdx1 + tyre.pdx2 * (fz - fz0) / fz0 for fz in (fz_f, fz_r)) * mu
    mu_locked = min(_mf52_fx_locked(tyre, fz, mu) / fz for fz in (fz_f, fz_r))
    assert 0.6 < mu_locked < mu_peak
    assert mu_locked * g * 0.97 < decel < mu_peak * g
    assert decel > 0.85 * g
    # the car comes to rest and stays there (no creep, no oscillation growth)
    assert abs(vx[-1]) < 0.05
    assert np.all(omega[-50:] == 0.0)
    assert max(abs(m.yaw_rate_radps) for m in samples) < 1e-12


def test_one_sided_braking_yaws_toward_the_braked_side(params: PlantParams, hold) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    meas = hold(plant, PlantInput(swa_rad=0.0, p_req_bar=(60.0, 0.0, 30.0, 0.0)), 1.0)[-1]
    assert meas.yaw_rate_radps > 0.01  # left wheels braked -> yaw to the left (positive)
    assert meas.ax_mps2 < -1.0
