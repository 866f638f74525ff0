"""Keypoints (docs/method.md §6): vertices whose signature is strictly greater than everywhere in their two-ring."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from owks_cli.errors import ParameterError, check_array, check_int


def two_ring(F: np.ndarray, n: int) -> sp.csr_matrix:
    """Boolean adjacency of vertices at most 2 edges apart, self excluded.

    Parameters
    ----------
    F : (m, 3) int array, indices in [0, n)
    n : int, number of vertices (vertices no face uses get an empty ring)

    Returns
    -------
    (n, n) sparse bool csr matrix, symmetric, zero diagonal, sorted column indices
    """
    check_int("n", n)
    F = check_array("F", F, shape=(None, 3))
    if F.dtype.kind not in "iu":
        raise ParameterError(f"F: expected an integer array, got dtype {F.dtype}")
    if F.size and (F.min() < 0 or F.max() >= n):
        raise ParameterError(f"F: expected indices in [0, {n}), got range [{F.min()}, {F.max()}]")
    src = F.ravel()
    dst = F[:, [1, 2, 0]].ravel()
    ones = np.ones(src.size, dtype=np.int32)
    A = sp.csr_matrix((ones, (src, dst)), shape=(n, n))
    A = ((A + A.T) > 0).astype(np.int32)
    R = (A + A @ A).tocoo()
    off = R.row != R.col
    R = sp.csr_matrix((np.ones(int(off.sum()), dtype=bool), (R.row[off], R.col[off])), shape=(n, n))
    R.sort_indices()
    return R


def local_maxima(values: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Vertices s with ``values[s] > values[t]`` for every t in the two-ring of s, ascending.

    Ties are not maxima (the inequality is strict), and a vertex with an empty two-ring (used by no
    face) is never one.

    Parameters
    ----------
    values : (n,) float array, one value per vertex (e.g. OWKS)
    F : (m, 3) int array

    Returns
    -------
    (p,) int64 array, sorted ascending
    """
    values = check_array("values", values, ndim=1)
    R = two_ring(F, values.size)
    counts = np.diff(R.indptr)
    has = counts > 0
    is_max = np.zeros(values.size, dtype=bool)
    if has.any():
        # Rows with a non-empty ring are consecutive runs in R.indices, so reduceat over their starts
        # gives each ring's maximum.
        ring_max = np.maximum.reduceat(values[R.indices], R.indptr[:-1][has])
        is_max[has] = values[has] > ring_max
    return np.flatnonzero(is_max).astype(np.int64)
