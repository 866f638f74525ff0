"""How good a set of generalized eigenpairs is: residuals and M-orthogonality (docs/method.md §3).

Shared by the solvers (:mod:`owks_cli.core.spectral.eigen`, which checks what any solver returns, and
:mod:`owks_cli.core.spectral.eigen_fast`, which certifies its own pairs) and the eigen stage (the bound of the stored
float32 values).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def quality(L: sp.spmatrix, mass: np.ndarray, evals: np.ndarray, evecs: np.ndarray) -> tuple[float, float]:
    """Max relative residual and max deviation of Phi^T M Phi from the identity.

    The residual of pair i is ``||L phi - lambda M phi|| / (max(|lambda|, 1) ||M phi||)``; the floor of 1
    keeps lambda_0 ~ 0 from dividing by zero while staying relative for every other pair of a unit-area
    mesh (lambda_1 > 1 there).
    """
    # Column norms by einsum and in-place updates: the plain expressions' temporaries and strided norms take twice
    # as long at 9.5k x 300.
    Mphi = evecs * mass[:, None]
    R = L @ evecs
    R -= Mphi * evals
    denom = np.maximum(np.abs(evals), 1.0) * np.sqrt(np.einsum("ij,ij->j", Mphi, Mphi))
    residual = float(np.max(np.sqrt(np.einsum("ij,ij->j", R, R)) / denom))
    return residual, orthogonality(evecs, mass)


def orthogonality(evecs: np.ndarray, mass: np.ndarray) -> float:
    """``max |Phi^T M Phi - I|`` in float64, for ``evecs`` (n, k) in any float precision and ``mass`` (n,)."""
    return float(gram_deviation(evecs, mass).max())


def float32_orthogonality_bound(orthogonality64: float, n: int) -> float:
    """A bound of ``max |Phi32^T M Phi32 - I|`` for Phi32, M-orthonormal float64 eigenvectors rounded to float32, from
    the float64 vectors' measured :func:`orthogonality` and the vertex count n.

    Rounding to nearest moves each entry by at most ``u |phi|`` (u = 2^-24; below float32's smallest normal, by at
    most 2^-150), so each Gram entry by at most ``(2u + u^2) ||phi_i||_M ||phi_j||_M`` (Cauchy-Schwarz), the norms
    ``<= 1 + orthogonality64``; ``n`` float64 roundings of the measurement (``n eps``) and the subnormal entries
    (``2^-140``, for any mesh of unit area) are added. About 1.2e-7; measured values are ~2e-8.
    """
    u = 2.0 ** -24
    norms = 1.0 + float(orthogonality64)
    return float(orthogonality64) + (2 * u + u * u) * norms * norms + n * np.finfo(float).eps + 2.0 ** -140


def gram_deviation(evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """``|Phi^T M Phi - I|``, (k, k) float64, for ``evecs`` (n, k) in any float precision and ``mass`` (n,)."""
    D = np.asarray(evecs, dtype=float) * np.sqrt(mass)[:, None]
    G = D.T @ D  # symmetric: numpy hands A^T A to BLAS's rank-k update, half the product's work
    G[np.diag_indices_from(G)] -= 1.0
    return np.abs(G, out=G)
