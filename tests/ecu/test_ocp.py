"""The parametric NLP: structure, bounds, symmetry (Section 4.2) and zero intervention."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from ecu import model, references
from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.ocp import Ocp, mirror_xp
from hil.settings import load

CFG = load(ControllerConfig, DEFAULT_PATH)
E_MAX = math.radians(6.0)
A_MAX = math.radians(4.5)

# Representative sine-with-dwell points: [e, alpha_R, v, delta] (rad/s, rad, m/s, rad).
POINTS = [
    [-0.30, 0.12, 22.0, 0.10],  # strong oversteer in a left turn
    [0.30, -0.02, 20.0, -0.10],  # yaw rate far below the reference, right turn
    [0.20, 0.00, 20.0, 0.05],  # understeer only
    [-0.15, 0.09, 16.0, -0.12],  # mixed signs: counter-steer phase
    [0.05, -0.11, 14.0, 0.0],  # rear slip violated, steering straight
]


@pytest.fixture(scope="module")
def ocp() -> Ocp:
    return Ocp(CFG)


def test_structure(ocp):
    idx = ocp.index
    assert ocp.nz == 4 + 6 + 6
    assert (idx.u, idx.n, idx.x) == (slice(0, 4), slice(4, 10), slice(10, 16))
    assert ocp.z_sym.shape == (16, 1) and ocp.p_sym.shape == (4, 1)
    assert ocp.g_expr.shape == (ocp.ng, 1) and ocp.lbg.shape == ocp.ubg.shape == (ocp.ng,)
    # 2 * Np dynamics equalities first, then 4 soft-constraint rows per step, then 4 tyre-capacity rows.
    assert ocp.ng == 6 + 12 + 4
    n_eq = int(np.sum(ocp.lbg == ocp.ubg))
    assert n_eq == 6 and np.all(ocp.lbg[:6] == 0.0) and np.all(ocp.ubg[:6] == 0.0)
    assert np.all(np.isneginf(ocp.lbg[6:])) and np.all(ocp.ubg[6:] == 0.0)
    f_min = CFG.brakes.f_min_n
    np.testing.assert_allclose(ocp.lbz[:4], f_min)
    np.testing.assert_allclose(ocp.ubz[:4], 0.0)
    assert np.all(ocp.lbz[idx.n] == 0.0) and np.all(np.isposinf(ocp.ubz[idx.n]))
    assert np.all(np.isneginf(ocp.lbz[idx.x]))


def test_cost_expression_is_the_discretised_14(ocp):
    # Evaluate V by hand at an arbitrary z: right-rectangle rule with ts = 0.02 over Np = 3.
    rng = np.random.default_rng(3)
    xp = np.array(POINTS[0])
    z = rng.normal(size=ocp.nz)
    z[:4] = [-1000.0, -3000.0, -200.0, -900.0]
    fl = z[:4]
    mz_ref = references.mz_ref(xp[0], xp[1], CFG)
    w, sc, b = CFG.weights, CFG.scaling, CFG.references.b_ref
    lu = (
        w.r_fx / sc.u_fx_n**2 * (0.0 - fl.sum()) ** 2
        + w.r_mz / sc.u_mz_nm**2 * (mz_ref - 0.81 * (fl[1] + fl[3] - fl[0] - fl[2])) ** 2
        + w.r_b / sc.u_b_n**2 * ((1 - b) * fl[0] - b * fl[2]) ** 2
        + w.r_b / sc.u_b_n**2 * ((1 - b) * fl[1] - b * fl[3]) ** 2
    )
    n = z[4:10].reshape(3, 2)
    ln = w.q_e / sc.n_e_radps**2 * n[:, 0] ** 2 + w.q_alpha_r / sc.n_alpha_r_rad**2 * n[:, 1] ** 2
    want = 0.02 * 3 * lu + 0.02 * ln.sum()
    assert float(ocp.cost_fn(z, xp)) == pytest.approx(want, rel=1e-12)


def test_dynamics_rows_are_forward_euler(ocp):
    xp = np.array(POINTS[3])
    sol = ocp.solve(xp)
    x, p = references.state_from_xp(xp, CFG)
    for i in range(1, 4):
        x = model.euler_step(x, sol.u0, p, CFG)
        np.testing.assert_allclose(sol.z[ocp.index.x_step(i)], x, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("xp", POINTS)
def test_solution_is_feasible_and_forces_within_bounds(ocp, xp):
    sol = ocp.solve(xp)
    assert sol.success, sol.status
    f_min = np.array(CFG.brakes.f_min_n)
    assert np.all(sol.u0 <= 0.0) and np.all(sol.u0 >= f_min)
    g = np.asarray(ocp.g_fn(sol.z, xp)).reshape(-1)
    assert np.all(g <= ocp.ubg + 1e-7) and np.all(g >= ocp.lbg - 1e-7)
    assert float(ocp.cost_fn(sol.z, xp)) == pytest.approx(sol.cost, rel=1e-9, abs=1e-12)
    # A violation at t_k produces a stabilising moment: sign of Mz follows Mz,ref.
    mz = 0.81 * (sol.u0[1] + sol.u0[3] - sol.u0[0] - sol.u0[2])
    mz_ref = references.mz_ref(xp[0], xp[1], CFG)
    assert mz_ref != 0.0 and np.sign(mz) == np.sign(mz_ref)


@pytest.mark.parametrize("xp", POINTS)
def test_point_symmetry(ocp, xp):
    # Section 4.2: the solution at -x_p (e, alpha_R, delta negated, v kept) mirrors the one at x_p.
    sol = ocp.solve(xp)
    mir = ocp.solve(mirror_xp(xp))
    assert sol.success and mir.success
    np.testing.assert_allclose(mir.u0, sol.u0[[1, 0, 3, 2]], atol=1e-4)
    np.testing.assert_allclose(mir.z, ocp.mirror_z(sol.z), atol=1e-4)
    assert mir.cost == pytest.approx(sol.cost, rel=1e-8, abs=1e-12)


@pytest.mark.parametrize(
    "xp",
    [[0.0, 0.0, 22.2, 0.0], [0.5 * E_MAX, -0.5 * A_MAX, 20.0, 0.05], [-0.9 * E_MAX, 0.8 * A_MAX, 15.0, -0.1]],
)
def test_no_intervention_inside_the_bounds(ocp, xp):
    # Inside both bounds with a free response that stays inside: nothing to correct.
    sol = ocp.solve(xp)
    assert sol.success
    # Interior-point residual on the bound Fl = 0 is far below the 0.1 bar deadband (~4 N).
    assert np.all(np.abs(sol.u0) < 1.0)
    # Slacks sit on their bound 0 up to the interior-point residual (~1e-4 of their scale).
    assert np.all(sol.z[ocp.index.n] < 1e-3 * np.tile([E_MAX, A_MAX], 3))


def test_brake_force_never_exceeds_the_tyre_capacity(ocp):
    # Strong oversteer at 0.9 g: the loaded outer front wheel may take up to its Dl (11), the
    # unloaded inner wheels are limited by theirs.
    xp = np.array([-0.35, 0.14, 20.0, 0.12])
    sol = ocp.solve(xp)
    assert sol.success
    x0, p = references.state_from_xp(xp, CFG)
    dl = np.array(model.peak_longitudinal_forces(x0, p, CFG), dtype=float)
    assert np.all(sol.u0 >= -dl - 1e-6)


def test_warm_start_reproduces_the_cold_solution(ocp):
    xp = np.array(POINTS[0])
    cold = ocp.solve(xp)
    nearby = ocp.solve(xp + np.array([0.01, -0.002, 0.0, 0.0]))
    warm = ocp.solve(xp, z0=nearby.z, lam0=(nearby.lam_g, nearby.lam_z))
    assert warm.success
    np.testing.assert_allclose(warm.u0, cold.u0, atol=1e-2)


def test_deterministic(ocp):
    a = ocp.solve(POINTS[1])
    b = ocp.solve(POINTS[1])
    np.testing.assert_array_equal(a.z, b.z)


def test_bad_parameters_are_clear_errors(ocp):
    with pytest.raises(ValueError, match="speed"):
        ocp.solve([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        ocp.solve([math.nan, 0.0, 20.0, 0.0])


def test_multipliers_satisfy_kkt_in_si_units(ocp):
    # The explicit synthesis uses lam_g, lam_z with cost_expr and g_expr in SI units:
    # grad V + J_g^T lam_g + lam_z = 0 at the solution, with CasADi's sign convention.
    outputs = [ca.gradient(ocp.cost_expr, ocp.z_sym), ca.jacobian(ocp.g_expr, ocp.z_sym)]
    jac = ca.Function("J", [ocp.z_sym, ocp.p_sym], outputs)
    for xp in POINTS[:3]:
        sol = ocp.solve(xp)
        grad, jg = jac(sol.z, xp)
        residual = np.asarray(grad).ravel() + np.asarray(jg).T @ sol.lam_g + sol.lam_z
        assert np.abs(residual).max() < 1e-8 * max(1.0, float(np.abs(np.asarray(grad)).max()))
        at_lower = np.isclose(sol.z, ocp.lbz) & np.isfinite(ocp.lbz)
        assert np.all(sol.lam_z[at_lower] <= 0.0)
