"""The exact mp-QP solver against direct QP solves, including degenerate problems."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

from ecu.explicit import mpqp

P = 3  # parameters


def random_qp(seed: int, n: int = 4, m: int = 10) -> mpqp.MpQp:
    r = np.random.default_rng(seed)
    M = r.normal(size=(n, n))
    return mpqp.MpQp(
        H=M @ M.T + 0.5 * np.eye(n),
        f=r.normal(size=n),
        F=r.normal(size=(n, P)),
        G=r.normal(size=(m, n)),
        w=r.uniform(0.5, 1.5, size=m),
        S=0.5 * r.normal(size=(m, P)),
    )


def degenerate_licq(seed: int = 3) -> mpqp.MpQp:
    """Duplicated, scaled and combined rows: more active constraints than independent gradients."""
    qp = random_qp(seed, n=4, m=8)
    G, w, S = qp.G, qp.w, qp.S
    G2 = np.vstack([G, G[:2], 2.0 * G[2:3], G[3:4] + G[4:5]])
    w2 = np.concatenate([w, w[:2], 2.0 * w[2:3], w[3:4] + w[4:5]])
    S2 = np.vstack([S, S[:2], 2.0 * S[2:3], S[3:4] + S[4:5]])
    return mpqp.MpQp(qp.H, qp.f, qp.F, G2, w2, S2)


def degenerate_slack() -> mpqp.MpQp:
    """Soft constraints with quadratically penalised slacks: N >= 0 weakly active on whole regions."""
    H = np.diag([1.0, 2.0, 10.0, 10.0])
    G = np.array(
        [
            [1, 0.5, -1, 0],
            [0.3, -1, 0, -1],
            [0, 0, -1, 0],
            [0, 0, 0, -1],
            [1, 0, 0, 0],
            [-1, 0, 0, 0],
            [0, 1, 0, 0],
            [0, -1, 0, 0],
        ],
        dtype=float,
    )
    w = np.array([0.2, 0.2, 0, 0, 1, 1, 1, 1.0])
    S = np.zeros((8, P))
    S[0] = [2, 0, 0.5]
    S[1] = [0, -2, 0.5]
    F = 3.0 * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 0.0]])
    return mpqp.MpQp(H, np.zeros(4), F, G, w, S)


class QpOases:
    """Independent reference: qpOASES (primal active set) through CasADi."""

    def __init__(self, qp: mpqp.MpQp) -> None:
        self.qp = qp
        sp = {"h": ca.DM(np.ones_like(qp.H)).sparsity(), "a": ca.DM(np.ones_like(qp.G)).sparsity()}
        self.s = ca.conic("ref", "qpoases", sp, {"printLevel": "none", "error_on_fail": False})

    def solve(self, x: np.ndarray) -> np.ndarray | None:
        q = self.qp
        out = self.s(h=q.H, g=q.f + q.F @ x, a=q.G, lba=-np.inf, uba=q.w + q.S @ x)
        return np.asarray(out["x"]).ravel() if self.s.stats()["success"] else None


def kkt_enumeration(qp: mpqp.MpQp, x: np.ndarray) -> np.ndarray | None:
    """Exact reference for tiny problems: the unique KKT point, by trying every active set."""
    n, m = qp.nz, len(qp.w)
    g = qp.f + qp.F @ x
    rhs = qp.w + qp.S @ x
    for k in range(0, n + 1):
        for act in itertools.combinations(range(m), k):
            a = list(act)
            K = np.block([[qp.H, qp.G[a].T], [qp.G[a], np.zeros((k, k))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([-g, rhs[a]]))
            except np.linalg.LinAlgError:
                continue
            z, lam = sol[:n], sol[n:]
            if np.all(lam >= -1e-10) and np.all(qp.G @ z <= rhs + 1e-10):
                return z
    return None


def check(qp: mpqp.MpQp, ref, samples: int = 400, seed: int = 7):
    lo, hi = -np.ones(P), np.ones(P)
    sol = mpqp.solve(qp, lo, hi)
    rng = np.random.default_rng(seed)
    compared = 0
    for x in rng.uniform(lo, hi, size=(samples, P)):
        z_ref = ref(x)
        hits = [k for k, r in enumerate(sol.regions) if r.contains(x)]
        if z_ref is None:
            assert not hits, f"region found where the QP is infeasible, x = {x}"
            continue
        assert len(hits) == 1, f"x = {x} lies in {len(hits)} regions (gap or overlap)"
        np.testing.assert_allclose(sol.regions[hits[0]].z(x), z_ref, atol=1e-6, rtol=0)
        compared += 1
    return sol, compared


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_random_feasible_problems_match_qpoases_and_tile_the_box(seed):
    qp = random_qp(seed)
    sol, compared = check(qp, QpOases(qp).solve)
    assert compared == 400
    assert abs(sol.coverage - 1.0) < 1e-9
    assert len(sol.regions) > 5  # a problem with some structure, not a single region


def test_partly_infeasible_problem_covers_exactly_the_feasible_set():
    qp = random_qp(1)
    sol, compared = check(qp, QpOases(qp).solve)
    assert 0 < compared < 400
    assert sol.infeasible_points > 0 and sol.coverage < 1.0


def test_licq_violations_are_handled():
    qp = degenerate_licq()
    sol, compared = check(qp, lambda x: kkt_enumeration(qp, x), samples=250)
    assert compared == 250 and abs(sol.coverage - 1.0) < 1e-9
    # the duplicated constraints are active somewhere (otherwise the test would not test anything)
    assert any({0, 1, 2, 3, 4} & set(r.active) for r in sol.regions)


def test_weakly_active_constraints_are_handled():
    qp = degenerate_slack()
    sol, compared = check(qp, lambda x: kkt_enumeration(qp, x), samples=300)
    assert compared == 300 and abs(sol.coverage - 1.0) < 1e-9
    assert len(sol.regions) >= 5


def test_solution_in_physical_coordinates_of_an_offset_box():
    qp = random_qp(2)
    lo, hi = np.array([10.0, -0.01, 0.0]), np.array([10.5, 0.03, 200.0])
    # the same problem with x -> (x - c) / d, so that the box maps onto [-1, 1]^3
    c, d = 0.5 * (lo + hi), 0.5 * (hi - lo)
    shifted = mpqp.MpQp(qp.H, qp.f - qp.F @ (c / d), qp.F / d, qp.G, qp.w - qp.S @ (c / d), qp.S / d)
    sol = mpqp.solve(shifted, lo, hi)
    ref = QpOases(shifted)
    for x in np.random.default_rng(0).uniform(lo, hi, size=(100, P)):
        k = sol.locate(x)
        assert k >= 0
        np.testing.assert_allclose(sol.regions[k].z(x), ref.solve(x), atol=1e-6)


def test_equality_elimination_matches_the_equality_constrained_qp():
    r = np.random.default_rng(5)
    n, m, me = 6, 8, 2
    M = r.normal(size=(n, n))
    H, f, F = M @ M.T + np.eye(n), r.normal(size=n), r.normal(size=(n, P))
    G, w, S = r.normal(size=(m, n)), r.uniform(0.5, 1.5, m), 0.3 * r.normal(size=(m, P))
    E, e, T = r.normal(size=(me, n)), 0.1 * r.normal(size=me), 0.1 * r.normal(size=(me, P))
    red = mpqp.eliminate_equalities(H, f, F, G, w, S, E, e, T)
    sol = mpqp.solve(red.qp, -np.ones(P), np.ones(P))
    sp = {"h": ca.DM(np.ones((n, n))).sparsity(), "a": ca.DM(np.ones((m + me, n))).sparsity()}
    ref = ca.conic("ref", "qpoases", sp, {"printLevel": "none"})
    for x in r.uniform(-1, 1, size=(60, P)):
        out = ref(
            h=H,
            g=f + F @ x,
            a=np.vstack([G, E]),
            lba=np.concatenate([-np.inf * np.ones(m), e + T @ x]),
            uba=np.concatenate([w + S @ x, e + T @ x]),
        )
        k = sol.locate(x)
        assert k >= 0
        z = red.z(sol.regions[k].z(x), x)
        np.testing.assert_allclose(z, np.asarray(out["x"]).ravel(), atol=1e-6)
