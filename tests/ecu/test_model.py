"""Prediction model (1)-(13) against the printed equations, written out by hand here."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from ecu import model
from ecu.config import DEFAULT_PATH, ControllerConfig
from hil.settings import load

CFG = load(ControllerConfig, DEFAULT_PATH)


def hand_rhs(x: list[float], u: list[float], p: list[float]) -> tuple[float, float, dict[str, list[float]]]:
    """(1)-(13) from the seed's text with the YAML numbers spelled out (no use of ecu.model)."""
    beta, r = x
    fl = u
    v, delta = p
    m, iz, lf, lr, d, g = 1962.0, 3382.0, 1.10, 1.57, 1.62, 9.81
    kf, kr, hf, hr, hp = 60000.0, 50000.0, 0.08, 0.40, 0.51
    mu, mul = 1.0, 1.0
    bs = [17.0, 17.0, 18.0, 18.0]
    cs = [1.35] * 4
    cls = [0.5] * 4
    fz_front = m * g * lr / (lf + lr) / 2.0  # 5659 N
    fz_rear = m * g * lf / (lf + lr) / 2.0  # 3965 N
    c_yf = (lr / (lf + lr) * hf / d + kf / (kf + kr) * hp / d) * m  # (3)
    c_yr = (lf / (lf + lr) * hr / d + kr / (kf + kr) * hp / d) * m  # (4)
    fz = [fz_front - c_yf * v * r, fz_front + c_yf * v * r, fz_rear - c_yr * v * r, fz_rear + c_yr * v * r]
    a_f = delta - beta - r * lf / v  # (12)
    a_r = -beta + r * lr / v  # (13)
    alpha = [a_f, a_f, a_r, a_r]
    # smooth load floor with Fz_min = w = 200 N (matters at the third point's inner rear wheel)
    fz_eff = [0.5 * (f + 200.0 + math.sqrt((f - 200.0) ** 2 + 200.0**2)) for f in fz]
    fs0 = [mu * fz_eff[i] * math.sin(cs[i] * math.atan(bs[i] * alpha[i])) for i in range(4)]  # (9)
    dl = [mul * fz_eff[i] for i in range(4)]  # (11)
    fs = [fs0[i] * (1.0 + cls[i] * fl[i] / dl[i]) for i in range(4)]  # (10)
    # (1) with sin(delta - beta) = delta - beta, cos(delta - beta) = 1, sin(beta) = beta, cos(beta) = 1
    beta_dot = (
        (fl[0] + fl[1]) * (delta - beta) + (fs[0] + fs[1]) - (fl[2] + fl[3]) * beta + (fs[2] + fs[3])
    ) / (m * v) - r
    # (2) as printed (delta alone is not linearised)
    psi_dd = (
        ((fl[0] + fl[1]) * math.sin(delta) + (fs[0] + fs[1]) * math.cos(delta)) * lf
        - (fs[2] + fs[3]) * lr
        + (fl[1] * math.cos(delta) - fs[1] * math.sin(delta) + fl[3]) * d / 2
        - (fl[0] * math.cos(delta) - fs[0] * math.sin(delta) + fl[2]) * d / 2
    ) / iz
    return beta_dot, psi_dd, {"fz": fz, "alpha": alpha, "fs": fs, "fs0": fs0}


POINTS = [
    ([0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [22.2, 0.0]),
    ([0.02, 0.3], [-1000.0, -2000.0, -500.0, -300.0], [20.0, 0.05]),
    ([-0.05, -0.45], [0.0, -4000.0, 0.0, -1500.0], [18.0, -0.11]),
    ([0.10, 0.55], [-6000.0, 0.0, -3000.0, 0.0], [12.0, 0.2]),
]


@pytest.mark.parametrize(("x", "u", "p"), POINTS)
def test_rhs_matches_hand_computation(x, u, p):
    beta_dot, psi_dd, parts = hand_rhs(x, u, p)
    dx = model.f(np.array(x), np.array(u), np.array(p), CFG)
    assert dx.shape == (2,)
    assert dx[0] == pytest.approx(beta_dot, rel=1e-12, abs=1e-12)
    assert dx[1] == pytest.approx(psi_dd, rel=1e-12, abs=1e-12)
    ts = model.tyre_state(x, u, p, CFG)
    np.testing.assert_allclose(ts.fz, parts["fz"], rtol=1e-12)
    np.testing.assert_allclose(ts.alpha, parts["alpha"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ts.fs, parts["fs"], rtol=1e-12, atol=1e-9)


def test_load_guard_is_active_only_far_out():
    # Third point: ay = v * psidot = -8.1 m/s^2 nearly lifts the inner (right) rear wheel.
    x, u, p = POINTS[2]
    fz = model.tyre_state(x, u, p, CFG).fz
    assert fz[3] < 200.0 < min(fz[:3])
    # At 0.6 g every load is well above the floor.
    fz = model.tyre_state([0.0, 0.265], [0, 0, 0, 0], [22.2, 0.05], CFG).fz
    assert min(fz) > 1000.0


def test_static_loads_and_load_transfer_coefficients():
    # DESIGN.md: 5659 N per front wheel, 3965 N per rear wheel.
    fz = CFG.vehicle.fz_static_n
    assert fz[0] == pytest.approx(5659.0, abs=1.0)
    assert fz[2] == pytest.approx(3965.0, abs=1.0)
    c_yf, c_yr = model.load_transfer_coefficients(CFG)
    # (3): (1.57/2.67 * 0.08/1.62 + 60/110 * 0.51/1.62) * 1962
    assert c_yf == pytest.approx((1.57 / 2.67 * 0.08 / 1.62 + 60 / 110 * 0.51 / 1.62) * 1962, rel=1e-12)
    assert c_yr == pytest.approx((1.10 / 2.67 * 0.40 / 1.62 + 50 / 110 * 0.51 / 1.62) * 1962, rel=1e-12)


def test_known_physical_values():
    # Straight, no brakes: nothing moves.
    np.testing.assert_allclose(model.f([0, 0], [0, 0, 0, 0], [22.2, 0.0], CFG), [0.0, 0.0], atol=1e-15)
    # Left turn: left wheels unload ((5), (7)), right wheels load ((6), (8)).
    fz = model.tyre_state([0.0, 0.3], [0, 0, 0, 0], [20.0, 0.05], CFG).fz
    assert fz[0] < fz[1] and fz[2] < fz[3]
    # Braking the right wheels alone yaws the car to the right (negative psi_ddot).
    dx = model.f([0.0, 0.0], [0, -3000.0, 0, -1500.0], [22.2, 0.0], CFG)
    assert dx[1] == pytest.approx(-(3000.0 + 1500.0) * 0.81 / 3382.0, rel=1e-12)
    # Braking reduces the lateral force by (10): Fl = -Dl with Cls = 0.5 halves it.
    ts = model.tyre_state([0.0, 0.0], [-ts_dl(), 0, 0, 0], [22.2, 0.03], CFG)
    assert ts.fs[0] == pytest.approx(0.5 * ts.fs[1], rel=1e-12)
    # The load floor changes the static loads by less than 2 N.
    assert ts.dl[0] == pytest.approx(5658.8, abs=2.0)


def ts_dl() -> float:
    return model.tyre_state([0.0, 0.0], [0, 0, 0, 0], [22.2, 0.03], CFG).dl[0]


def test_symbolic_and_numeric_agree():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 4), ca.SX.sym("p", 2)
    fun = ca.Function("f", [x, u, p], [model.f(x, u, p, CFG)])
    for xv, uv, pv in POINTS:
        np.testing.assert_allclose(
            np.asarray(fun(xv, uv, pv)).reshape(-1), model.f(xv, uv, pv, CFG), rtol=1e-13, atol=1e-13
        )


def test_point_symmetry_of_the_model():
    # Section 4.2: negating beta, psidot and delta and swapping left/right negates dx.
    for x, u, p in POINTS:
        dx = model.f(x, u, p, CFG)
        dx_m = model.f([-x[0], -x[1]], [u[1], u[0], u[3], u[2]], [p[0], -p[1]], CFG)
        np.testing.assert_allclose(dx_m, -dx, rtol=1e-12, atol=1e-12)


def test_euler_step():
    x, u, p = POINTS[1]
    np.testing.assert_allclose(
        model.euler_step(x, u, p, CFG), np.array(x) + 0.02 * model.f(x, u, p, CFG), rtol=1e-15
    )


def test_wrong_vector_length_is_a_clear_error():
    with pytest.raises(ValueError, match="length 4"):
        model.f([0.0, 0.0], [0.0, 0.0], [20.0, 0.0], CFG)
