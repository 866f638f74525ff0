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
from owks_cli.errors import ParameterError, check_array, check_int

#: Keys of :func:`retrieval_metrics`' scores, in the order of the paper's tables.
METRIC_NAMES = ("NN", "FT", "ST", "E", "DCG")

#: Length of the ranked list the E-measure looks at.
E_DEPTH = 32
#: Classes up to this size have their members' ranks counted (:mod:`owks_cli.core.retrieval.ranks`), larger ones
#: sorted: counting costs ``N`` comparisons per class mate, a sort ``log N`` per shape.
COUNTED_CLASS = 32


class Queries:
    """The queries of one labelled collection, scored on any number of its dissimilarity matrices.

    What depends on the labels only (class codes, each query's C, the DCG gains) is computed once, so that a swarm
    scoring one fused matrix per particle (:class:`owks_cli.core.retrieval.fusion.FusionFitness`) pays per matrix
    only for its ranks and the scores it asks for.

    Parameters
    ----------
    labels : (N,) array of class labels (any comparable type), N >= 2
    """

    def __init__(self, labels):
        labels = np.asarray(labels)
        if labels.ndim != 1 or labels.shape[0] < 2:
            raise ParameterError(f"labels: expected an (N,) array of class labels, N >= 2, got shape {labels.shape}")
        _, codes, counts = np.unique(labels, return_inverse=True, return_counts=True)
        self.codes = codes.reshape(-1)
        self.counted = bool(counts.max() <= COUNTED_CLASS)
        self.C = counts[self.codes] - 1  # (N,) class size minus 1
        self.valid = self.C > 0
        self._Cv = np.maximum(self.C, 1)  # placeholder for skipped queries, masked to NaN
        n_ranked = len(self.codes) - 1
        self._gain = np.ones(n_ranked)
        self._gain[1:] = 1.0 / np.log2(np.arange(2, n_ranked + 1))
        self._ideal = np.cumsum(self._gain)  # ideal[C-1] = 1 + sum_{r=2}^{C} 1/log2 r

    def relevance(self, D: np.ndarray) -> np.ndarray:
        """(N, N-1) bool ``G``: rank r-1 of query q's list is in its class; ``D`` (N, N) float64, finite."""
        N = len(self.codes)
        if np.shape(D) != (N, N):
            raise ParameterError(f"D: expected shape ({N}, {N}) to match the labels, got {np.shape(D)}")
        if self.counted:
            from owks_cli.core.retrieval.ranks import mark_class_mates  # here: the command line starts without numba

            G = np.zeros((N, N - 1), dtype=bool)
            mark_class_mates(np.ascontiguousarray(D, dtype=float), self.codes, self.codes, np.arange(N), G)
            return G
        return self.codes[rank_order(D)] == self.codes[:, None]

    def per_query(self, D: np.ndarray, names=METRIC_NAMES) -> dict[str, np.ndarray]:
        """The scores ``names`` (of :data:`METRIC_NAMES`) of every query of ``D``, (N,) arrays, NaN where C = 0."""
        unknown = [name for name in names if name not in METRIC_NAMES]
        if unknown:
            raise ParameterError(f"names: expected scores of {METRIC_NAMES}, got {unknown[0]!r}")
        return _scores(self.relevance(D), self._Cv, self.valid, names, self._gain, self._ideal)

    def margins(self, D: np.ndarray) -> np.ndarray:
        """:func:`ft_margins` of every query of ``D`` (N, N), itself excluded."""
        if np.shape(D) != (len(self.codes),) * 2:
            raise ParameterError(f"D: expected shape ({len(self.codes)}, {len(self.codes)}) to match the labels, got "
                                 f"{np.shape(D)}")
        return ft_margins(D, self.codes, self.codes, exclude_self=True)

    def mean(self, D: np.ndarray, names=METRIC_NAMES) -> dict[str, float | int]:
        """:func:`retrieval_metrics` of ``D``, for the scores ``names`` only."""
        return self.average(self.per_query(D, names))

    def average(self, per: dict[str, np.ndarray]) -> dict[str, float | int]:
        """What :meth:`mean` returns, from :meth:`per_query`'s scores ``per`` (each (N,)) of one matrix."""
        n_valid = int(self.valid.sum())
        if n_valid == 0:
            raise ParameterError("labels: expected at least one class with 2 or more members, got none")
        out: dict[str, float | int] = {k: float(v[self.valid].mean()) for k, v in per.items()}
        out["n_queries"] = n_valid
        out["n_skipped"] = len(self.valid) - n_valid
        return out


def _scores(G: np.ndarray, Cv: np.ndarray, valid: np.ndarray, names, gain: np.ndarray | None = None,
            ideal: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The scores ``names`` of queries with relevance ``G`` (q, n_ranked) and ``Cv`` (q,) relevant shapes each (>= 1;
    NaN where not ``valid``); ``gain``/``ideal``: the DCG's terms for n_ranked, when the caller has them."""
    n_ranked = G.shape[1]
    position = np.arange(n_ranked)
    if gain is None:
        gain = np.ones(n_ranked)
        gain[1:] = 1.0 / np.log2(np.arange(2, n_ranked + 1))
        ideal = np.cumsum(gain)

    def hits(depth):  # class mates in each query's first depth[q] (>= 1) ranks
        return np.count_nonzero(G & (position < depth[:, None]), axis=1)

    scores = {
        "NN": lambda: G[:, 0].astype(float),
        "FT": lambda: hits(Cv) / Cv,
        "ST": lambda: hits(np.minimum(2 * Cv, n_ranked)) / Cv,
        "E": lambda: 2.0 * hits(np.full(len(Cv), min(E_DEPTH, n_ranked))) / (E_DEPTH + Cv),
        "DCG": lambda: (G @ gain) / ideal[np.minimum(Cv, n_ranked) - 1],
    }
    out = {}
    for name in names:
        out[name] = scores[name]()
        out[name][~valid] = np.nan
    return out


class ExternalQueries:
    """Queries from outside a collection, scored on any number of their (q, N) dissimilarity matrices.

    Each query ranks all N collection shapes (none is excluded: the query is not one of them) by ascending
    ``D[q]``, ties by lower index; its relevant shapes are the collection's members of its class, C of them (the
    whole class, not the class minus one). The definitions are otherwise those of the module docstring; queries
    whose class the collection lacks (C = 0) get NaN. What depends on the labels only is computed once, and small
    classes' members are counted into place, as for :class:`Queries` (the fusion's swarm scores perturbed copies of
    training shapes this way, one matrix a particle).

    Parameters
    ----------
    query_labels : (q,) array of the queries' classes
    labels : (N,) array of the collection's classes, N >= 1
    """

    def __init__(self, query_labels, labels):
        labels, query_labels = np.asarray(labels), np.asarray(query_labels)
        if labels.ndim != 1 or labels.size < 1 or query_labels.ndim != 1:
            raise ParameterError(f"labels, query_labels: expected (N,) and (q,) arrays of class labels, got shapes "
                                 f"{labels.shape} and {query_labels.shape}")
        _, codes = np.unique(np.concatenate([labels, query_labels]), return_inverse=True)
        codes = codes.reshape(-1)
        self.codes, self.query_codes = codes[:labels.size], codes[labels.size:]
        sizes = np.bincount(self.codes, minlength=codes.max() + 1)
        self.C = sizes[self.query_codes]
        self.counted = bool(sizes.max() <= COUNTED_CLASS)
        self.valid = self.C > 0
        self._Cv = np.maximum(self.C, 1)
        self._gain = np.ones(labels.size)
        self._gain[1:] = 1.0 / np.log2(np.arange(2, labels.size + 1))
        self._ideal = np.cumsum(self._gain)

    def relevance(self, D: np.ndarray) -> np.ndarray:
        """(q, N) bool ``G``: rank r-1 of query q's list is in its class; ``D`` (q, N) float64, finite."""
        if np.shape(D) != (self.query_codes.size, self.codes.size):
            raise ParameterError(f"D: expected shape ({self.query_codes.size}, {self.codes.size}) to match the "
                                 f"labels, got {np.shape(D)}")
        if self.counted:
            from owks_cli.core.retrieval.ranks import mark_class_mates  # here: the command line starts without numba

            G = np.zeros(np.shape(D), dtype=bool)
            mark_class_mates(np.ascontiguousarray(D, dtype=float), self.codes, self.query_codes,
                             np.full(self.query_codes.size, -1), G)
            return G
        return self.codes[np.argsort(D, axis=1, kind="stable")] == self.query_codes[:, None]

    def per_query(self, D: np.ndarray, names=METRIC_NAMES) -> dict[str, np.ndarray]:
        """The scores ``names`` (of :data:`METRIC_NAMES`) of every query of ``D``, (q,) arrays, NaN where C = 0."""
        unknown = [name for name in names if name not in METRIC_NAMES]
        if unknown:
            raise ParameterError(f"names: expected scores of {METRIC_NAMES}, got {unknown[0]!r}")
        return _scores(self.relevance(D), self._Cv, self.valid, names, self._gain, self._ideal)

    def margins(self, D: np.ndarray) -> np.ndarray:
        """:func:`ft_margins` of every query of ``D`` (q, N)."""
        if np.shape(D) != (self.query_codes.size, self.codes.size):
            raise ParameterError(f"D: expected shape ({self.query_codes.size}, {self.codes.size}) to match the "
                                 f"labels, got {np.shape(D)}")
        return ft_margins(D, self.query_codes, self.codes, exclude_self=False)


def ft_margins(D: np.ndarray, query_codes: np.ndarray, codes: np.ndarray, exclude_self: bool) -> np.ndarray:
    """How far each query is from losing a class mate from its first tier: ``(nearest stranger - farthest class
    mate) / median distance`` over the shapes it ranks, (q,) float array; positive exactly where its FT is 1 (ties
    aside), NaN without a class mate or a stranger.

    Divided by the query's own median distance, it compares settings whose distances have different units (a
    shrinkage, a blend), and it keeps telling them apart where every setting retrieves every class mate first: the
    fusion's folds then prefer the setting that separates the classes by the wider margin (docs/method.md §16).

    Parameters
    ----------
    D : (q, N) float array, finite
    query_codes : (q,) int array, the queries' classes
    codes : (N,) int array, the ranked shapes' classes
    exclude_self : bool, query q is shape q (a collection's own queries, q = N)
    """
    D = np.asarray(D, dtype=float)
    same = query_codes[:, None] == codes[None, :]
    ranked = np.ones(D.shape, dtype=bool)
    if exclude_self:
        np.fill_diagonal(ranked, False)
    mate = same & ranked
    stranger = ~same & ranked
    farthest = np.where(mate, D, -np.inf).max(axis=1)
    nearest = np.where(stranger, D, np.inf).min(axis=1)
    scale = np.nanmedian(np.where(ranked, D, np.nan), axis=1)
    out = np.full(len(D), np.nan)
    ok = mate.any(axis=1) & stranger.any(axis=1) & (scale > 0)
    out[ok] = (nearest[ok] - farthest[ok]) / scale[ok]
    return out


def external_query_metrics(D, query_labels, labels) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """NN, FT, ST, E and DCG of queries from outside a collection (:class:`ExternalQueries`), and their mean PR
    curve.

    Parameters
    ----------
    D : (q, N) float array, distances from each query to each collection shape, finite
    query_labels : (q,) array of the queries' classes
    labels : (N,) array of the collection's classes

    Returns
    -------
    per_query : dict with keys ``METRIC_NAMES``, each a (q,) float array
    pr : (recall, precision), each (20,), the mean over the queries with C > 0
    """
    D = check_array("D", D, ndim=2)
    labels, query_labels = np.asarray(labels), np.asarray(query_labels)
    if labels.shape != (D.shape[1],) or query_labels.shape != (D.shape[0],):
        raise ParameterError(f"labels: expected ({D.shape[1]},) collection and ({D.shape[0]},) query labels to match "
                             f"D {D.shape}, got {labels.shape} and {query_labels.shape}")
    queries = ExternalQueries(query_labels, labels)
    G = queries.relevance(D)
    return (_scores(G, queries._Cv, queries.valid, METRIC_NAMES, queries._gain, queries._ideal),
            _mean_pr(G, queries.C, 20))


def _mean_pr(G: np.ndarray, C: np.ndarray, n_levels: int) -> tuple[np.ndarray, np.ndarray]:
    """The mean interpolated PR curve (see :func:`pr_curve`) of queries with relevance ``G`` and C relevant shapes
    each; queries with C = 0 are skipped."""
    recall = np.arange(1, n_levels + 1) / n_levels
    curves = []
    for g, c in zip(G, C):
        if c == 0:
            continue
        ranks = np.flatnonzero(g) + 1
        k = np.arange(1, c + 1)
        curves.append(np.interp(recall, k / c, k / ranks))
    if not curves:
        raise ParameterError("labels: expected at least one query with a relevant shape, got none")
    return recall, np.mean(curves, axis=0)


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
    D, labels = _checked(D, labels)
    return Queries(labels).per_query(D)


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
    D, labels = _checked(D, labels)
    return Queries(labels).mean(D)


def _checked(D, labels) -> tuple[np.ndarray, np.ndarray]:
    D, labels = check_distance_matrix(D, labels)
    if labels is None:
        raise ParameterError("labels: expected an (N,) array of class labels, got None")
    return D, labels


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
    D, labels = _checked(D, labels)
    queries = Queries(labels)
    if not queries.valid.any():
        raise ParameterError("labels: expected at least one class with 2 or more members, got none")
    return _mean_pr(queries.relevance(D), queries.C, n_levels)
