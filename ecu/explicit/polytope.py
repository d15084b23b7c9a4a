"""H-polytopes ``{x : A x <= b}``: normalisation, Chebyshev ball, minimal representation, vertices, volume.

The mp-QP solver describes every critical region as an H-polytope. Rows are kept normalised
to unit 2-norm (so ``b_i - a_i x`` is a Euclidean distance and one tolerance fits every row),
and redundant rows are removed so that the evaluator tests as few half-planes as possible.

Redundancy is decided from the polytope's vertices: with a strictly interior point (the
Chebyshev centre, one LP through scipy's HiGHS ``linprog``) Qhull intersects the half-spaces
and reports which of them support a facet; a row that supports no facet is redundant. Where
Qhull cannot decide (very thin polytopes), one LP per row decides instead: row ``i`` is
redundant when ``max a_i x`` over the other rows does not exceed ``b_i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

ZERO_ROW = 1e-12  # a row with a smaller norm constrains nothing (or nothing feasible)
FEAS_TOL = 1e-9  # membership tolerance on normalised rows


@dataclass(frozen=True)
class Polytope:
    """A bounded, full-dimensional H-polytope in minimal form, with its vertices."""

    A: np.ndarray  # (m, n), unit rows, no redundant row
    b: np.ndarray  # (m,)
    center: np.ndarray  # Chebyshev centre
    radius: float  # Chebyshev radius
    vertices: np.ndarray  # (k, n)

    def contains(self, x: np.ndarray, tol: float = FEAS_TOL) -> bool:
        return bool(np.all(self.A @ x <= self.b + tol))

    def volume(self) -> float:
        return polytope_volume(self.vertices)


def normalize(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Unit-norm rows; zero rows dropped (or ``None`` when a zero row is violated: empty set)."""
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    norms = np.linalg.norm(A, axis=1)
    zero = norms < ZERO_ROW
    if np.any(b[zero] < -FEAS_TOL):
        return None
    keep = ~zero
    return A[keep] / norms[keep, None], b[keep] / norms[keep]


def box_rows(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2n rows of the box ``lo <= x <= hi``: ``x_i <= hi_i`` then ``-x_i <= -lo_i``."""
    n = len(lo)
    eye = np.eye(n)
    return np.vstack([eye, -eye]), np.concatenate([np.asarray(hi, float), -np.asarray(lo, float)])


def chebyshev(A: np.ndarray, b: np.ndarray, r_max: float = 1e3) -> tuple[np.ndarray, float]:
    """Centre and radius of the largest ball in ``A x <= b`` (rows unit norm); radius < 0 if empty."""
    m, n = A.shape
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_ub = np.hstack([A, np.ones((m, 1))])
    bounds = [(None, None)] * n + [(None, r_max)]
    res = linprog(c, A_ub=A_ub, b_ub=b, bounds=bounds, method="highs")
    if res.status != 0:
        return np.zeros(n), -1.0
    return res.x[:n], float(res.x[-1])


def redundant_lp(A: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Boolean mask of redundant rows, one LP per row (slow, exact; fallback for Qhull)."""
    m = len(b)
    redundant = np.zeros(m, dtype=bool)
    for i in range(m):
        keep = ~redundant
        keep[i] = False
        # relax row i a little so the LP stays bounded-feasible; maximise a_i x
        A_ub = np.vstack([A[keep], A[i]])
        b_ub = np.concatenate([b[keep], [b[i] + 1.0]])
        res = linprog(-A[i], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * A.shape[1], method="highs")
        if res.status == 0 and -res.fun <= b[i] + tol:
            redundant[i] = True
    return redundant


def minimal(A: np.ndarray, b: np.ndarray, r_min: float = 1e-7) -> Polytope | None:
    """Minimal representation of ``A x <= b`` or ``None`` when it is empty or thinner than ``r_min``.

    Duplicate rows are merged first (keeping the tighter one), then redundancy is decided from
    the half-space intersection (see the module docstring).
    """
    nb = normalize(A, b)
    if nb is None:
        return None
    A, b = nb
    A, b = _dedupe(A, b)
    center, radius = chebyshev(A, b)
    if radius < r_min:
        return None
    try:
        verts = _unique_rows(HalfspaceIntersection(np.hstack([A, -b[:, None]]), center).intersections)
        redundant = ~_supports_facet(A, b, verts)
    except (QhullError, ValueError):
        redundant = redundant_lp(A, b)
        verts = None
    A, b = A[~redundant], b[~redundant]
    if verts is None:
        try:
            verts = HalfspaceIntersection(np.hstack([A, -b[:, None]]), center).intersections
        except (QhullError, ValueError):
            return None
    return Polytope(A=A, b=b, center=center, radius=radius, vertices=_unique_rows(verts))


def polytope_volume(vertices: np.ndarray) -> float:
    try:
        return float(ConvexHull(vertices).volume)
    except (QhullError, ValueError):
        return 0.0


def _supports_facet(A: np.ndarray, b: np.ndarray, verts: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Rows tight at n affinely independent vertices, i.e. rows that carry a facet."""
    n = A.shape[1]
    slack = b[:, None] - A @ verts.T
    scale = max(1.0, float(np.abs(verts).max()))
    out = np.zeros(len(b), dtype=bool)
    for i in range(len(b)):
        pts = verts[slack[i] <= tol * scale]
        if len(pts) < n:
            continue
        d = pts[1:] - pts[0]
        sv = np.linalg.svd(d, compute_uv=False)
        out[i] = len(sv) >= n - 1 and sv[n - 2] > 1e-9 * scale
    return out


def _dedupe(A: np.ndarray, b: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Merge rows with (numerically) the same normal, keeping the smallest right-hand side."""
    order = np.lexsort(np.round(A, 9).T[::-1])
    keep: list[int] = []
    for i in order:
        if keep and np.max(np.abs(A[i] - A[keep[-1]])) < tol:
            if b[i] < b[keep[-1]]:
                keep[-1] = i
            continue
        keep.append(int(i))
    keep.sort()
    return A[keep], b[keep]


def _unique_rows(v: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    if len(v) == 0:
        return v
    key = np.round(v / tol) * tol
    _, idx = np.unique(key, axis=0, return_index=True)
    return v[np.sort(idx)]
