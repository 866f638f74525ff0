"""Retrieval metrics NN, FT, ST, E, DCG and the PR curve: Princeton Shape Benchmark definitions (docs/method.md §10).

Every query ranks all *other* shapes by ascending dissimilarity (the query excluded by index, ties
broken by the lower shape index: stable argsort). With ``C`` = size of the query's class minus 1 and
``N`` shapes, ``G_r = 1`` when rank ``r`` (1-based) is in the query's class:

- NN = G_1.
- FT = (hits in the top C) / C; ST = (hits in the top min(2C, N-1)) / C.
- E = 2 / (1/P + 1/R) over the top min(32, N-1), with P = hits / 32 and R = hits / C, so
  E = 2 hits / (32 + C), 0 when hits = 0. P divides by 32 even when N-1 < 32, hence E <= 2C / (32 + C).
- DCG = (G_1 + sum_{r=2}^{N-1} G_r / log2 r) / (1 + sum_{r=2}^{C} 1 / log2 r).

Queries whose class has a single member (C = 0) have no relevant shape; they are skipped (NaN per
query) and left out of every average.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.retrieval.distances import check_distance_matrix, rank_order
from owks_cli.errors import ParameterError, check_int

#: Keys of :func:`retrieval_metrics`' scores, in the order of the paper's tables.
METRIC_NAMES = ("NN", "FT", "ST", "E", "DCG")

#: Length of the ranked list the E-measure looks at.
E_DEPTH = 32
#: Classes up to this size have their members' ranks counted (:mod:`owks_cli.core.retrieval.ranks`), larger ones
#: sorted: counting costs ``N`` comparisons per class mate, a sort ``log N`` per shape.
COUNTED_CLASS = 32


def _relevance(D, labels) -> tuple[np.ndarray, np.ndarray]:
    """(N, N-1) bool ``G`` (rank r-1 of query q relevant) and (N,) int ``C`` (class size minus 1)."""
    D, labels = check_distance_matrix(D, labels)
    if labels is None:
        raise ParameterError("labels: expected an (N,) array of class labels, got None")
    _, codes, counts = np.unique(labels, return_inverse=True, return_counts=True)
    codes = codes.reshape(-1)
    if counts.max() <= COUNTED_CLASS:
        from owks_cli.core.retrieval.ranks import mark_class_mates  # here: the command line starts without numba

        G = np.zeros((len(codes), len(codes) - 1), dtype=bool)
        mark_class_mates(np.ascontiguousarray(D), codes, G)
    else:
        G = codes[rank_order(D)] == codes[:, None]
    return G, counts[codes] - 1


def per_query_metrics(D, labels) -> dict[str, np.ndarray]:
    """NN, FT, ST, E and DCG of every query, (N,) arrays, NaN for queries whose class has one member.

    Parameters
    ----------
    D : (N, N) float array, dissimilarities (row = query), finite; symmetry not required
    labels : (N,) array of class labels (any comparable type)

    Returns
    -------
    dict with keys ``METRIC_NAMES``, each an (N,) float array; see the module docstring for definitions.
    """
    G, C = _relevance(D, labels)
    n_ranked = G.shape[1]  # N - 1
    valid = C > 0
    Cv = np.maximum(C, 1)  # placeholder for skipped queries, masked to NaN below
    hits = np.cumsum(G, axis=1)
    q = np.arange(G.shape[0])
    gain = np.ones(n_ranked)
    gain[1:] = 1.0 / np.log2(np.arange(2, n_ranked + 1))
    ideal = np.cumsum(gain)  # ideal[C-1] = 1 + sum_{r=2}^{C} 1/log2 r
    out = {
        "NN": G[:, 0].astype(float),
        "FT": hits[q, Cv - 1] / Cv,
        "ST": hits[q, np.minimum(2 * Cv, n_ranked) - 1] / Cv,
        "E": 2.0 * hits[:, min(E_DEPTH, n_ranked) - 1] / (E_DEPTH + Cv),
        "DCG": (G @ gain) / ideal[Cv - 1],
    }
    for v in out.values():
        v[~valid] = np.nan
    return out


def retrieval_metrics(D, labels) -> dict[str, float | int]:
    """Averages over queries of NN, FT, ST, E and DCG (each in [0, 1], higher is better).

    Parameters
    ----------
    D : (N, N) float array, dissimilarities (row = query), finite
    labels : (N,) array of class labels

    Returns
    -------
    dict with ``METRIC_NAMES`` (floats), ``"n_queries"`` (queries averaged) and ``"n_skipped"``
    (queries whose class has a single member, C = 0).
    """
    per = per_query_metrics(D, labels)
    valid = ~np.isnan(per["NN"])
    n_valid = int(valid.sum())
    if n_valid == 0:
        raise ParameterError("labels: expected at least one class with 2 or more members, got none")
    out: dict[str, float | int] = {k: float(per[k][valid].mean()) for k in METRIC_NAMES}
    out["n_queries"] = n_valid
    out["n_skipped"] = int((~valid).sum())
    return out


def pr_curve(D, labels, n_levels: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Precision at recall levels j / n_levels (j = 1..n_levels), interpolated per query, averaged over queries.

    Interpolation: a query with C relevant shapes reaches its k-th hit at rank r_k, giving the point
    (recall k/C, precision k/r_k), k = 1..C (every shape is ranked, so recall reaches 1). Precision at a
    recall level is the linear interpolation, in recall, between the two points around it; levels below
    the first point's recall 1/C take the first hit's precision 1/r_1 (``numpy.interp``). No
    "maximum precision to the right" envelope is applied. Queries with C = 0 are skipped.

    Parameters
    ----------
    D : (N, N) float array, dissimilarities (row = query), finite
    labels : (N,) array of class labels
    n_levels : int >= 1, number of recall levels

    Returns
    -------
    recall : (n_levels,) float array, j / n_levels
    precision : (n_levels,) float array, mean over queries of the interpolated precision
    """
    check_int("n_levels", n_levels)
    G, C = _relevance(D, labels)
    recall = np.arange(1, n_levels + 1) / n_levels
    curves = []
    for g, c in zip(G, C):
        if c == 0:
            continue
        ranks = np.flatnonzero(g) + 1
        k = np.arange(1, c + 1)
        curves.append(np.interp(recall, k / c, k / ranks))
    if not curves:
        raise ParameterError("labels: expected at least one class with 2 or more members, got none")
    return recall, np.mean(curves, axis=0)
