"""The heat kernel diagonal ``h(s, t) = sum_k exp(-lambda_k t) phi_k(s)^2`` a block of vertices at a time, from a
low-rank factor of the heat weights where one certifiably reproduces them (docs/method.md §5).

The weights ``W[k, j] = exp(-lambda_k t_j)`` of a log-spaced time grid are numerically of low rank in the same way as
the WKS weights (§4): on SHREC'11, 38 to 43 orthonormal vectors U (of K = 300) reproduce SI-HKS's 513 columns of
``D W``, ``D = diag`` of the largest value of each column of phi^2, within the bound below. Then ``phi2 @ W ~
(phi2 D^{-1} U) (U^T D W)`` costs ``n r (K + T)`` multiply-adds instead of ``n K T``: SI-HKS's product takes
15-26 ms instead of 96-136 ms at 9.5k vertices (one thread).

Bound: since ``0 <= phi2[s, k] <= D_k``, every value of column j moves by at most ``e_j = ||(I - U U^T) D W[:, j]||_1``,
computed exactly for every column; the factor is used only where ``e_j <= HEAT_BOUND * l_j`` for all j, with
``l_j = W[0, j] min_s phi_0(s)^2 <= h(s, t_j)`` (every term of h is >= 0), so each value is within ``HEAT_BOUND``
relative of the full sum. Otherwise (a mesh whose phi_0 nearly vanishes somewhere, or a rank that would not pay) the
full product is taken.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np
import scipy.linalg as la

from owks_cli.core.signatures.owks_basis import _error
from owks_cli.core.signatures.wks import in_precision

#: Largest relative change of any value of h the low-rank factor is allowed (module docstring): 1/600 of float32's
#: half spacing, so the stored float32 HKS and SI-HKS change at most by a rounding in rare values.
HEAT_BOUND = 1e-10
#: Vertices per block: a (256, 513) float64 block of h is 1 MB, in cache while the caller turns it into its signature.
ROWS = 256
#: Columns of the random sketch of D W whose range the factor is sought in (SHREC'11 needs ranks 34-43 of it).
SKETCH = 64


def heat_diagonal_blocks(evals: np.ndarray, evecs: np.ndarray, times: np.ndarray,
                         rows: int = ROWS) -> Iterator[tuple[slice, np.ndarray]]:
    """``h(s, t)`` for each block of at most ``rows`` vertices: ``(rows of the block, (b, T) float64 array)``.

    Parameters
    ----------
    evals : (K,) float array, ascending, lambda_0 included (validated by the caller)
    evecs : (n, K) float array, M-orthonormal
    times : (T,) float array, > 0

    Yields
    ------
    block : slice of the vertices
    H : (b, T) float64 array, > 0 where some eigenvector is nonzero at the vertex
    """
    # phi^2 squared in the eigenvectors' precision (float32 as stored), then float64: the values HKS and SI-HKS are
    # defined on, whichever product (factor or full) follows.
    W = np.exp(-np.outer(evals, times))
    colmax = (np.abs(evecs).max(axis=0) ** 2).astype(float)
    factor = _factor(W, colmax, float(np.min(evecs[:, 0] ** 2)))
    if factor is None:
        W = in_precision(W, np.float64)  # subnormal weights slow the product ~10x
    for a in range(0, evecs.shape[0], rows):
        block = slice(a, min(a + rows, evecs.shape[0]))
        P2 = (evecs[block] ** 2).astype(float, copy=False)
        yield block, (P2 @ W if factor is None else (P2 @ factor[0]) @ factor[1])


def _factor(W: np.ndarray, colmax: np.ndarray, phi0_min: float) -> tuple[np.ndarray, np.ndarray] | None:
    """``(D^{-1} U (K, r), U^T D W (r, T))`` meeting the module's bound, or None where none pays."""
    K, T = W.shape
    if not (phi0_min > 0 and np.all(colmax > 0)):
        return None
    DW = colmax[:, None] * W
    allowed = HEAT_BOUND * W[0] * phi0_min
    # A randomised range finder (seeded: the same factor every call) for the leading singular vectors of D W.
    Q = la.qr(DW @ np.random.default_rng(0).standard_normal((T, min(T, SKETCH))), mode="economic")[0]
    Ub, s, _ = la.svd(Q.T @ DW, full_matrices=False)
    # A column's residual has an l1 norm <= sqrt(K) s_(r+1): the first r that guarantees the bound (up to the sketch).
    r = max(1, int(np.count_nonzero(s > allowed.min() / np.sqrt(K))))
    while r <= len(s) and r * (K + T) < K * T:
        U = Q @ Ub[:, :r]
        C = U.T @ DW
        if np.all(_error(U, DW, C) <= allowed):
            return np.ascontiguousarray(U / colmax[:, None]), C
        r += 4
    return None
