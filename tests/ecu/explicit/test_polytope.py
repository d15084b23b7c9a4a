"""H-polytope utilities: minimal representation, Chebyshev ball, vertices and volume."""

from __future__ import annotations

import numpy as np

from ecu.explicit import polytope as pt


def test_box_with_redundant_rows_reduces_to_its_faces():
    A, b = pt.box_rows(np.zeros(3), np.ones(3))
    extra_A = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])  # redundant, duplicate, touching
    extra_b = np.array([5.0, 2.0, 2.0])
    poly = pt.minimal(np.vstack([A, extra_A]), np.concatenate([b, extra_b]))
    assert poly is not None
    assert len(poly.b) == 6
    np.testing.assert_allclose(np.linalg.norm(poly.A, axis=1), 1.0)
    assert len(poly.vertices) == 8
    assert abs(poly.volume() - 1.0) < 1e-12
    np.testing.assert_allclose(poly.center, 0.5, atol=1e-9)
    assert abs(poly.radius - 0.5) < 1e-9


def test_cut_corner_keeps_the_cutting_row():
    A, b = pt.box_rows(np.zeros(2), np.ones(2))
    poly = pt.minimal(np.vstack([A, [[1.0, 1.0]]]), np.concatenate([b, [1.5]]))
    assert poly is not None and len(poly.b) == 5
    assert abs(poly.volume() - (1.0 - 0.125)) < 1e-12


def test_empty_and_thin_sets_are_rejected():
    A, b = pt.box_rows(np.zeros(2), np.ones(2))
    assert pt.minimal(np.vstack([A, [[1.0, 0.0]]]), np.concatenate([b, [-0.5]])) is None  # empty
    assert pt.minimal(np.vstack([A, [[1.0, 0.0]]]), np.concatenate([b, [1e-9]])) is None  # thinner than r_min
    assert pt.normalize(np.array([[0.0, 0.0]]), np.array([-1.0])) is None  # 0 <= -1


def test_zero_rows_are_dropped():
    A, b = pt.box_rows(np.zeros(2), np.ones(2))
    poly = pt.minimal(np.vstack([A, [[0.0, 0.0]]]), np.concatenate([b, [0.0]]))
    assert poly is not None and len(poly.b) == 4


def test_lp_redundancy_agrees_with_the_vertex_method():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(25, 3))
    b = rng.uniform(0.5, 1.5, size=25)
    poly = pt.minimal(A, b)
    assert poly is not None
    nb = pt.normalize(A, b)
    assert nb is not None
    redundant = pt.redundant_lp(*nb)
    assert int((~redundant).sum()) == len(poly.b)
