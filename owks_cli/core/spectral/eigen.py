"""Generalized eigenpairs ``L phi = lambda M phi``: solver registry, conventions and residual checks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from owks_cli.core.spectral.checks import quality
from owks_cli.errors import NumericalError, ParameterError, check_int

#: The reference call's shift: below 0 so that L - sigma M is positive definite, yet far below lambda_1 (> 1 on a
#: unit-area mesh). Not closer to 0: with two components, -1e-8 gives null-space residuals of 4.4e-8 (the
#: factor is nearly singular twice over), -1e-5 gives 4.4e-12, and a connected mesh 1.1e-13 with either.
REFERENCE_SIGMA = -1e-5


@dataclass(frozen=True)
class EigenResult:
    """Eigenpairs and their quality.

    evals : (k,) float array, ascending
    evecs : (n, k) float array, M-orthonormal, each column's largest-magnitude entry positive
    residual : max_i ||L phi_i - lambda_i M phi_i|| / (max(|lambda_i|, 1) ||M phi_i||)
    orthogonality : max |Phi^T M Phi - I|
    """

    evals: np.ndarray
    evecs: np.ndarray
    residual: float
    orthogonality: float
    solver: str


def reference_solver(L: sp.spmatrix, mass: np.ndarray, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The reference solver (docs/method.md §3): scipy's ARPACK ``eigsh``, shift-invert around a small negative shift.

    Parameters
    ----------
    L : (n, n) sparse PSD matrix
    mass : (n,) float array, diagonal of M
    k : int, number of pairs
    seed : int, seeds ARPACK's start vector

    Returns
    -------
    evals : (k,) float array (any order)
    evecs : (n, k) float array
    """
    n = L.shape[0]
    v0 = np.random.default_rng(seed).standard_normal(n)
    M = sp.diags(mass).tocsc()
    return sla.eigsh(L.tocsc(), k=k, M=M, sigma=REFERENCE_SIGMA, which="LM", v0=v0)


def _reference(L, mass, k, seed=0):
    return *reference_solver(L, mass, k, seed=seed), None


def _fast(L, mass, k, seed=0):
    from owks_cli.core.spectral.eigen_fast import measured_solver

    return measured_solver(L, mass, k, seed=seed)


def _solver_label(solver: str) -> str:
    """The solver's name as recorded in artefacts; the fast one says which factorisation it used."""
    if solver != "fast":
        return solver
    from owks_cli.core.spectral import eigen_fast

    return f"fast ({eigen_fast.BACKEND})"


#: ``auto`` is not a solver of its own: :func:`eigenpairs` tries ``fast`` and falls back to ``reference``. Each returns
#: (evals, evecs, measured): measured, (residual, orthogonality) of :func:`quality` for the returned pairs as the
#: solver's own checks found them, or None (then :func:`quality` computes them).
SOLVERS: dict[str, Callable[..., tuple]] = {"reference": _reference, "fast": _fast}
SOLVER_CHOICES = ("auto", *SOLVERS)


def canonicalize(evals: np.ndarray, evecs: np.ndarray, copy: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Sort pairs ascending and flip each eigenvector so its largest-magnitude entry is positive.

    ``copy=False``: ascending C-ordered float64 ``evecs`` are flipped in place (a solver's own array; a copy costs
    ~10 ms at 9.5k x 300).
    """
    order = np.argsort(evals, kind="stable")
    evals = np.asarray(evals, dtype=float)[order]
    # A copy unless told (the caller's is not modified); a plain one when the pairs come ascending (column indexing is
    # 4x slower).
    evecs = np.asarray(evecs, dtype=float)
    if not np.array_equal(order, np.arange(len(order))):
        evecs = np.ascontiguousarray(evecs[:, order])
    elif copy or not evecs.flags.c_contiguous:
        evecs = evecs.copy(order="C")
    # The largest-magnitude entry's sign from each column's max and min (row-wise reductions, ~10x quicker than an
    # argmax down the columns); a column whose max and -min tie takes the sign of the first of them, as argmax would.
    top, bottom = evecs.max(axis=0), evecs.min(axis=0)
    signs = np.where(top >= -bottom, 1.0, -1.0)
    for j in np.flatnonzero((top == -bottom) & (top > 0)):
        signs[j] = np.sign(evecs[np.argmax(np.abs(evecs[:, j])), j])
    evecs *= signs
    return evals, evecs


def eigenpairs(
    L: sp.spmatrix,
    mass: np.ndarray,
    k: int = 300,
    solver: str = "reference",
    seed: int = 0,
    tol: float = 1e-8,
) -> EigenResult:
    """The k smallest generalized eigenpairs of ``L phi = lambda M phi``, M-orthonormal and ascending.

    Parameters
    ----------
    L : (n, n) sparse PSD matrix (cotangent stiffness)
    mass : (n,) float array, diagonal of M
    k : int
        Number of pairs; clamped to n - 1 on tiny meshes.
    solver : str
        A key of :data:`SOLVERS`, or ``"auto"``: the fast solver, and the reference when the fast one cannot
        certify its result or misses the tolerance (``EigenResult.solver`` says which, and why).
    seed : int
        Seed of the solver's random start.
    tol : float
        Both the residual and the orthogonality must stay below it.

    Raises
    ------
    NumericalError
        When the pairs fail the tolerance.
    """
    n = L.shape[0]
    check_int("k", k)
    if n < 3:
        raise ParameterError(f"L: expected at least 3 vertices, got {n}")
    if solver not in SOLVER_CHOICES:
        raise ParameterError(f"solver: expected one of {', '.join(SOLVER_CHOICES)}, got {solver!r}")
    k = min(k, n - 1)
    if solver == "auto":
        try:
            return _solve(L, mass, k, "fast", seed, tol)
        except NumericalError as exc:
            res = _solve(L, mass, k, "reference", seed, tol)
            return EigenResult(res.evals, res.evecs, res.residual, res.orthogonality, f"reference (fast: {exc})")
    return _solve(L, mass, k, solver, seed, tol)


def _solve(L, mass, k: int, solver: str, seed: int, tol: float) -> EigenResult:
    evals, evecs, measured = SOLVERS[solver](L, mass, k, seed=seed)
    evals, evecs = canonicalize(evals, evecs, copy=False)  # sorting and sign flips change neither measure
    residual, ortho = measured or quality(L, mass, evals, evecs)
    if not (residual <= tol and ortho <= tol):
        raise NumericalError(
            f"eigenpairs ({solver}): residual {residual:.2e} / orthogonality {ortho:.2e} exceed tolerance {tol:.0e}"
        )
    return EigenResult(evals, evecs, residual, ortho, _solver_label(solver))
