"""References (15)-(19), Mz,ref (16) and the state transformation (3.1.4) against the equations."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from ecu import references as ref
from ecu.config import DEFAULT_PATH, ControllerConfig
from hil.settings import load

CFG = load(ControllerConfig, DEFAULT_PATH)
E_MAX = math.radians(6.0)
A_MAX = math.radians(4.5)


def test_fx_ref_is_zero_for_the_sine_with_dwell():
    assert ref.fx_ref(CFG) == 0.0


@pytest.mark.parametrize(("v", "delta"), [(22.2, 0.05), (15.0, -0.12), (8.0, 0.3)])
def test_yaw_rate_references(v, delta):
    # (17) with Kus = 0.027 rad/g, L = 2.67 m; (18) with ay,max = 9.0; (19) with Cm = 1.6, Ck = 0.625.
    lin = v / (2.67 + 0.027 * v**2 / 9.81) * delta
    pmax = 9.0 / v
    want = 1.6 * pmax * 2.0 / math.pi * math.atan(0.625 * lin / pmax * math.pi / 2.0)
    assert ref.psidot_lin(v, delta, CFG) == pytest.approx(lin, rel=1e-14)
    assert ref.psidot_max(v, CFG) == pytest.approx(pmax, rel=1e-14)
    assert ref.psidot_ref(v, delta, CFG) == pytest.approx(want, rel=1e-14)
    # The blend never exceeds Cm * psidot_max and keeps the sign of the steering.
    assert abs(ref.psidot_ref(v, delta, CFG)) < 1.6 * pmax
    assert math.copysign(1.0, ref.psidot_ref(v, delta, CFG)) == math.copysign(1.0, delta)


def test_reference_is_linear_for_small_inputs():
    lin = ref.psidot_lin(22.2, 1e-4, CFG)
    assert ref.psidot_ref(22.2, 1e-4, CFG) == pytest.approx(lin, rel=1e-5)


@pytest.mark.parametrize(
    ("e", "alpha_r"),
    [(0.0, 0.0), (0.2, 0.0), (-0.3, 0.1), (0.05, -0.12), (-0.5, -0.2), (E_MAX * 0.99, A_MAX * 0.99)],
)
def test_mz_ref_matches_equation_16(e, alpha_r):
    n_e = max(0.0, abs(e) - E_MAX)
    n_a = max(0.0, abs(alpha_r) - A_MAX)
    # K_e = 1, K_alpha = 3, Usc,Mz = 3000 Nm, Nsc,e = e_max, Nsc,alpha = alpha_max (YAML).
    want = 1.0 * 3000.0 * n_e / E_MAX * e / E_MAX - 3.0 * 3000.0 * n_a / A_MAX * alpha_r / A_MAX
    assert ref.mz_ref(e, alpha_r, CFG) == pytest.approx(want, rel=1e-12, abs=1e-9)
    assert ref.violation_e(e, CFG) == pytest.approx(n_e, abs=1e-15)
    assert ref.violation_alpha_r(alpha_r, CFG) == pytest.approx(n_a, abs=1e-15)


def test_mz_ref_is_zero_inside_the_bounds_and_has_the_stabilising_sign():
    for e in np.linspace(-E_MAX, E_MAX, 7):
        for a in np.linspace(-A_MAX, A_MAX, 7):
            assert ref.mz_ref(float(e), float(a), CFG) == 0.0
    # Yaw rate below the reference (e > 0): a moment to the left.
    assert ref.mz_ref(2 * E_MAX, 0.0, CFG) > 0.0
    # Large positive rear slip (oversteer in a left turn): a moment to the right.
    assert ref.mz_ref(0.0, 2 * A_MAX, CFG) < 0.0


def test_symbolic_and_numeric_references_agree():
    e, a, v, d = (ca.SX.sym(n) for n in ("e", "a", "v", "d"))
    fun = ca.Function("r", [e, a, v, d], [ref.mz_ref(e, a, CFG), ref.psidot_ref(v, d, CFG)])
    for point in [(0.3, -0.1, 20.0, 0.1), (-0.05, 0.2, 12.0, -0.2), (0.0, 0.0, 22.2, 0.0)]:
        mz, pr = fun(*point)
        assert float(mz) == pytest.approx(ref.mz_ref(point[0], point[1], CFG), rel=1e-13, abs=1e-9)
        assert float(pr) == pytest.approx(ref.psidot_ref(point[2], point[3], CFG), rel=1e-13, abs=1e-15)


def test_state_transformation_round_trip():
    beta, psidot, v, delta = 0.03, 0.35, 21.0, 0.08
    xp = ref.xp_from_state(beta, psidot, v, delta, CFG)
    assert xp[0] == pytest.approx(ref.psidot_ref(v, delta, CFG) - psidot, rel=1e-14)
    assert xp[1] == pytest.approx(-beta + psidot * 1.57 / v, rel=1e-14)
    assert tuple(xp[2:]) == (v, delta)
    x, p = ref.state_from_xp(xp, CFG)
    np.testing.assert_allclose(x, [beta, psidot], rtol=1e-13)
    np.testing.assert_allclose(p, [v, delta])
