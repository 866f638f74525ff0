"""Keypoints (docs/method.md §6): vertices whose signature is strictly greater than everywhere in their two-ring."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from owks_cli.errors import ParameterError, check_array, check_int


def _adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """Symmetric int32 0/1 adjacency of the edges of F (n, n), zero diagonal, sorted column indices; F validated."""
    check_int("n", n)
    F = check_array("F", F, shape=(None, 3))
    if F.dtype.kind not in "iu":
        raise ParameterError(f"F: expected an integer array, got dtype {F.dtype}")
    if F.size and (F.min() < 0 or F.max() >= n):
        raise ParameterError(f"F: expected indices in [0, {n}), got range [{F.min()}, {F.max()}]")
    src = F.ravel()
    dst = F[:, [1, 2, 0]].ravel()
    A = sp.csr_matrix((np.ones(src.size, dtype=np.int32), (src, dst)), shape=(n, n))
    A = (A + A.T).tocsr()
    A.data[:] = 1
    A.sort_indices()
    return A


def _two_ring_rows(A: sp.csr_matrix, rows: np.ndarray) -> sp.csr_matrix:
    """The two-ring of each vertex of ``rows`` (len(rows), n), self excluded, from the adjacency A."""
    Ar = A[rows]
    R = (Ar + Ar @ A).tocoo()
    off = R.col != rows[R.row]
    R = sp.csr_matrix((np.ones(int(off.sum()), dtype=bool), (R.row[off], R.col[off])), shape=(len(rows), A.shape[0]))
    R.sort_indices()
    return R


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
    return _two_ring_rows(_adjacency(F, n), np.arange(n))


def _ring_max(A: sp.csr_matrix, values: np.ndarray, has: np.ndarray) -> np.ndarray:
    """Each vertex's largest value over itself and its neighbours in A (``has``: the rows with neighbours)."""
    out = values.copy()
    out[has] = np.maximum(values[has], np.maximum.reduceat(values[A.indices], A.indptr[:-1][has]))
    return out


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
    A = _adjacency(F, values.size)
    has = np.diff(A.indptr) > 0
    # The maximum over the closed one-ring, twice, is the maximum over the closed two-ring: a keypoint holds it. Only
    # those candidates' two-rings are formed, to rule out ties (forming every two-ring by a sparse product costs
    # 15-27 ms at 9.5k vertices; the keypoints found so, 3.4-5 ms in all).
    top = _ring_max(A, _ring_max(A, values, has), has)
    candidates = np.flatnonzero(has & (values >= top))
    if not candidates.size:
        return candidates.astype(np.int64)
    R = _two_ring_rows(A, candidates)
    ring_max = np.maximum.reduceat(values[R.indices], R.indptr[:-1])
    return candidates[values[candidates] > ring_max].astype(np.int64)
