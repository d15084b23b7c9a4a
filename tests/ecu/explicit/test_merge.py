"""Region merging keeps a tiling and stays within its law tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from ecu.explicit import merge, mpqp


def random_qp(seed: int, n: int = 4, m: int = 10, p: int = 3) -> mpqp.MpQp:
    r = np.random.default_rng(seed)
    M = r.normal(size=(n, n))
    return mpqp.MpQp(
        H=M @ M.T + 0.5 * np.eye(n),
        f=r.normal(size=n),
        F=r.normal(size=(n, p)),
        G=r.normal(size=(m, n)),
        w=r.uniform(0.5, 1.5, size=m),
        S=0.5 * r.normal(size=(m, p)),
    )


@pytest.mark.parametrize("tol", [0.0, 0.3])
def test_merged_regions_tile_the_box_within_tolerance(tol):
    qp = random_qp(2)
    lo, hi = -np.ones(3), np.ones(3)
    sol = mpqp.solve(qp, lo, hi)
    f_scale = np.ones(2)
    regions = [(r.A, r.b, r.vertices, r.Z[:2], r.z0[:2]) for r in sol.regions]
    merged = merge.merge(regions, lo, hi, f_scale, tol)
    if tol == 0.0:
        # only regions with the same law on the first two variables may merge
        assert len(merged) <= len(regions)
    else:
        assert len(merged) < len(regions)
    rng = np.random.default_rng(1)
    for x in rng.uniform(lo, hi, size=(500, 3)):
        hits = [k for k, (A, b, _, _) in enumerate(merged) if np.all(A @ x <= b + 1e-9)]
        assert len(hits) == 1
        _, _, F, g = merged[hits[0]]
        exact = sol.regions[sol.locate(x)].z(x)[:2]
        assert np.max(np.abs(F @ x + g - exact)) <= tol + 1e-9
