"""OWKS for any alpha of a range from a rank-r basis of the WKS weights: the optimizer's fast path (docs/method.md §4).

At e_1 the WKS weights ``w(alpha) = g / sum g``, ``g_k = exp(-(e_1 - log E_k)^2 / (2 alpha^2 delta^2))``, form a
one-parameter family of vectors that is numerically of low rank: on SHREC'11, 16 to 25 orthonormal vectors U
reproduce every ``D w(alpha)``, alpha in [1, 30], to 1e-9 in the norm below (D = diag of the largest value of each
column of phi^2). So ``phi2 @ w ~ B @ (U^T D w)`` with ``B = phi2 D^{-1} U``, (n, r), computed once per shape: each
particle then costs r multiply-adds per vertex instead of K (299), and the shape's phi^2 (n, K) need not be held.

Bound: the value at vertex s moves by ``sum_k phi2[s, k] |w_k - (D^{-1} U U^T D w)_k| <=
||(I - U U^T) D w||_1``, computed exactly for every alpha of every call; a call with an alpha above the bound raises
(it can only be one outside the range the basis was built for).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from owks_cli.core.signatures.wks import Spectrum, _positive, _weights
from owks_cli.errors import NumericalError, ParameterError

#: Largest change of any vertex's value that :meth:`OwksBasis.owks_rows` allows the projection: half the float32
#: spacing at 1, the area-weighted mean of every WKS (§4).
PROJECTION_BOUND = 2.0 ** -24
#: The rank is chosen so that the basis reproduces the weights of the grid and of its midpoints with this margin below
#: the bound (the error between grid points is smooth in alpha: the midpoints match 20,000 random alphas to 10 %).
RANK_MARGIN = 64
#: Alphas of the grid the basis is fitted to, geometrically spaced over the range.
GRID = 128
#: Vertices per product of :meth:`OwksBasis.rows`: 100 particles' float64 values of 512 vertices (410 kB) are rounded
#: to float32 while in cache (9.5k vertices, rank 22: 1.66 ms against 2.43 ms for the whole product, then rounded; the
#: same values bit for bit: each is one dot product over the rank, whatever the columns around it).
COLUMNS = 512


@dataclass(frozen=True)
class OwksBasis:
    """OWKS rows ``(S, n)`` for S alphas in ``[lo, hi]`` of one shape, from its rank-r projection (module docstring).

    Bt : (r, n) float64 array, ``(phi2 D^{-1} U)^T``
    U : (K, r) float64 array, orthonormal columns
    colmax : (K,) float64 array, > 0, D's diagonal: the largest value of each column of phi^2
    log_E : (K,) float array, log of the kept eigenvalues
    e1, delta : float, the first energy and the energy step of the shape's grid
    alpha_range : (lo, hi), the alphas the basis was fitted to
    mass : (n,) float array or None, vertex areas (histogram weights)
    """

    Bt: np.ndarray
    U: np.ndarray
    colmax: np.ndarray
    log_E: np.ndarray
    e1: float
    delta: float
    alpha_range: tuple[float, float]
    mass: np.ndarray | None = None

    @classmethod
    def from_spectrum(cls, spectrum: Spectrum, alpha_range: tuple[float, float],
                      bound: float = PROJECTION_BOUND) -> "OwksBasis":
        """The basis of ``spectrum`` for alphas in ``alpha_range`` = (lo, hi), 0 < lo <= hi.

        The rank is the smallest that reproduces the weights at ``GRID`` alphas and at their midpoints within
        ``bound / RANK_MARGIN``; at most K (then the projection is exact).
        """
        try:
            lo, hi = (float(a) for a in alpha_range)
        except (TypeError, ValueError):
            raise ParameterError(f"alpha_range: expected a pair (lo, hi), got {alpha_range!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
            raise ParameterError(f"alpha_range: expected finite 0 < lo <= hi, got {alpha_range!r}")
        if not bound > 0:
            raise ParameterError(f"bound: expected a value > 0, got {bound}")
        phi2, log_E = spectrum.phi2, spectrum.log_E
        colmax = np.maximum(phi2.max(axis=0).astype(float), np.finfo(float).tiny)
        grid = np.geomspace(lo, hi, GRID)
        mids = np.sqrt(grid[1:] * grid[:-1])
        fit = _weights(log_E, spectrum.e1, grid * spectrum.delta) * colmax[:, None]
        check = np.hstack([fit, _weights(log_E, spectrum.e1, mids * spectrum.delta) * colmax[:, None]])
        U, sv = np.linalg.svd(fit, full_matrices=False)[:2]
        # A rank r leaves the fit's columns an error of Frobenius norm sqrt(sum_{i >= r} s_i^2), so one of them an l1
        # norm of at least that / sqrt(GRID): ranks where this is twice the bound cannot pass and are not tried
        # (SHREC'11: 3 or 4 ranks tried instead of 16-23, a basis in 14 ms instead of 21; the same rank either way).
        tail = np.sqrt(np.cumsum((sv ** 2)[::-1])[::-1]) / np.sqrt(fit.shape[1])
        first = 1 + int(np.count_nonzero(tail[1:] > 2 * bound / RANK_MARGIN))
        r = next((r for r in range(first, U.shape[1] + 1) if _error(U[:, :r], check).max() <= bound / RANK_MARGIN),
                 U.shape[1])
        if r == U.shape[1] and r < len(log_E):  # fewer grid alphas than eigenvalues could not span the family
            U = np.eye(len(log_E))
            r = len(log_E)
        U = np.ascontiguousarray(U[:, :r])
        Bt = (U / colmax[:, None]).T @ phi2.astype(float, copy=False).T
        return cls(np.ascontiguousarray(Bt), U, colmax, log_E, spectrum.e1, spectrum.delta, (lo, hi),
                   spectrum.mass)

    @property
    def n(self) -> int:
        """Number of vertices."""
        return self.Bt.shape[1]

    @property
    def rank(self) -> int:
        """r, the number of basis vectors."""
        return self.Bt.shape[0]

    def owks_rows(self, alphas, bound: float = PROJECTION_BOUND) -> np.ndarray:
        """OWKS for each alpha as rows, (S, n) float32: each value within ``bound`` of the exact
        :meth:`Spectrum.owks` (with the basis's phi^2), plus the rounding of a float64 product rounded to float32.

        ``rows(coefficients(alphas))``: callers that bin the rows a block at a time take the two steps themselves.

        Raises
        ------
        NumericalError
            When an alpha's weights lie farther than ``bound`` from the basis's span (outside ``alpha_range``).
        """
        return self.rows(self.coefficients(alphas, bound))

    def coefficients(self, alphas, bound: float = PROJECTION_BOUND) -> np.ndarray:
        """(r, S) float64: each alpha's coordinates ``U^T D w(alpha)`` in the basis (see :meth:`owks_rows`)."""
        alphas = _positive("alpha", alphas)
        DW = _weights(self.log_E, self.e1, alphas * self.delta) * self.colmax[:, None]
        C = self.U.T @ DW
        err = _error(self.U, DW, C)
        if np.any(err > bound):
            i = int(np.argmax(err))
            lo, hi = self.alpha_range
            raise NumericalError(
                f"alpha = {alphas[i]:.6g}: the OWKS basis fitted to alpha in [{lo:.6g}, {hi:.6g}] moves values by up "
                f"to {err[i]:.2e}, above the bound {bound:.2e}")
        return C

    def rows(self, C: np.ndarray) -> np.ndarray:
        """(S, n) float32 OWKS rows of coefficients ``C`` (r, S) from :meth:`coefficients` (any subset of its
        columns: a row depends on its own column only)."""
        C = np.asarray(C, dtype=float)
        n = self.n
        out = np.empty((C.shape[1], n), np.float32)
        # COLUMNS vertices at a time, so that the float64 product is rounded while it is in cache.
        scratch = np.empty((C.shape[1], min(COLUMNS, n)))
        for i in range(0, n, COLUMNS):
            part = scratch[:, :min(COLUMNS, n - i)]
            np.matmul(C.T, self.Bt[:, i:i + COLUMNS], out=part)
            out[:, i:i + COLUMNS] = part
        return out


def _error(U: np.ndarray, DW: np.ndarray, C: np.ndarray | None = None) -> np.ndarray:
    """``||(I - U U^T) DW||_1`` of each column (``C = U^T DW`` when the caller has it)."""
    return np.abs(DW - U @ (U.T @ DW if C is None else C)).sum(axis=0)
