"""Classical MDS: exact recovery of Euclidean configurations up to rigid motion, sign convention."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.retrieval.embedding import classical_mds
from owks_cli.errors import ParameterError


def euclid(P):
    return np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(-1))


@pytest.mark.parametrize("dim", [2, 3])
def test_recovers_points_up_to_rigid_motion(dim):
    rng = np.random.default_rng(dim)
    P = rng.standard_normal((15, dim)) * [3.0, 1.0, 0.5][:dim] + 7.0
    Y = classical_mds(euclid(P), dim=dim)
    assert Y.shape == (15, dim)
    np.testing.assert_allclose(euclid(Y), euclid(P), atol=1e-10)
    np.testing.assert_allclose(Y.mean(axis=0), 0, atol=1e-12)
    # Procrustes: centred P maps onto Y by an orthogonal matrix
    Pc = P - P.mean(axis=0)
    U, _, Vt = np.linalg.svd(Pc.T @ Y)
    np.testing.assert_allclose(Pc @ (U @ Vt), Y, atol=1e-10)


def test_line_is_recovered_with_positive_largest_entry():
    p = np.array([0.0, 1.0, 2.0, 10.0])
    Y = classical_mds(np.abs(p[:, None] - p[None, :]), dim=1)
    # centred positions are -3.25, -2.25, -1.25, 6.75; the largest magnitude (6.75) must be positive
    np.testing.assert_allclose(Y[:, 0], [-3.25, -2.25, -1.25, 6.75], atol=1e-12)


def test_axes_by_decreasing_variance_and_sign_convention():
    rng = np.random.default_rng(5)
    P = rng.standard_normal((20, 2)) * [5.0, 0.5]
    Y = classical_mds(euclid(P), dim=2)
    var = Y.var(axis=0)
    assert var[0] > var[1]
    for axis in Y.T:
        assert axis[np.argmax(np.abs(axis))] > 0


def test_missing_dimensions_are_zero():
    # equilateral triangle of side 1: two eigenvalues 1/2 (circumradius^2 * 3 / 2), the third 0
    D = 1.0 - np.eye(3)
    Y = classical_mds(D, dim=3)
    np.testing.assert_allclose(euclid(Y[:, :2]), D, atol=1e-12)
    np.testing.assert_allclose(Y[:, 2], 0, atol=1e-6)


def test_permutation_equivariant():
    # relabelling the shapes permutes the rows; the sign convention keeps the axes' orientation
    rng = np.random.default_rng(6)
    P = rng.standard_normal((10, 2)) * [2.0, 1.0]
    perm = rng.permutation(10)
    D = euclid(P)
    np.testing.assert_allclose(classical_mds(D[np.ix_(perm, perm)]), classical_mds(D)[perm], atol=1e-10)


def test_validation():
    with pytest.raises(ParameterError, match="symmetric"):
        classical_mds(np.array([[0, 1, 2], [1, 0, 1], [3, 1, 0]], dtype=float))
    with pytest.raises(ParameterError, match="dim"):
        classical_mds(np.zeros((3, 3)), dim=4)
    with pytest.raises(ParameterError, match="dim"):
        classical_mds(np.zeros((3, 3)), dim=0)
    with pytest.raises(ParameterError, match="square"):
        classical_mds(np.zeros((3, 2)))
