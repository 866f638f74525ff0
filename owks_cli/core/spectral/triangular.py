"""Solves with a SuperLU factor's triangles, all right-hand sides of a row at once (docs/method.md §3).

scipy's ``SuperLU.solve`` (SuperLU's own triangular solves) takes 3.0-3.4 ms for a block of 8 right-hand sides on
a SHREC'11 factor (9.4k vertices, 152k entries per triangle). The same triangles swept column by column, each entry
updating a row's 8 values together (one cache line, SIMD across the right-hand sides), take 1.5-1.9 ms; 4.8-5.2
against 6.5 ms at 10k vertices of an icosphere (454k entries), 24 against 36 ms at 41k, 149 against 225 ms at 164k.
The triangles are used as SuperLU gives them (``lu.L``, ``lu.U``: 0.6 ms at 9.4k vertices, 6.6 ms at 41k).
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled
from owks_cli.errors import ParameterError


class TriangularSolve:
    """``x = A^{-1} b`` from a symmetric-mode SuperLU factor ``P A P^T = L U`` (``perm_r == perm_c``).

    Parameters
    ----------
    lu : scipy.sparse.linalg.SuperLU with ``perm_r == perm_c`` (diagonal pivots only)
    order : (n,) int array, optional
        A permutation of range(n) where lu factors ``A[order][:, order]`` rather than A itself (a fill-reducing order
        computed once and reused, see :attr:`order`).

    Calling it with a (n,) or (n, c) float array returns the solution, of the same shape; it equals
    ``lu.solve(b)`` up to rounding (the same triangles, the sums in another order). ``diagonal``: U's diagonal, the
    pivots (n,), in elimination order.
    """

    def __init__(self, lu, order: np.ndarray | None = None):
        if not np.array_equal(lu.perm_r, lu.perm_c):
            raise ParameterError("lu: expected a factor with perm_r == perm_c (diagonal pivots only), got other")
        self.n = lu.shape[0]
        # SuperLU's P maps row i to perm_r[i]: (P b)[perm_r[i]] = b[i], and x = P^T y, x[i] = y[perm_r[i]].
        self.perm = np.asarray(lu.perm_r, dtype=np.intp)
        if order is not None:
            order = np.asarray(order)
            if order.shape != (self.n,):
                raise ParameterError(f"order: expected a permutation of range({self.n}), got shape {order.shape}")
            if not np.array_equal(np.sort(order), np.arange(self.n)):
                raise ParameterError(f"order: expected a permutation of range({self.n}), got repeated or "
                                     f"out-of-range entries")
            perm = np.empty_like(self.perm)
            perm[order] = self.perm  # row order[a] of A is row a of the factored matrix
            self.perm = perm
        lower, upper = lu.L, lu.U  # CSC, diagonals included (L's is 1)
        # uint32 row indices: numba then skips the negative-index check in the inner loop.
        self._lower = (lower.indptr, lower.indices.astype(np.uint32), lower.data)
        self._upper = (upper.indptr, upper.indices.astype(np.uint32), upper.data)
        self.diagonal = upper.diagonal()
        self._inv_diag = 1.0 / self.diagonal
        self._ones = np.ones(self.n)

    @property
    def order(self) -> np.ndarray:
        """(n,) int array: A's rows in elimination order, so that ``TriangularSolve(splu(A2[order][:, order],
        permc_spec="NATURAL", ...), order)`` factors another matrix of A's pattern in this factor's order."""
        order = np.empty_like(self.perm)
        order[self.perm] = np.arange(self.n)
        return order

    def __call__(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        if b.ndim not in (1, 2) or b.shape[0] != self.n:
            raise ParameterError(f"b: expected ({self.n},) or ({self.n}, c) values, got shape {b.shape}")
        # Row-major, as the ahead-of-time sweep takes it (a block of columns of a larger array is copied: ~0.1 ms).
        B = np.ascontiguousarray(b.reshape(self.n, -1))
        out = np.empty(B.shape)
        _solve(*self._lower, *self._upper, self._inv_diag, self.perm, self._ones, B, np.empty(B.shape), out)
        return out.reshape(b.shape)

    def scaled_rows(self, Bt: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``(D A^{-1} D Bt^T)^T`` for a (c, n) block of rows Bt and D = diag(d), (c, n) C-contiguous: the Lanczos
        operator's step (docs/method.md §3), with the scalings and the transposes in the sweep's first and last pass
        (the same products, so the same values bit for bit as ``d[:, None] * self(d[:, None] * Bt.T)``; 1.74-1.75
        against 1.94-2.00 ms a block of 8 at 9.4k vertices, with numpy's passes and copies between)."""
        Bt = np.asarray(Bt, dtype=float)
        d = np.asarray(d, dtype=float)
        if Bt.ndim != 2 or Bt.shape[1] != self.n or d.shape != (self.n,):
            raise ParameterError(f"Bt, d: expected (c, {self.n}) and ({self.n},) values, got shapes {Bt.shape} and "
                                 f"{d.shape}")
        out = np.empty(Bt.shape)
        _solve(*self._lower, *self._upper, self._inv_diag, self.perm, d, Bt.T, np.empty(Bt.shape[::-1]), out.T)
        return out


_VECTORS = (("int32", 1, "C"), ("uint32", 1, "C"), ("float64", 1, "C")) * 2 + (("float64", 1, "C"), ("int64", 1, "C"),
                                                                            ("float64", 1, "C"))


# Ahead of time for the two calls' layouts: __call__ (B and out row-major) and scaled_rows (their transposes).
@compiled(signatures=(_VECTORS + (("float64", 2, "C"),) * 3,
                      _VECTORS + (("float64", 2, "F"), ("float64", 2, "C"), ("float64", 2, "F"))))
def _solve(lp, li, lx, up, ui, ux, inv_diag, perm, d, B, X, out):  # pragma: no cover (compiled; tested via the class)
    """``out = D P^T U^{-1} L^{-1} P D B`` with L unit lower and U upper triangular as CSC (``lp, li, lx``; ``up, ui,
    ux``; diagonals stored, any order within a column), U's diagonal inverted (``inv_diag``), ``(P B)[perm[i]] =
    B[i]``, ``D = diag(d)`` (ones: no scaling, exactly); X (n, c) row-major scratch, B and out (n, c) of any strides."""
    n, c = X.shape
    for i in range(n):
        di = d[i]
        for q in range(c):
            X[perm[i], q] = B[i, q] * di
    for j in range(n):
        for t in range(lp[j], lp[j + 1]):
            i = li[t]
            if i > j:
                v = lx[t]
                for q in range(c):
                    X[i, q] -= v * X[j, q]
    for j in range(n - 1, -1, -1):
        s = inv_diag[j]
        for q in range(c):
            X[j, q] *= s
        for t in range(up[j], up[j + 1]):
            i = ui[t]
            if i < j:
                v = ux[t]
                for q in range(c):
                    X[i, q] -= v * X[j, q]
    for i in range(n):
        di = d[i]
        for q in range(c):
            out[i, q] = X[perm[i], q] * di
