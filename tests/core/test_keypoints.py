"""Keypoints: two-ring adjacency by hand and by brute force, strict local maxima on a grid and a sphere."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.signatures.keypoints import local_maxima, two_ring
from owks_cli.errors import ParameterError

# A closed hexagonal fan around vertex 0 (rim 1..6), vertex 7 glued onto rim edge (1, 2), vertex 8 unused.
FAN = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [0, 5, 6], [0, 6, 1], [1, 7, 2]])


def grid(nu=7, nv=7):
    """nu x nv vertex grid, vertex (i, j) = i * nv + j, cells split along the (i, j)-(i+1, j+1) diagonal."""
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def test_two_ring_by_hand():
    R = two_ring(FAN, 9)
    assert R.dtype == bool and R.shape == (9, 9)
    rings = {i: set(R[i].indices.tolist()) for i in range(9)}
    assert rings[0] == {1, 2, 3, 4, 5, 6, 7}
    assert rings[7] == {1, 2} | {0, 3, 6}  # one-ring, then through 1 (0, 6) and 2 (0, 3)
    assert rings[4] == {0, 3, 5} | {1, 2, 6}
    assert rings[8] == set()
    assert (R != R.T).nnz == 0 and not R.diagonal().any()


def test_two_ring_matches_brute_force(sphere3):
    _, F = sphere3
    n = F.max() + 1
    one = [set() for _ in range(n)]
    for f in F:
        for a in f:
            one[a].update(int(b) for b in f if b != a)
    R = two_ring(F, n)
    for i in range(0, n, 7):
        expected = set(one[i]).union(*(one[j] for j in one[i])) - {i}
        assert set(R[i].indices.tolist()) == expected


def test_grid_single_peak_plateau_and_edge_distance():
    F = grid()
    at = lambda i, j: i * 7 + j  # noqa: E731
    values = np.zeros(49)
    values[at(3, 3)] = 1.0
    np.testing.assert_array_equal(local_maxima(values, F), [at(3, 3)])
    values[at(3, 4)] = 1.0  # a tie with a neighbour: strict inequality fails for both
    assert local_maxima(values, F).size == 0
    # (2, 2) and (4, 4) are 2 edges apart along the diagonals; (2, 4) and (4, 2) are 4 edges apart.
    values = np.zeros(49)
    values[[at(2, 2), at(4, 4)]] = [2.0, 1.0]
    np.testing.assert_array_equal(local_maxima(values, F), [at(2, 2)])
    values = np.zeros(49)
    values[[at(2, 4), at(4, 2)]] = [2.0, 1.0]
    out = local_maxima(values, F)
    np.testing.assert_array_equal(out, [at(2, 4), at(4, 2)])
    assert out.dtype == np.int64


def test_unused_vertex_is_never_a_keypoint():
    values = np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 5.0])
    np.testing.assert_array_equal(local_maxima(values, FAN), [0])


def test_sphere_fields_with_known_maxima(sphere3):
    V, F = sphere3
    a = 17
    # A linear height field peaks only at the vertex it points to.
    np.testing.assert_array_equal(local_maxima(V @ V[a], F), [a])
    # (v . a)^2 peaks at a and its antipode (the icosphere is centrally symmetric).
    anti = int(np.argmin(np.linalg.norm(V + V[a], axis=1)))
    assert np.linalg.norm(V[anti] + V[a]) < 1e-12
    np.testing.assert_array_equal(local_maxima((V @ V[a]) ** 2, F), sorted([a, anti]))


def test_argument_checks():
    with pytest.raises(ParameterError, match="F"):
        two_ring(FAN, 5)
    with pytest.raises(ParameterError, match="F"):
        two_ring(FAN.astype(float), 9)
    with pytest.raises(ParameterError, match="values"):
        local_maxima(np.ones((9, 1)), FAN)
    with pytest.raises(ParameterError, match="F"):
        local_maxima(np.ones(5), FAN)


@pytest.mark.parametrize("levels", [None, 3, 20])
def test_local_maxima_are_the_definition_over_the_two_ring(sphere3, levels):
    """The maxima found through the one-ring twice are exactly the vertices above everything in their two-ring
    (two_ring, checked by brute force above), also when many values tie (a few levels)."""
    V, F = sphere3
    rng = np.random.default_rng(5)
    values = rng.random(len(V)) if levels is None else rng.integers(0, levels, len(V)).astype(float)
    R = two_ring(F, len(V))
    expected = [s for s in range(len(V)) if R[s].nnz and values[s] > values[R[s].indices].max()]
    np.testing.assert_array_equal(local_maxima(values, F), expected)
    assert len(expected) > 0 or levels == 3
