"""Compiled l1 distances from one query row to many collection rows, for ranking against large collections.

scipy's ``cdist`` converts float32 rows to float64 (a copy the size of the collection's matrix) and sums one
element at a time; this reads float32 (or float64) rows in place in one pass, summing in float64 with the
additions reassociated so that they vectorise (the sums differ from scipy's by rounding only).
:func:`owks_cli.core.retrieval.distances.cross_distances` uses it for large collections.

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`); imported only where it runs.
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
