"""Distance matrices, ranked lists and class scatter against brute force and hand-computed cases."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from owks_cli.core.retrieval.distances import pairwise_distances, rank_order, ranked_list, scatter
from owks_cli.errors import ParameterError


def brute(X, f):
    n = len(X)
    return np.array([[f(X[i], X[j]) for j in range(n)] for i in range(n)])


def test_l1_against_brute_force_loop():
    X = np.random.default_rng(0).standard_normal((9, 7))
    D = pairwise_distances(X, "l1")
    np.testing.assert_allclose(D, brute(X, lambda a, b: sum(abs(a[k] - b[k]) for k in range(len(a)))),
                               rtol=1e-13, atol=1e-13)
    assert np.array_equal(D, D.T)
    assert np.all(np.diag(D) == 0)


def test_hand_cases_l1_l2():
    X = np.array([[0.0, 1.0], [3.0, -3.0]])
    # l1: |0-3| + |1+3| = 7; l2: sqrt(9 + 16) = 5
    np.testing.assert_allclose(pairwise_distances(X, "l1"), [[0, 7], [7, 0]])
    np.testing.assert_allclose(pairwise_distances(X, "l2"), [[0, 5], [5, 0]])


def test_chi2_hand_case_with_empty_bin():
    X = np.array([[2.0, 0.0, 1.0], [0.0, 0.0, 3.0], [2.0, 0.0, 1.0]])
    # rows 0, 1: 0.5 * ((2-0)^2/2 + 0 (0/0 := 0) + (1-3)^2/4) = 0.5 * (2 + 1) = 1.5; rows 0, 2 identical
    D = pairwise_distances(X, "chi2")
    np.testing.assert_allclose(D, [[0, 1.5, 0], [1.5, 0, 1.5], [0, 1.5, 0]])
    assert np.all(np.isfinite(D))


def test_chi2_against_brute_force_loop():
    X = np.random.default_rng(1).random((8, 5))
    X[:, 2] = 0  # a bin empty in every histogram
    X[3, 4] = X[5, 4] = 0

    def chi2(a, b):
        return 0.5 * sum((a[k] - b[k]) ** 2 / (a[k] + b[k]) for k in range(len(a)) if a[k] + b[k] > 0)

    D = pairwise_distances(X, "chi2")
    np.testing.assert_allclose(D, brute(X, chi2), rtol=1e-13, atol=1e-15)
    assert np.array_equal(D, D.T)


def test_l1_memory_stays_small_at_shrec_size():
    # N = 1200, b = 1000: an (N, N, b) temporary would be 11 GB; D itself is 11 MB.
    X = np.random.default_rng(2).random((1200, 1000))
    tracemalloc.start()
    D = pairwise_distances(X, "l1")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert D.shape == (1200, 1200)
    assert peak < 64 * 2**20
    i, j = 17, 1033
    assert D[i, j] == pytest.approx(np.abs(X[i] - X[j]).sum(), rel=1e-12)


def test_chi2_memory_is_bounded_by_rows():
    X = np.random.default_rng(3).random((300, 1000))
    tracemalloc.start()
    pairwise_distances(X, "chi2")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 300 * 1000 * 8 * 6  # a few copies of X, never 300 x 300 x 1000 (720 MB)


def test_distance_validation():
    with pytest.raises(ParameterError, match="metric"):
        pairwise_distances(np.ones((2, 2)), "cosine")
    with pytest.raises(ParameterError, match="non-negative"):
        pairwise_distances(np.array([[1.0, -1.0], [0.0, 1.0]]), "chi2")
    with pytest.raises(ParameterError, match="finite"):
        pairwise_distances(np.array([[np.inf, 0.0]]), "l1")
    with pytest.raises(ParameterError, match="2-D"):
        pairwise_distances(np.ones(3), "l1")


D5 = np.array([
    [0, 3, 1, 3, 2],
    [3, 0, 4, 1, 5],
    [1, 4, 0, 2, 2],
    [3, 1, 2, 0, 6],
    [2, 5, 2, 6, 0],
], dtype=float)


def test_ranked_list_order_ties_and_top():
    # query 0: 2(1) 4(2) 1(3) 3(3): tie 1/3 broken by lower index
    idx, dist = ranked_list(D5, 0)
    np.testing.assert_array_equal(idx, [2, 4, 1, 3])
    np.testing.assert_array_equal(dist, [1, 2, 3, 3])
    # query 2: 0(1) 3(2) 4(2) 1(4); top 2
    idx, dist = ranked_list(D5, 2, top=2)
    np.testing.assert_array_equal(idx, [0, 3])
    np.testing.assert_array_equal(dist, [1, 2])
    idx, _ = ranked_list(D5, 4, top=10)
    np.testing.assert_array_equal(idx, [0, 2, 1, 3])


def test_query_excluded_by_index_even_at_zero_distance():
    D = np.zeros((3, 3))
    np.testing.assert_array_equal(ranked_list(D, 1)[0], [0, 2])
    np.testing.assert_array_equal(rank_order(D), [[1, 2], [0, 2], [0, 1]])


def test_many_ties_against_python_sort():
    # 60 shapes, 3 distinct distances: long tied runs where an unstable sort would reorder
    n = 60
    D = np.random.default_rng(4).integers(0, 3, size=(n, n)).astype(float)
    order = rank_order(D)
    for q in range(n):
        expected = sorted((j for j in range(n) if j != q), key=lambda j: (D[q, j], j))
        np.testing.assert_array_equal(order[q], expected)
        np.testing.assert_array_equal(ranked_list(D, q)[0], expected)


def test_rows_with_and_without_ties_against_python_sort():
    # Distinct rows take the unstable sort, rows with one tie (or 0.0 beside -0.0) the stable one: all must match.
    n = 80
    rng = np.random.default_rng(5)
    D = rng.random((n, n))
    D[3, 10] = D[3, 50]
    D[7, [2, 9, 40]] = D[7, 60]
    D[11, 20], D[11, 5] = -0.0, 0.0
    D[12] = D[12, ::-1].copy()
    order = rank_order(D)
    for q in range(n):
        expected = sorted((j for j in range(n) if j != q), key=lambda j: (D[q, j], j))
        np.testing.assert_array_equal(order[q], expected)


def test_ranked_list_validation():
    with pytest.raises(ParameterError, match="query"):
        ranked_list(D5, 5)
    with pytest.raises(ParameterError, match="query"):
        ranked_list(D5, 1.0)
    with pytest.raises(ParameterError, match="top"):
        ranked_list(D5, 0, top=0)
    with pytest.raises(ParameterError, match="square"):
        ranked_list(D5[:, :4], 0)


def test_scatter_hand_case():
    labels = np.array(["a", "a", "a", "b", "b"])
    extra, intra = scatter(D5, labels, "a")
    # intra: pairs (0,1) 3, (0,2) 1, (1,2) 4 -> 8/3
    # extra: rows 0,1,2 x cols 3,4: 3 2 1 5 2 2 -> 15/6
    assert intra == pytest.approx(8 / 3)
    assert extra == pytest.approx(15 / 6)
    extra_b, intra_b = scatter(D5, labels, "b")
    assert intra_b == pytest.approx(6.0)
    assert extra_b == pytest.approx(15 / 6)


def test_scatter_validation():
    labels = np.array([0, 0, 0, 1, 2])
    with pytest.raises(ParameterError, match="at least 2"):
        scatter(D5, labels, 1)
    with pytest.raises(ParameterError, match="at least 2"):
        scatter(D5, labels, 7)
    with pytest.raises(ParameterError, match="whole collection"):
        scatter(D5, np.zeros(5), 0)
    with pytest.raises(ParameterError, match="labels"):
        scatter(D5, labels[:4], 0)


def test_emd_hand_cases_per_block():
    # One block: mass moved two bins costs 2, one bin costs 1 (cumulative sums [1,1,1] vs [0,0,1] and [0,1,1]).
    X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(pairwise_distances(X, "emd"), [[0, 2, 1], [2, 0, 1], [1, 1, 0]])
    # Two blocks of 2 bins: each block is its own histogram; the costs add up (1 + 0, 0 + 1, 1 + 1).
    Y = np.array([[1.0, 0.0, 0.5, 0.5], [0.0, 1.0, 0.5, 0.5], [1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0]])
    D = pairwise_distances(Y, "emd", block=2)
    assert D[0, 1] == 1.0 and D[0, 2] == 0.5 and D[0, 3] == 1.5
    assert pairwise_distances(Y, "emd").shape == (4, 4)


def test_emd_equals_scipy_wasserstein_for_histograms():
    from scipy.stats import wasserstein_distance

    rng = np.random.default_rng(3)
    H = rng.random((5, 10))
    H /= H.sum(axis=1, keepdims=True)
    D = pairwise_distances(H, "emd")
    bins = np.arange(10.0)
    for i in range(5):
        for j in range(5):
            assert D[i, j] == pytest.approx(wasserstein_distance(bins, bins, H[i], H[j]), rel=1e-12, abs=1e-15)


def test_emd_block_must_divide_the_length():
    with pytest.raises(ParameterError, match="block: expected a divisor"):
        pairwise_distances(np.ones((3, 10)), "emd", block=3)


@pytest.mark.parametrize("metric", ["l1", "l2", "chi2", "emd"])
def test_cross_distances_are_the_rows_of_the_pairwise_matrix(metric):
    from owks_cli.core.retrieval.distances import cross_distances

    rng = np.random.default_rng(3)
    X = rng.random((7, 12))
    D = pairwise_distances(X, metric, block=4)
    got = cross_distances(X[[2, 5]], X, metric, block=4)
    np.testing.assert_allclose(got, D[[2, 5]], rtol=1e-12, atol=1e-15)
    assert got.shape == (2, 7) and np.all(got[:, [2, 5]].diagonal() == 0)


def test_cross_distances_hand_computed_and_refusals():
    from owks_cli.core.retrieval.distances import cross_distances
    from owks_cli.errors import ParameterError

    X = np.array([[1.0, 0.0], [0.0, 1.0]])
    q = np.array([[0.5, 0.5]])
    assert cross_distances(q, X, "l1").tolist() == [[1.0, 1.0]]
    # chi2: 0.5 * (0.25 / 1.5 + 0.25 / 0.5) for each row
    np.testing.assert_allclose(cross_distances(q, X, "chi2"), [[0.5 * (0.25 / 1.5 + 0.25 / 0.5)] * 2])
    # emd of one 2-bin histogram: |cumsum difference| = |0.5 - 1| + |1 - 1|
    assert cross_distances(q, X, "emd").tolist() == [[0.5, 0.5]]
    with pytest.raises(ParameterError, match="length 2"):
        cross_distances(np.ones((1, 3)), X)


def test_compiled_passes_over_a_large_float32_collection_equal_the_plain_sums():
    from scipy.spatial.distance import cdist

    from owks_cli.core.retrieval.distances import COMPILED_SIZE, cross_distances

    rng = np.random.default_rng(5)
    X = rng.random((COMPILED_SIZE // 1000 + 1, 1000)).astype(np.float32)  # large enough for the compiled passes
    X[:, :10] = 0.0  # bins empty in both: chi2's 0/0 := 0
    Q = rng.random((2, 1000))
    Q[:, :10] = 0.0
    np.testing.assert_allclose(cross_distances(Q, X, "l1"), cdist(Q, X.astype(float), "cityblock"), rtol=1e-12)
    Xd = X.astype(float)
    plain = np.stack([0.5 * np.divide((q - Xd) ** 2, q + Xd, out=np.zeros_like(Xd), where=q + Xd > 0).sum(1)
                      for q in Q])
    np.testing.assert_allclose(cross_distances(Q, X, "chi2"), plain, rtol=1e-12)
    with pytest.raises(ParameterError, match="finite"):
        cross_distances(Q, np.where(X > 0.999, np.nan, X), "l1")
