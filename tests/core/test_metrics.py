"""Retrieval metrics against hand-computed rankings (every expected value is worked out in comments)."""

from __future__ import annotations

from math import log2

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from owks_cli.core.retrieval.metrics import METRIC_NAMES, per_query_metrics, pr_curve, retrieval_metrics
from owks_cli.errors import ParameterError


def sym(n, upper):
    """Symmetric (n, n) matrix with zero diagonal from {(i, j): d} for i < j."""
    D = np.zeros((n, n))
    for (i, j), d in upper.items():
        D[i, j] = D[j, i] = d
    return D


# Six shapes, classes A = {0, 1, 2} and B = {3, 4, 5}; C = 2 for every query, N - 1 = 5.
SIX = sym(6, {
    (0, 1): 3, (0, 2): 1, (0, 3): 2, (0, 4): 8, (0, 5): 9,
    (1, 2): 7, (1, 3): 4, (1, 4): 5, (1, 5): 6,
    (2, 3): 10, (2, 4): 11, (2, 5): 12,
    (3, 4): 2, (3, 5): 14,
    (4, 5): 13,
})
SIX_LABELS = np.array(["A", "A", "A", "B", "B", "B"])
# Ranked lists (distance in brackets) and relevance G:
# q0: 2(1) 3(2) 1(3) 4(8) 5(9)          G = 1 0 1 0 0
# q1: 0(3) 3(4) 4(5) 5(6) 2(7)          G = 1 0 0 0 1
# q2: 0(1) 1(7) 3(10) 4(11) 5(12)       G = 1 1 0 0 0
# q3: 0(2) 4(2) 1(4) 2(10) 5(14)        G = 0 1 0 0 1   (tie 0/4 at 2: lower index 0 first)
# q4: 3(2) 1(5) 0(8) 2(11) 5(13)        G = 1 0 0 0 1
# q5: 1(6) 0(9) 2(12) 4(13) 3(14)       G = 0 0 0 1 1
# FT looks at the top 2, ST at the top min(4, 5) = 4, E at the top min(32, 5) = 5 where every query has
# both hits: E = 2 / (32/2 + 2/2) = 2/17. DCG divides by the ideal 1 + 1/log2(2) = 2.
L3, L4, L5 = log2(3), log2(4), log2(5)
SIX_EXPECTED = {
    "NN": [1, 1, 1, 0, 1, 0],
    "FT": [0.5, 0.5, 1, 0.5, 0.5, 0],
    "ST": [1, 0.5, 1, 0.5, 0.5, 0.5],
    "E": [2 / 17] * 6,
    "DCG": [(1 + 1 / L3) / 2, (1 + 1 / L5) / 2, 1.0, (1 + 1 / L5) / 2, (1 + 1 / L5) / 2, (1 / L4 + 1 / L5) / 2],
}


def test_six_shapes_per_query_by_hand():
    per = per_query_metrics(SIX, SIX_LABELS)
    for k in METRIC_NAMES:
        np.testing.assert_allclose(per[k], SIX_EXPECTED[k], rtol=0, atol=1e-12, err_msg=k)


def test_six_shapes_averages_by_hand():
    m = retrieval_metrics(SIX, SIX_LABELS)
    # NN 4/6, FT 3/6, ST 4/6, E 2/17; DCG the mean of the column above
    assert m["NN"] == pytest.approx(2 / 3)
    assert m["FT"] == pytest.approx(0.5)
    assert m["ST"] == pytest.approx(2 / 3)
    assert m["E"] == pytest.approx(2 / 17)
    dcg = ((1 + 1 / L3) / 2 + 3 * (1 + 1 / L5) / 2 + 1 + (1 / L4 + 1 / L5) / 2) / 6
    assert m["DCG"] == pytest.approx(dcg)  # = 0.7366...
    assert m["n_queries"] == 6 and m["n_skipped"] == 0


def test_six_shapes_pr_curve_by_hand():
    recall, precision = pr_curve(SIX, SIX_LABELS)
    np.testing.assert_allclose(recall, np.arange(1, 21) / 20)
    # points (1/2, 1/r_1), (1, 2/r_2) with hit ranks: q0 (1,3) q1 (1,5) q2 (1,2) q3 (2,5) q4 (1,5) q5 (4,5)
    at_half = (1 + 1 + 1 + 1 / 2 + 1 + 1 / 4) / 6  # 0.7917, also every level below 1/2
    at_one = (2 / 3 + 2 / 5 + 1 + 2 / 5 + 2 / 5 + 2 / 5) / 6  # 0.5444
    np.testing.assert_allclose(precision[:10], at_half)
    assert precision[19] == pytest.approx(at_one)
    assert precision[14] == pytest.approx((at_half + at_one) / 2)  # recall 3/4: midway, linear
    assert precision[11] == pytest.approx(at_half + 0.2 * (at_one - at_half))  # recall 0.6


def test_ties_class_of_two_and_singleton():
    # Points on a line, D = |p_i - p_j|; classes x = {0, 1}, y = {2, 3, 4}, z = {5} (skipped, C = 0).
    p = np.array([0.0, 10, 1, 2, 3, 100])
    D = np.abs(p[:, None] - p[None, :])
    labels = ["x", "x", "y", "y", "y", "z"]
    # q0 (C=1): 2(1) 3(2) 4(3) 1(10) 5   -> hit at rank 4: NN 0, FT 0, ST(top 2) 0, E 2/33, DCG 1/log2 4
    # q1 (C=1): 4(7) 3(8) 2(9) 0(10) 5   -> same
    # q2 (C=2): 0(1) 3(1) 4(2) 1 5       -> tie 0/3: 0 first; G 0 1 1: NN 0, FT 1/2, ST 1, E 2/17,
    #                                        DCG (1/log2 2 + 1/log2 3) / 2
    # q3 (C=2): 2(1) 4(1) 0(2) 1 5       -> G 1 1: all 1 except E 2/17
    # q4 (C=2): 3(1) 2(2) 0(3) 1 5       -> G 1 1: same as q3
    per = per_query_metrics(D, labels)
    nan = np.nan
    np.testing.assert_allclose(per["NN"], [0, 0, 0, 1, 1, nan])
    np.testing.assert_allclose(per["FT"], [0, 0, 0.5, 1, 1, nan])
    np.testing.assert_allclose(per["ST"], [0, 0, 1, 1, 1, nan])
    np.testing.assert_allclose(per["E"], [2 / 33, 2 / 33, 2 / 17, 2 / 17, 2 / 17, nan])
    np.testing.assert_allclose(per["DCG"], [0.5, 0.5, (1 + 1 / L3) / 2, 1, 1, nan])
    m = retrieval_metrics(D, labels)
    assert m["n_queries"] == 5 and m["n_skipped"] == 1
    assert m["NN"] == pytest.approx(2 / 5)
    assert m["ST"] == pytest.approx(3 / 5)
    assert m["E"] == pytest.approx((2 * 2 / 33 + 3 * 2 / 17) / 5)


def test_all_ties_rank_by_index_and_exclude_query_by_index():
    # D = 0 everywhere: every ranking is the other indices in increasing order.
    D = np.zeros((4, 4))
    labels = [0, 1, 0, 1]  # C = 1
    # q0: 1 2 3 -> G 0 1 0 ; q1: 0 2 3 -> G 0 0 1 ; q2: 0 1 3 -> G 1 0 0 ; q3: 0 1 2 -> G 0 1 0
    per = per_query_metrics(D, labels)
    np.testing.assert_array_equal(per["NN"], [0, 0, 1, 0])
    np.testing.assert_array_equal(per["FT"], [0, 0, 1, 0])
    np.testing.assert_array_equal(per["ST"], [1, 0, 1, 1])  # top min(2, 3) = 2
    np.testing.assert_allclose(per["DCG"], [1, 1 / L3, 1, 1])  # hit at rank 2 -> 1/log2 2 = 1


def perfect_D(labels):
    labels = np.asarray(labels)
    return (labels[:, None] != labels[None, :]).astype(float)


def test_perfect_ranking():
    labels = np.repeat(np.arange(3), [2, 3, 5])
    per = per_query_metrics(perfect_D(labels), labels)
    for k in ("NN", "FT", "ST", "DCG"):
        np.testing.assert_allclose(per[k], 1.0, err_msg=k)
    C = np.repeat([1, 2, 4], [2, 3, 5])
    np.testing.assert_allclose(per["E"], 2 * C / (32 + C))  # full recall, P = C/32
    recall, precision = pr_curve(perfect_D(labels), labels)
    np.testing.assert_allclose(precision, 1.0)


def test_shrec15_layout_e_bound():
    # 50 classes x 24, perfect D: C = 23, P = 23/32, R = 1, E = 2 * 23 / (32 + 23) = 46/55 = 0.8364
    labels = np.repeat(np.arange(50), 24)
    m = retrieval_metrics(perfect_D(labels), labels)
    assert m["E"] == pytest.approx(46 / 55)
    assert m["NN"] == m["FT"] == m["ST"] == 1.0
    assert m["DCG"] == pytest.approx(1.0)
    assert m["n_queries"] == 1200


def test_reversed_ranking():
    # Two classes of 3; within-class distance 2, across 1: every query sees the 3 others first.
    labels = np.array([0, 0, 0, 1, 1, 1])
    D = np.where(labels[:, None] == labels[None, :], 2.0, 1.0)
    np.fill_diagonal(D, 0)
    m = retrieval_metrics(D, labels)
    # G = 0 0 0 1 1: NN 0, FT 0, ST(top 4) 1/2, E 2/17, DCG (1/log2 4 + 1/log2 5) / 2
    assert m["NN"] == 0 and m["FT"] == 0
    assert m["ST"] == pytest.approx(0.5)
    assert m["E"] == pytest.approx(2 / 17)
    assert m["DCG"] == pytest.approx((1 / L4 + 1 / L5) / 2)
    # PR points (1/2, 1/4), (1, 2/5): below 1/2 flat at 1/4, then linear
    _, precision = pr_curve(D, labels)
    np.testing.assert_allclose(precision[:10], 0.25)
    assert precision[19] == pytest.approx(0.4)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 40))
def test_bounds_on_random_matrices(seed, n):
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 4, size=n)
    D = rng.random((n, n))
    per = per_query_metrics(D, labels)
    C = np.bincount(labels)[labels] - 1
    ok = C > 0
    for k in METRIC_NAMES:
        assert np.all(np.isnan(per[k][~ok]))
        assert np.all((per[k][ok] >= 0) & (per[k][ok] <= 1 + 1e-12)), k
    assert np.all(per["FT"][ok] <= per["ST"][ok])
    assert np.all(per["E"][ok] <= 2 * C[ok] / (32 + C[ok]) + 1e-12)


def test_invariant_to_relabelling_and_monotone_transform():
    rng = np.random.default_rng(3)
    D = rng.random((12, 12))
    labels = np.repeat([0, 1, 2], 4)
    a = retrieval_metrics(D, labels)
    b = retrieval_metrics(np.exp(3 * D), np.array(["c", "b", "a"])[labels])
    assert a == b


def test_validation():
    with pytest.raises(ParameterError, match="square"):
        retrieval_metrics(np.zeros((3, 4)), [0, 0, 1])
    with pytest.raises(ParameterError, match="finite"):
        retrieval_metrics(np.array([[0, np.nan], [1, 0]]), [0, 0])
    with pytest.raises(ParameterError, match="labels"):
        retrieval_metrics(np.zeros((3, 3)), [0, 0])
    with pytest.raises(ParameterError, match="2 or more"):
        retrieval_metrics(np.zeros((3, 3)), [0, 1, 2])
    with pytest.raises(ParameterError, match="2 or more"):
        pr_curve(np.zeros((3, 3)), [0, 1, 2])
    with pytest.raises(ParameterError, match="n_levels"):
        pr_curve(np.zeros((3, 3)), [0, 0, 1], n_levels=0)


@pytest.mark.parametrize("levels", [None, 4])
def test_counted_ranks_are_the_sorted_ranks(levels, monkeypatch):
    """Small classes' members counted into place give the relevance the stable sort gives, ties (a few distance levels,
    the query's own distance among them) included; the metrics are then the same bit for bit."""
    from owks_cli.core.retrieval import metrics

    rng = np.random.default_rng(3)
    N = 61
    D = rng.random((N, N)) if levels is None else rng.integers(0, levels, (N, N)).astype(float)
    labels = rng.integers(0, 7, N)
    counted = metrics.Queries(labels)
    scores = metrics.retrieval_metrics(D, labels)
    monkeypatch.setattr(metrics, "COUNTED_CLASS", 0)
    sorted_ = metrics.Queries(labels)
    assert counted.counted and not sorted_.counted
    np.testing.assert_array_equal(counted.relevance(D), sorted_.relevance(D))
    assert metrics.retrieval_metrics(D, labels) == scores


@pytest.mark.parametrize("levels", [None, 4])
def test_counted_external_ranks_are_the_sorted_ranks(levels, monkeypatch):
    """The same for queries from outside the collection (every shape ranked, none excluded), with a class the
    collection lacks among the queries'."""
    from owks_cli.core.retrieval import metrics

    rng = np.random.default_rng(4)
    D = rng.random((23, 41)) if levels is None else rng.integers(0, levels, (23, 41)).astype(float)
    labels, query_labels = rng.integers(0, 6, 41), rng.integers(0, 7, 23)
    counted = metrics.ExternalQueries(query_labels, labels)
    scores = metrics.external_query_metrics(D, query_labels, labels)
    monkeypatch.setattr(metrics, "COUNTED_CLASS", 0)
    sorted_ = metrics.ExternalQueries(query_labels, labels)
    assert counted.counted and not sorted_.counted
    np.testing.assert_array_equal(counted.relevance(D), sorted_.relevance(D))
    again = metrics.external_query_metrics(D, query_labels, labels)
    for name in metrics.METRIC_NAMES:
        np.testing.assert_array_equal(again[0][name], scores[0][name])
    np.testing.assert_array_equal(again[1][1], scores[1][1])


def test_queries_score_only_what_is_asked_the_same_bits():
    """A collection's Queries, reused over matrices and asked for some scores, give retrieval_metrics' values of
    those scores exactly; an unknown score or a matrix of another size is refused."""
    from owks_cli.core.retrieval.metrics import Queries

    rng = np.random.default_rng(5)
    labels = rng.integers(0, 6, 40)
    queries = Queries(labels)
    for _ in range(3):
        D = rng.random((40, 40))
        full = retrieval_metrics(D, labels)
        part = queries.mean(D, ("FT", "DCG"))
        assert set(part) == {"FT", "DCG", "n_queries", "n_skipped"}
        assert (part["FT"], part["DCG"], part["n_queries"]) == (full["FT"], full["DCG"], full["n_queries"])
    with pytest.raises(ParameterError, match="names"):
        queries.mean(D, ("MAP",))
    with pytest.raises(ParameterError, match=r"D: expected shape \(40, 40\)"):
        queries.mean(D[:39, :39])


def test_external_queries_hand_computed():
    """Two queries from outside a 5-shape collection (classes a a a b b), worked out by hand."""
    from owks_cli.core.retrieval.metrics import external_query_metrics

    labels = np.array(["a", "a", "a", "b", "b"])
    D = np.array([[0.1, 0.5, 0.3, 0.2, 0.9],   # class a: ranks a b a a b -> hits at ranks 1, 3, 4
                  [0.4, 0.1, 0.2, 0.3, 0.0]])  # class c: not in the collection
    per, (recall, precision) = external_query_metrics(D, np.array(["a", "c"]), labels)
    assert per["NN"][0] == 1.0 and per["FT"][0] == pytest.approx(2 / 3) and per["ST"][0] == 1.0
    assert per["E"][0] == pytest.approx(2 * 3 / (32 + 3))
    dcg = (1 + 1 / np.log2(3) + 1 / np.log2(4)) / (1 + 1 / np.log2(2) + 1 / np.log2(3))
    assert per["DCG"][0] == pytest.approx(dcg)
    assert all(np.isnan(per[k][1]) for k in per)  # C = 0: skipped
    # PR of query 0: points (1/3, 1), (2/3, 2/3), (1, 3/4); recall 0.5 interpolates between the first two
    assert precision[np.argmin(abs(recall - 0.5))] == pytest.approx(1 + (0.5 - 1 / 3) / (1 / 3) * (2 / 3 - 1))


def test_ft_margins_by_hand():
    from owks_cli.core.retrieval.metrics import ExternalQueries, Queries

    D = np.array([[0, 1, 3, 5], [1, 0, 2, 0.5], [3, 2, 0, 4], [5, 0.5, 4, 0]], float)
    # (nearest stranger - farthest class mate) / median of the other three, row by row
    expected = [(3 - 1) / 3, (0.5 - 1) / 1, (2 - 4) / 3, (0.5 - 4) / 4]
    assert np.allclose(Queries([0, 0, 1, 1]).margins(D), expected)
    # positive exactly where the first tier holds every class mate
    ft = per_query_metrics(D, [0, 0, 1, 1])["FT"]
    assert ((Queries([0, 0, 1, 1]).margins(D) > 0) == (ft == 1)).all()
    # a shape alone in its class has no margin
    assert np.isnan(Queries([0, 0, 1]).margins(D[:3, :3])[2])
    # an outside query ranks every shape, none excluded; one whose class is absent has none
    external = ExternalQueries([0, 2], [0, 0, 1]).margins(np.array([[1, 2, 1.5], [1, 1, 1]], float))
    assert np.isclose(external[0], (1.5 - 2) / 1.5) and np.isnan(external[1])
    with pytest.raises(ParameterError, match="D: expected shape"):
        Queries([0, 0, 1]).margins(D)
