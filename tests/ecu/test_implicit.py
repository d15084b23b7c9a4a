"""Implicit NMPC block and the force <-> pressure conversion."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ecu import brakes, references
from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.implicit import ImplicitNmpc
from ecu.interface import SensorData
from ecu.ocp import Ocp
from hil.settings import load

CFG = load(ControllerConfig, DEFAULT_PATH)


@pytest.fixture(scope="module")
def ocp() -> Ocp:
    return Ocp(CFG)


def sensors(yaw_rate: float, beta: float | None, v: float = 22.0, swa_deg: float = 60.0) -> SensorData:
    return SensorData(
        t_s=0.0, swa_rad=math.radians(swa_deg), yaw_rate_radps=yaw_rate, ay_mps2=0.0, ax_mps2=0.0,
        v_mps=v, beta_rad=beta,
    )


# -- brakes -------------------------------------------------------------------------------------


def test_pressure_from_force_and_back():
    # p = -F r / gain: front 14.6 Nm/bar, rear 9.9 Nm/bar, r = 0.365 m.
    p = brakes.pressure_from_force([-1000.0, 0.0, -500.0, -2000.0], CFG)
    assert p == pytest.approx((1000 * 0.365 / 14.6, 0.0, 500 * 0.365 / 9.9, 2000 * 0.365 / 9.9), rel=1e-12)
    fx = brakes.force_from_pressure(p, CFG)
    assert fx == pytest.approx((-1000.0, 0.0, -500.0, -2000.0), rel=1e-12)


def test_pressure_saturation_and_deadband():
    p = brakes.pressure_from_force([-1e6, 500.0, -1.0, -0.0], CFG)
    assert p[0] == 180.0  # saturated at p_max
    assert p[1] == 0.0  # a driving force is no brake request
    assert p[2] == 0.0  # 0.025 bar: below the 0.1 bar deadband
    assert p[3] == 0.0 and math.copysign(1.0, p[3]) == 1.0
    assert brakes.force_from_pressure([500.0, -3.0, 0.0, 0.0], CFG)[:2] == pytest.approx(
        (-180.0 * 14.6 / 0.365, 0.0)
    )


def test_pressure_of_the_force_bound_is_p_max():
    assert brakes.pressure_from_force(CFG.brakes.f_min_n, CFG) == pytest.approx((180.0,) * 4)


def test_bad_brake_vectors_are_clear_errors():
    with pytest.raises(ValueError, match="fx_n"):
        brakes.pressure_from_force([0.0, 0.0, 0.0], CFG)
    with pytest.raises(ValueError, match="finite"):
        brakes.pressure_from_force([0.0, math.nan, 0.0, 0.0], CFG)


# -- controller block ----------------------------------------------------------------------------


def test_no_intervention_in_ordinary_cornering(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    v, delta = 22.0, math.radians(30.0) / 16.0
    yaw = float(references.psidot_ref(v, delta, CFG))  # tracking the reference, small rear slip
    req = ctrl.step(sensors(yaw, beta=0.0, v=v, swa_deg=30.0))
    assert req.p_bar == (0.0, 0.0, 0.0, 0.0) and not req.active and not req.fallback
    assert req.yaw_rate_ref_radps == pytest.approx(yaw)
    assert req.solve_ms > 0.0


def test_oversteer_brakes_the_outer_front_wheel(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    # Left turn, yaw rate 0.25 rad/s above the reference, rear slip 8 deg.
    v, delta = 20.0, math.radians(60.0) / 16.0
    yaw = float(references.psidot_ref(v, delta, CFG)) + 0.25
    beta = -math.radians(8.0) + yaw * 1.57 / v
    req = ctrl.step(sensors(yaw, beta=beta, v=v, swa_deg=60.0))
    assert req.active and not req.fallback
    p = req.p_bar
    assert p[1] > 50.0 and p[1] > p[0] and p[3] >= p[2]  # FR (outer front) first
    assert all(0.0 <= x <= CFG.brakes.p_max_bar for x in p)
    assert all(f <= 0.0 for f in req.fx_n)
    assert req.diag["mz_ref_nm"] < 0.0


def test_mirror_manoeuvre_gives_mirrored_requests(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    v, delta = 20.0, math.radians(60.0) / 16.0
    yaw = float(references.psidot_ref(v, delta, CFG)) + 0.25
    beta = -math.radians(8.0) + yaw * 1.57 / v
    left = ctrl.step(sensors(yaw, beta, v, 60.0))
    ctrl.reset()
    right = ctrl.step(sensors(-yaw, -beta, v, -60.0))
    np.testing.assert_allclose(right.p_bar, np.array(left.p_bar)[[1, 0, 3, 2]], atol=1e-3)


def test_passive_below_minimum_speed(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    req = ctrl.step(sensors(0.8, beta=0.3, v=0.5 * CFG.esc.v_min_mps))
    assert req.p_bar == (0.0, 0.0, 0.0, 0.0) and not req.active and ctrl.solves == 0


def test_missing_sideslip_is_a_clear_error(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    with pytest.raises(ValueError, match="beta_rad"):
        ctrl.step(sensors(0.1, beta=None))


def test_solver_failure_holds_the_previous_command(ocp, monkeypatch):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    v, delta = 20.0, math.radians(60.0) / 16.0
    yaw = float(references.psidot_ref(v, delta, CFG)) + 0.25
    beta = -math.radians(8.0) + yaw * 1.57 / v
    good = ctrl.step(sensors(yaw, beta, v, 60.0))
    assert good.active

    real_solve = ocp.solve

    def failing_solve(xp, z0=None, lam0=None):
        sol = real_solve(xp, z0, lam0)
        return dataclasses.replace(sol, success=False, status="Maximum_Iterations_Exceeded")

    monkeypatch.setattr(ocp, "solve", failing_solve)
    bad = ctrl.step(sensors(0.0, 0.0, v, 0.0))  # a point that would release the brakes
    assert bad.fallback and bad.p_bar == good.p_bar and bad.fx_n == good.fx_n and bad.active
    assert bad.diag["ipopt_failures"] == 1.0
    bad2 = ctrl.step(sensors(0.0, 0.0, v, 0.0))
    assert bad2.fallback and bad2.p_bar == good.p_bar and bad2.diag["ipopt_failures"] == 2.0

    monkeypatch.setattr(ocp, "solve", real_solve)
    recovered = ctrl.step(sensors(0.0, 0.0, v, 0.0))
    assert not recovered.fallback and recovered.p_bar == (0.0, 0.0, 0.0, 0.0)
    assert recovered.diag["ipopt_failures"] == 2.0
    ctrl.reset()
    assert ctrl.failures == 0


def test_non_finite_input_holds_the_previous_command(ocp):
    ctrl = ImplicitNmpc(CFG, ocp=ocp)
    v, delta = 20.0, math.radians(60.0) / 16.0
    yaw = float(references.psidot_ref(v, delta, CFG)) + 0.25
    beta = -math.radians(8.0) + yaw * 1.57 / v
    good = ctrl.step(sensors(yaw, beta, v, 60.0))
    bad = ctrl.step(sensors(math.nan, beta, v, 60.0))
    assert bad.fallback and bad.p_bar == good.p_bar and bad.diag["bad_inputs"] == 1.0
    assert bad.diag["ipopt_failures"] == 0.0


def test_period_is_the_sampling_time(ocp):
    assert ImplicitNmpc(CFG, ocp=ocp).period_s == 0.02
