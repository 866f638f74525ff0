"""Wave kernel signature (Aubry et al. 2011) on the paper's energy grid, and OWKS = WKS at the first energy.

Conventions (docs/method.md §4): eigenpairs of a unit-area mesh, ascending, M-orthonormal, lambda_0 ~ 0 included in
the input and dropped here; ``delta = (e_max - e_min) / M`` (the paper's, not Aubry's ``/(M - 1)``);
``sigma = alpha * delta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from owks_cli.errors import ParameterError, check_array, check_int

#: The paper's "standard WKS" variance factor (sigma = 7 delta): the WKS baseline and the default alpha.
STANDARD_ALPHA = 7.0


def nonzero_spectrum(evals: np.ndarray, rel_eps: float = 1e-8) -> np.ndarray:
    """Mask of the eigenvalues kept by every spectral descriptor: ``lambda > rel_eps * lambda_max``.

    Parameters
    ----------
    evals : (k,) float array, ascending, ``evals[0]`` = lambda_0 ~ 0
    rel_eps : float
        Eigenvalues at or below ``rel_eps * max(evals)`` count as zero (one per connected component).

    Returns
    -------
    keep : (k,) bool array
        False for lambda_0 and every other near-zero eigenvalue.

    Raises
    ------
    ParameterError
        When evals is not ascending, has a clearly negative entry, or ``evals[0]`` is not ~0 (the input
        must be the spectrum as :func:`owks_cli.core.spectral.eigen.eigenpairs` returns it, lambda_0 included).
    """
    evals = check_array("evals", evals, ndim=1).astype(float, copy=False)
    if not 0 < rel_eps < 1:
        raise ParameterError(f"rel_eps: expected a value in (0, 1), got {rel_eps}")
    if evals.size == 0:
        raise ParameterError("evals: expected at least one eigenvalue, got none")
    if not evals[-1] > 0:
        raise ParameterError(f"evals: expected a positive largest eigenvalue, got {evals[-1]:.3g}: all {evals.size} "
                             "are ~0, as on a mesh of at least as many connected components (one zero eigenvalue "
                             "each), e.g. a triangle soup")
    if np.any(np.diff(evals) < 0):
        raise ParameterError("evals: expected ascending eigenvalues")
    tol = rel_eps * evals[-1]
    if evals[0] < -tol:
        raise ParameterError(f"evals: expected a positive semi-definite spectrum, got lambda_0 = {evals[0]:.3g}")
    if evals[0] > tol:
        raise ParameterError(
            f"evals: expected evals[0] = lambda_0 ~ 0 (<= {tol:.3g}), got {evals[0]:.3g}; "
            "pass the spectrum with lambda_0 included"
        )
    return evals > tol


def spectral_basis(evals: np.ndarray, evecs: np.ndarray, rel_eps: float = 1e-8,
                   dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Log of the nonzero eigenvalues and the squared eigenvectors that go with them.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 ~ 0 included
    evecs : (n, k) float array, M-orthonormal columns
    rel_eps : float
        See :func:`nonzero_spectrum`.
    dtype : float64 or float32, the precision of phi2

    Returns
    -------
    log_E : (K,) float array
        ``log(E_1) <= ... <= log(E_K)`` of the kept eigenvalues.
    phi2 : (n, K) float array, C-contiguous, ``dtype``
        ``evecs[:, kept] ** 2``, each value the square rounded once to ``dtype``.

    Raises
    ------
    ParameterError
        When shapes disagree or fewer than 2 eigenvalues remain.
    """
    keep = nonzero_spectrum(evals, rel_eps)
    evecs = check_array("evecs", evecs, ndim=2)
    if evecs.shape[1] != keep.size:
        raise ParameterError(f"evecs: expected {keep.size} columns (one per eigenvalue), got {evecs.shape[1]}")
    if keep.sum() < 2:
        raise ParameterError(f"evals: expected at least 2 nonzero eigenvalues, got {int(keep.sum())}")
    log_E = np.log(np.asarray(evals, dtype=float)[keep])
    # Float32 eigenvectors (as eigen.h5 stores them) squared straight in float32, with no float64 copy between: the
    # square is rounded once, so it equals the float64 square (exact) rounded to float32. A kept suffix (lambda_0
    # alone dropped) is a view, not a copy.
    first = int(np.argmax(keep))
    kept = evecs[:, first:] if keep[first:].all() else evecs[:, keep]
    phi2 = np.square(kept, dtype=np.result_type(kept.dtype, dtype)).astype(dtype, copy=False)
    return log_E, np.ascontiguousarray(phi2)


def energy_grid(log_E: np.ndarray, n_energies: int = 100) -> tuple[np.ndarray, float]:
    """The paper's energies ``linspace(log E_1, log E_K / 1.02, M)`` and ``delta = (e_max - e_min) / M``.

    Parameters
    ----------
    log_E : (K,) float array, log of the nonzero eigenvalues
    n_energies : int
        M, the number of energies.

    Returns
    -------
    energies : (M,) float array, ascending, ``energies[0] = e_1 = log E_1``
    delta : float, > 0

    Raises
    ------
    ParameterError
        When ``e_max <= e_min``: the ``/ 1.02`` of docs/method.md §4 assumes a unit-area mesh, on which the
        spectrum spans far more than 2 % in log scale.
    """
    log_E = check_array("log_E", log_E, ndim=1)
    if log_E.size < 2:
        raise ParameterError(f"log_E: expected at least 2 values, got {log_E.size}")
    check_int("n_energies", n_energies)
    e_min = float(log_E.min())
    e_max = float(log_E.max()) / 1.02
    if not e_max > e_min:
        raise ParameterError(
            f"log_E: e_max = log(E_K)/1.02 = {e_max:.4g} is not above e_min = log(E_1) = {e_min:.4g}: the "
            f"{log_E.size} non-zero eigenvalues span too little for the WKS energy grid (a mesh this small or this "
            "regular, e.g. a tetrahedron; or one not normalised to unit area, see normalize_unit_area)"
        )
    return np.linspace(e_min, e_max, n_energies), (e_max - e_min) / n_energies


def _positive(name: str, values) -> np.ndarray:
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values) & (values > 0)):
        raise ParameterError(f"{name}: expected finite values > 0, got {values}")
    return values


def _weights(log_E: np.ndarray, energies: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """Normalised band-pass weights ``g_k / sum_k g_k``, (K, P) for energies and sigmas broadcast to (P,).

    The largest exponent of each column is subtracted before ``exp``, so a tiny sigma gives weight 1 to
    the nearest log-eigenvalue instead of 0 / 0.
    """
    e, s = np.broadcast_arrays(energies, sigmas)
    a = -((e[None, :] - log_E[:, None]) ** 2) / (2.0 * s[None, :] ** 2)
    g = np.exp(a - a.max(axis=0, keepdims=True))
    return g / g.sum(axis=0, keepdims=True)


def wks(phi2: np.ndarray, log_E: np.ndarray, energies, sigmas) -> np.ndarray:
    """WKS, ``sum_k phi_k^2 g_k / sum_k g_k`` with ``g_k = exp(-(e - log E_k)^2 / (2 sigma^2))``, divided by C_e.

    The one WKS function: ``energies`` and ``sigmas`` (scalars or 1-D) broadcast to P columns, computed in
    one (n, K) @ (K, P) product: all M energies at one sigma (the multi-scale signature), or one energy at
    a whole swarm's sigmas (the optimizer). The weights take phi2's precision: a float32 basis streams half
    the memory (the product is memory-bound).

    Parameters
    ----------
    phi2 : (n, K) float array, from :func:`spectral_basis`
    log_E : (K,) float array, from :func:`spectral_basis`
    energies : float or (P,) float array, finite
    sigmas : float or (P,) float array, > 0

    Returns
    -------
    (n, P) float array, >= 0
    """
    # phi2 is not scanned for NaN here: this is the optimizer's hot path and spectral_basis already checked it.
    phi2 = np.asarray(phi2)
    log_E = check_array("log_E", log_E, ndim=1)
    if phi2.ndim != 2 or phi2.shape[1] != log_E.size:
        raise ParameterError(f"phi2: expected shape (n, {log_E.size}), got {phi2.shape}")
    energies = np.atleast_1d(np.asarray(energies, dtype=float))
    if energies.ndim != 1 or not np.all(np.isfinite(energies)):
        raise ParameterError(f"energies: expected finite values, got {energies}")
    sigmas = _positive("sigmas", sigmas)
    if not (energies.size == sigmas.size or 1 in (energies.size, sigmas.size)):
        raise ParameterError(f"energies, sigmas: expected equal lengths or one of length 1, got {energies.size} "
                             f"and {sigmas.size}")
    return phi2 @ in_precision(_weights(log_E, energies, sigmas), phi2.dtype)


def in_precision(W: np.ndarray, dtype) -> np.ndarray:
    """Spectral weights W (>= 0) cast to the basis precision, with those that would be subnormal there set to 0.

    Subnormal operands slow OpenBLAS's products ~10x: SHREC'11, 9.5k x 299 by 100 columns in float32: 76 ms
    against 5.7 ms; the float64 HKS at 100 times (209 subnormal weights of 30k): 69 ms against ~8. A flushed weight
    is below the smallest normal (1.2e-38, 2.2e-308), so a value changes only if it is itself ~1e7 times that:
    no signature owks computes is (each has a term of the first eigenvalues of order 1).
    """
    W = W.astype(dtype, copy=True)
    W[W < np.finfo(dtype).tiny] = 0.0
    return W


@dataclass(frozen=True)
class Spectrum:
    """What the signatures need of one shape; the one place where alpha becomes sigma (``alpha * delta``).

    phi2 : (n, K) float array, squared M-orthonormal eigenvectors without the null space
    log_E : (K,) float array, log of the kept eigenvalues
    energies : (M,) float array, the energy grid (energies[0] = e_1)
    delta : float, energy step
    mass : (n,) float array or None, vertex areas (histogram weights)
    """

    phi2: np.ndarray
    log_E: np.ndarray
    energies: np.ndarray
    delta: float
    mass: np.ndarray | None = None

    @classmethod
    def from_eigen(cls, evals: np.ndarray, evecs: np.ndarray, mass: np.ndarray | None = None,
                   n_energies: int = 100, dtype=np.float64) -> "Spectrum":
        """``dtype=np.float32`` halves phi2's memory (the optimizer's choice: its :class:`OwksBasis` fits to it)."""
        log_E, phi2 = spectral_basis(evals, evecs, dtype=dtype)
        energies, delta = energy_grid(log_E, n_energies)
        return cls(phi2, log_E, energies, float(delta),
                   None if mass is None else np.asarray(mass, dtype=float))

    @property
    def e1(self) -> float:
        return float(self.energies[0])

    def sigma(self, alphas) -> np.ndarray:
        """``sigma = alpha * delta`` for each alpha (> 0, finite), (S,)."""
        return _positive("alpha", alphas) * self.delta

    def owks(self, alphas) -> np.ndarray:
        """OWKS = WKS(., e_1) for each alpha: (n, S) (alpha = 7: the paper's standard WKS)."""
        return wks(self.phi2, self.log_E, self.e1, self.sigma(alphas))

    def multiscale(self, alpha: float = STANDARD_ALPHA) -> np.ndarray:
        """WKS at every energy of the grid, one alpha: (n, M)."""
        return wks(self.phi2, self.log_E, self.energies, self.sigma(alpha))
