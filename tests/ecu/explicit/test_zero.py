"""Layer 0 (ecu/explicit/zero.py): its bound follows from the OCP, and it never hides braking."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from ecu import references
from ecu.explicit import artifact, local, synth, validation, zero
from ecu.ocp import Ocp

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def lm(ccfg) -> local.LocalModel:
    return local.LocalModel(Ocp(ccfg))


@pytest.fixture(scope="module")
def k(ccfg) -> dict[str, float]:
    block = zero.constants(ccfg)
    assert block is not None and set(block) == set(zero.KEYS)
    return block


@functools.cache
def _committed() -> artifact.Law:
    """The committed law, loaded (and validated) once for the module."""
    return artifact.load(synth.LAW_PATH)


def _points(n: int, seed: int, set_name: str) -> np.ndarray:
    return validation.sample(_committed(), set_name, n, seed)


def test_input_cost_is_the_quadratic_form(ccfg, lm):
    """V(u) - V(0) = ts Np (u'Hu - 2 Mz_ref w'u) when no slack is active at u or at 0 (Fx_ref = 0)."""
    assert references.fx_ref(ccfg) == 0.0
    h, w = zero.hessian(ccfg)
    assert np.all(np.linalg.eigvalsh(h) > 0.0)
    ts_np = ccfg.ocp.ts_s * ccfg.ocp.np_steps
    rng = np.random.default_rng(4)
    for xp in ([0.0, 0.0, 20.0, 0.0], [0.2, 0.0, 18.0, 0.0], [0.0, -0.1, 22.0, 0.0]):
        xp = np.array(xp)
        mz = float(references.mz_ref(xp[0], xp[1], ccfg))
        idx = lm.ocp.index
        for _ in range(5):
            u = rng.uniform(-300.0, 0.0, 4)
            z0, z1 = np.zeros(lm.ocp.nz), np.zeros(lm.ocp.nz)
            z1[idx.u] = u
            v0 = float(lm.ocp.cost_fn(z0, xp))
            v1 = float(lm.ocp.cost_fn(z1, xp))
            assert v1 - v0 == pytest.approx(ts_np * (u @ h @ u - 2.0 * mz * (w @ u)), rel=1e-9, abs=1e-15)


def test_free_response_cost_is_the_ocps(ccfg, lm, k):
    """V(0) of the OCP's own rollout = ts C0 + ts Np w_mz Mz_ref^2: same free response, slacks, Mz_ref."""
    w_mz = ccfg.weights.r_mz / ccfg.scaling.u_mz_nm**2
    ts, n = ccfg.ocp.ts_s, ccfg.ocp.np_steps
    checked = 0
    full = {**k, "r2_skip": math.inf}  # the whole horizon, however large the violation
    for x in np.vstack([_points(150, 5, "box"), _points(20, 6, "nominal")]):
        mz, c0 = zero.free_response(x, full)
        assert mz == pytest.approx(float(references.mz_ref(x[0], x[1], ccfg)), rel=1e-12, abs=1e-9)
        _, v0 = lm.point(np.zeros(4), x)
        assert ts * c0 + ts * n * w_mz * mz * mz == pytest.approx(v0, rel=1e-9, abs=1e-14)
        checked += c0 > 0.0
    assert checked > 20  # the free response leaves the soft bounds at many box points


def test_bound_holds_at_the_nlp_optimum(lm, k):
    """Every force of IPOPT's optimum is within the layer's bound (+ 1 N of interior-point residue)."""
    answered = 0
    for x in np.vstack([_points(60, 7, "box"), _points(20, 8, "nominal")]):
        sol = lm.ocp.solve(x)
        assert sol.success
        fr = zero.free_response(x, k)
        if fr is None:  # skipped: every bound beyond twice full force
            assert min(zero.wheel_bounds(x, {**k, "r2_skip": math.inf})) > 2.0 * 4882.0
            continue
        mz, c0 = fr
        r2 = c0 / k["np_steps"] + k["kappa"] * mz * mz
        for j, name in enumerate(zero.WHEELS):
            bound_j = abs(mz) * abs(k[f"a_{name}"]) + math.sqrt(r2 * k[f"h_{name}"])
            assert abs(sol.u0[j]) <= bound_j + 1.0, (x.tolist(), j, sol.u0.tolist(), bound_j)
        if zero.zero_move(x, k):
            answered += 1
            assert np.max(np.abs(sol.u0)) <= k["bound_n"] + 1.0
    assert answered >= 20


def test_nominal_driving_is_the_zero_move(lm):
    """Near-nominal states: the committed law gives exactly 0 N from layer 0, and the NLP agrees."""
    law = _committed()
    assert law.zero_move is not None
    for x in _points(40, 9, "nominal"):
        ev = law.evaluate(x)
        assert ev.flags & validation.FLAG_ZERO_MOVE and np.all(ev.u == 0.0) and ev.region == -1
        assert np.max(np.abs(lm.ocp.solve(x).u0)) <= 1.0
    # the point of the steady-cornering report (0.33 g): the NLP does not brake, nor does the law
    x = [-0.0008, -0.0039, 15.86, -0.045]
    assert np.all(law.evaluate(x).u == 0.0) and np.max(np.abs(lm.ocp.solve(x).u0)) <= 1.0


def test_no_layer_when_the_driver_brakes(ccfg):
    braking = dataclasses.replace(ccfg, references=dataclasses.replace(ccfg.references, ax_ref_mps2=-1.0))
    assert zero.constants(braking) is None


def test_layer_refuses_what_it_cannot_judge(k):
    bad = ([math.nan, 0.0, 20.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, -5.0, 0.0])
    bad += ([0.0, math.inf, 20.0, 0.0],)
    for x in bad:
        assert zero.force_bound(x, k) == math.inf and not zero.zero_move(x, k)
    assert not zero.zero_move([0.0, 0.0, 20.0, 0.0], None)
    assert zero.force_bound([0.0, 0.0, 20.0, 0.0], k) == 0.0  # straight ahead: the exact zero move
    far = [0.5, 0.0, 20.0, 0.0]  # far beyond the yaw-rate bound: the NLP brakes hard
    assert zero.force_bound(far, k) > 1000.0 and not zero.zero_move(far, k)
    assert zero.wheel_bounds(far, None) == (math.inf,) * 4


def test_limit_moves_only_what_exceeds_the_bound():
    u = [-100.0, -10.0, 5.0, -60.0]
    assert zero.limit(u, (50.0, 50.0, 50.0, math.inf))
    assert u == [-50.0, -10.0, 5.0, -60.0]
    assert not zero.limit(u, (math.inf,) * 4)


def test_artifact_block_round_trips_and_is_checked(tmp_path):
    law = _committed()
    again = artifact.from_mapping(
        {**law.to_mapping(), "law_hash": law.law_hash}, "law.json"
    )
    assert again.zero_move == law.zero_move and again.law_hash == law.law_hash
    bare = dataclasses.replace(law, zero_move=None)
    assert "zero_move" not in bare.to_mapping()
    obj = {**law.to_mapping()}
    obj["zero_move"] = {kk: v for kk, v in law.zero_move.items() if kk != "kappa"}
    obj["law_hash"] = artifact._hash(obj)
    with pytest.raises(artifact.LawError, match=r"zero_move\.kappa"):
        artifact.from_mapping(obj, "law.json")
    obj["zero_move"] = {**law.zero_move, "np_steps": 2.5}
    obj["law_hash"] = artifact._hash(obj)
    with pytest.raises(artifact.LawError, match=r"zero_move\.np_steps"):
        artifact.from_mapping(obj, "law.json")


def test_flops_count_the_horizon(k):
    assert zero.flops(3) == zero.FLOPS_SETUP + 3 * zero.FLOPS_PER_STEP + zero.FLOPS_BOUND


@pytest.fixture(scope="module")
def committed() -> artifact.Law:
    return _committed()


@pytest.mark.slow
def test_no_nuisance_braking_in_nominal_driving_on_10k_points(committed, lm):
    """10^4 near-nominal points, the compiled C law: where the NLP does not brake, neither does the law."""
    res = validation.validate(committed, lm, 10_000, seed=21, set_name="nominal", evaluator="c", workers=2)
    assert res.nlp_failures == 0 and res.no_output == 0
    assert res.nuisance_points == 0, res.to_json()
    assert res.missed_interventions == 0


@pytest.fixture(scope="module")
def box_10k(committed, lm) -> validation.ValidationResult:
    """10^4 box points against the compiled C law (only the slow tests use it)."""
    return validation.validate(committed, lm, 10_000, seed=22, set_name="box", evaluator="c", workers=2)


@pytest.mark.slow
def test_layer_0_hides_no_intervention_in_the_box_on_10k_points(box_10k):
    """Where the NLP brakes (> 1000 N) layer 0 never answers, and where it answers the NLP does not brake."""
    assert box_10k.nlp_braking_points > 5000 and box_10k.zero_move_points > 500
    assert box_10k.missed_zero_move == 0, box_10k.to_json()


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="the region law's accuracy (rho up to 0.4), not layer 0: where the NLP brakes a little "
    "(up to 50 N) beyond the reach of layer 0's bound the law still asks for more than 0.5 bar, and at "
    "a few points the law brakes less than 100 N where the NLP brakes more than 1000 N, or has no region",
)
def test_no_nuisance_and_no_missed_intervention_in_the_box_on_10k_points(box_10k):
    assert box_10k.nuisance_points == 0 and box_10k.missed_interventions == 0, box_10k.to_json()
