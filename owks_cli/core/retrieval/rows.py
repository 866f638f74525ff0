"""Compiled distances from one query row to many collection rows (l1, chi2), for ranking against large collections.

numpy's row expressions make float64 temporaries the size of the collection's matrix (chi2 several); these read
float32 (or float64) rows in place in one pass, summing in float64 with the additions reassociated so that they
vectorise (the sums differ from numpy's and scipy's by rounding only).
:func:`owks_cli.core.retrieval.distances.cross_checked` uses them for large collections.

numba compiles them on first use (:func:`owks_cli.core.compiled.compiled`); imported only where they run.
"""

from __future__ import annotations

from owks_cli.core.compiled import compiled


@compiled.fast
def l1_to_rows(q, X, out):  # pragma: no cover (compiled; tested against scipy's cdist)
    """``out[i] = sum_j |q[j] - X[i, j]|`` for every row i.

    Parameters
    ----------
    q : (d,) float64 array
    X : (N, d) float32 or float64 array, C-contiguous
    out : (N,) float64 array, written
    """
    for i in range(X.shape[0]):
        s = 0.0
        for j in range(X.shape[1]):
            s += abs(q[j] - X[i, j])
        out[i] = s


@compiled.fast
def chi2_to_rows(q, X, out):  # pragma: no cover (compiled; tested against the numpy rows)
    """``out[i] = 0.5 sum_j (q[j] - X[i, j])^2 / (q[j] + X[i, j])``, a term 0 where the sum is 0 (non-negative
    values); arguments as for :func:`l1_to_rows`."""
    for i in range(X.shape[0]):
        s = 0.0
        for j in range(X.shape[1]):
            a = q[j]
            b = X[i, j]
            t = a + b
            s += (a - b) * (a - b) / t if t > 0 else 0.0
        out[i] = 0.5 * s
