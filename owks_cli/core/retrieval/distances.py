"""Dissimilarity matrices between global descriptors, ranked lists and class scatter (docs/method.md §7, §10)."""

from __future__ import annotations

import numpy as np

from owks_cli.errors import ParameterError, check_array, check_int

#: Metrics accepted by :func:`pairwise_distances`.
METRICS = ("l1", "l2", "chi2", "emd")


def _check_descriptors(X) -> np.ndarray:
    X = check_array("X", X, ndim=2)
    if X.shape[0] < 1 or X.shape[1] < 1:
        raise ParameterError(f"X: expected at least one descriptor of at least one value, got shape {X.shape}")
    return np.asarray(X, dtype=float)


def _chi2_condensed(X: np.ndarray) -> np.ndarray:
    """Condensed (pdist order) chi2 distances, one row against the rows after it at a time."""
    n = X.shape[0]
    out = np.empty(n * (n - 1) // 2)
    pos = 0
    for i in range(n - 1):
        out[pos:pos + n - 1 - i] = _chi2_row(X[i], X[i + 1:])
        pos += n - 1 - i
    return out


def _chi2_row(q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """chi2 distances (N,) from one descriptor ``q`` (b,) to the rows of ``X`` (N, b)."""
    s, d = q + X, q - X
    return 0.5 * np.divide(d * d, s, out=np.zeros_like(s), where=s > 0).sum(axis=1)  # 0/0 := 0 (empty in both)


def pairwise_distances(X, metric: str = "l1", block: int | None = None) -> np.ndarray:
    """Pairwise dissimilarities between the rows of ``X``: exactly symmetric, zero diagonal.

    Parameters
    ----------
    X : (N, b) float array, one global descriptor (e.g. a histogram) per row
    metric : {"l1", "l2", "chi2", "emd"}
        ``l1``: ``sum_i |a_i - b_i|`` (the default, docs/method.md §7); ``l2``: ``sqrt(sum_i (a_i - b_i)^2)``;
        ``chi2``: ``0.5 sum_i (a_i - b_i)^2 / (a_i + b_i)`` with ``0/0 := 0``, defined for
        non-negative ``X`` only (histograms); ``emd``: the l1 distance between cumulative sums within each
        block of ``block`` consecutive values, i.e. the sum over blocks of the 1-D Wasserstein (earth
        mover's) distance between two histograms of equal mass, in units of one bin width.
    block : int or None
        Values per histogram for ``emd`` (``b`` must be a multiple); None: the whole row is one histogram.

    Returns
    -------
    D : (N, N) float array, ``D[i, j] = D[j, i]`` bit for bit, ``D[i, i] = 0``

    Notes
    -----
    Each pair is computed once (condensed form) and mirrored, so symmetry is exact. ``l1`` and ``l2`` use
    scipy's compiled ``pdist`` (no temporary beyond the output); ``chi2`` goes row by row, with temporaries no
    larger than ``X`` itself, so N = 1200, b = 1000 never builds an (N, N, b) array.
    """
    from scipy.spatial.distance import pdist, squareform  # here: a query's distances need no scipy.spatial

    X = _check_descriptors(X)
    _check_metric(X, metric, block)
    if metric == "chi2":
        condensed = _chi2_condensed(X)
    else:
        condensed = pdist(_cumulative(X, block) if metric == "emd" else X, _SCIPY[metric])
    return squareform(condensed, checks=False)


#: scipy's names of the metrics that ``pdist`` computes (emd: cityblock of the cumulative sums).
_SCIPY = {"l1": "cityblock", "l2": "euclidean", "emd": "cityblock"}


def _check_metric(X: np.ndarray, metric: str, block: int | None) -> None:
    if metric not in METRICS:
        raise ParameterError(f"metric: expected one of {METRICS}, got {metric!r}")
    if metric == "emd":
        b = X.shape[1] if block is None else check_int("block", block)
        if X.shape[1] % b:
            raise ParameterError(f"block: expected a divisor of the descriptor length {X.shape[1]}, got {b}")
    if metric == "chi2" and np.any(X < 0):
        raise ParameterError(f"X: chi2 needs non-negative values, got a minimum of {X.min()}")


def _cumulative(X: np.ndarray, block: int | None) -> np.ndarray:
    """Cumulative sums within each block of ``block`` consecutive values of every row (emd's transform)."""
    b = X.shape[1] if block is None else block
    return np.cumsum(X.reshape(X.shape[0], -1, b), axis=2).reshape(X.shape[0], -1)


def cross_distances(Q, X, metric: str = "l1", block: int | None = None) -> np.ndarray:
    """Dissimilarities from each row of ``Q`` (queries) to each row of ``X`` (a collection), with the metrics of
    :func:`pairwise_distances`.

    Parameters
    ----------
    Q : (q, b) float array, the queries' descriptors
    X : (N, b) float64 or float32 array, the collection's descriptors
    metric, block : as for :func:`pairwise_distances`

    Returns
    -------
    D : (q, N) float array; ``cross_distances(X[i:i+1], X)[0]`` equals row i of ``pairwise_distances(X)`` to
        rounding (the same sums, in another order)
    """
    Q = _check_descriptors(Q)
    X = check_array("X", X, ndim=2)  # float32 rows are read as they are (an index stores them so)
    if X.shape[0] < 1 or X.shape[1] < 1:
        raise ParameterError(f"X: expected at least one descriptor of at least one value, got shape {X.shape}")
    if X.dtype != np.float32:
        X = np.asarray(X, dtype=float)
    X = np.ascontiguousarray(X)
    if Q.shape[1] != X.shape[1]:
        raise ParameterError(f"Q: expected descriptors of length {X.shape[1]} (the collection's), got {Q.shape[1]}")
    _check_metric(Q, metric, block)
    _check_metric(X, metric, block)
    return cross_checked(Q, X, metric, block)


def cross_checked(Q: np.ndarray, X: np.ndarray, metric: str, block: int | None) -> np.ndarray:
    """:func:`cross_distances` of arguments already validated by it (or read from a verified index: its matrices are
    checked finite once, on reading), so that a query against a large collection makes no extra pass over it."""
    if metric in ("l1", "chi2") and X.size >= COMPILED_SIZE:
        from owks_cli.core.retrieval import rows  # numba: only where it pays

        one_pass = rows.l1_to_rows if metric == "l1" else rows.chi2_to_rows
        out = np.empty((Q.shape[0], X.shape[0]))
        for i, q in enumerate(Q):
            one_pass(np.ascontiguousarray(q, dtype=float), X, out[i])
        return out
    if metric == "chi2":
        return np.stack([_chi2_row(q, X) for q in Q])
    if metric == "emd":
        Q, X = _cumulative(Q, block), _cumulative(np.asarray(X, float), block)
    # Row by row in float64 (a small collection's matrix: COMPILED_SIZE values at most, or emd's and l2's)
    if metric == "l2":
        return np.stack([np.sqrt(((q - X) ** 2).sum(axis=1)) for q in Q])
    return np.stack([np.abs(q - X).sum(axis=1) for q in Q])


#: Collection matrices of at least this many values are compared by l1 or chi2 in one compiled pass (rows.py): below
#: it, numba's first call in a process (loading its cached code, ~40 ms) costs more than scipy or numpy take.
COMPILED_SIZE = 1 << 21


def check_distance_matrix(D, labels=None) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate a dissimilarity matrix (square, finite, N >= 2) and optional labels of length N.

    Returns ``(D as float array, labels as array or None)``. Symmetry is not required.
    """
    D = check_array("D", D, ndim=2)
    if D.shape[0] != D.shape[1]:
        raise ParameterError(f"D: expected a square matrix, got shape {D.shape}")
    if D.shape[0] < 2:
        raise ParameterError(f"D: expected at least 2 shapes, got {D.shape[0]}")
    D = np.asarray(D, dtype=float)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.ndim != 1 or labels.shape[0] != D.shape[0]:
            raise ParameterError(f"labels: expected shape ({D.shape[0]},) to match D, got {labels.shape}")
    return D, labels


def _others_by_distance(rows: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """(q, N-1) indices of the shapes other than each query, ascending by distance, ties by lower index."""
    # A row without equal values has one ascending order, which the unstable sort finds ~4x faster (SHREC'11's
    # 300 x 300 training distances: 0.7 against 3.1 ms); only rows with a tie are sorted again, stably.
    order = np.argsort(rows, axis=1)
    tied = np.any(np.diff(np.take_along_axis(rows, order, axis=1), axis=1) == 0, axis=1)
    if tied.any():
        order[tied] = np.argsort(rows[tied], axis=1, kind="stable")
    keep = order != queries[:, None]
    return order[keep].reshape(len(queries), rows.shape[1] - 1)


def rank_order(D) -> np.ndarray:
    """Every query's ranked list at once: row q holds the other shapes by ascending ``D[q]``, ties by lower index.

    Parameters
    ----------
    D : (N, N) float array, dissimilarities (row = query)

    Returns
    -------
    order : (N, N-1) int array; the query itself is excluded by index, even when another shape is at
        distance 0 from it
    """
    D, _ = check_distance_matrix(D)
    return _others_by_distance(D, np.arange(D.shape[0]))


def ranked_list(D, query: int, top: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Shapes other than ``query`` by ascending distance to it, ties broken by lower index (stable argsort).

    Parameters
    ----------
    D : (N, N) float array, dissimilarities (row = query)
    query : int, 0 <= query < N
    top : int or None, keep only the first ``top`` results (all N-1 when None)

    Returns
    -------
    indices : (min(top, N-1),) int array
    distances : (min(top, N-1),) float array, ``D[query, indices]``, non-decreasing
    """
    D, _ = check_distance_matrix(D)
    n = D.shape[0]
    check_int("query", query, 0, n - 1)
    if top is not None:
        check_int("top", top)
    idx = _others_by_distance(D[query:query + 1], np.array([query]))[0][:top]
    return idx, D[query, idx]


def scatter(D, labels, cls) -> tuple[float, float]:
    """Extra- and intra-class scatter of class ``cls`` (paper's Table 4): large extra, small intra is good.

    Parameters
    ----------
    D : (N, N) float array, dissimilarities
    labels : (N,) array of class labels
    cls : a label value present in ``labels``

    Returns
    -------
    extra : float, mean of ``D[i, j]`` over members ``i`` of ``cls`` and non-members ``j``
    intra : float, mean of ``D[i, j]`` over ordered pairs of distinct members ``i != j`` of ``cls``

    Both means use ``D[i, j]`` with the member as row; for a symmetric ``D`` the choice does not matter.
    A class needs at least two members (intra) and must not be the whole collection (extra).
    """
    D, labels = check_distance_matrix(D, labels)
    member = labels == cls
    m = int(member.sum())
    if m < 2:
        raise ParameterError(f"cls: expected a class with at least 2 members, got {m} for {cls!r}")
    if m == len(labels):
        raise ParameterError(f"cls: expected a class that is not the whole collection, got all {m} shapes")
    block = D[np.ix_(member, member)]
    intra = (block.sum() - np.trace(block)) / (m * (m - 1))
    extra = D[np.ix_(member, ~member)].mean()
    return float(extra), float(intra)
