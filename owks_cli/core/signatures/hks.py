"""Heat kernel signature (Sun et al. 2009) and its scale-invariant version (Bronstein and Kokkinos 2010).

The heat kernel diagonal ``h(s, t) = sum_k exp(-lambda_k t) phi_k(s)^2`` runs over every eigenpair passed,
lambda_0 included (as in both papers: the constant mode is what the heat tends to, and with it the
tau-derivative of ``log h`` decays to 0 at large t, which SI-HKS's shift invariance needs). Only the time
grid uses the nonzero eigenvalues E_1 <= ... <= E_K (docs/method.md §5).
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.signatures.heat_diagonal import heat_diagonal_blocks
from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import NumericalError, ParameterError, check_array, check_int

LN10 = float(np.log(10.0))


def _check_pairs(evals: np.ndarray, evecs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nonzero_spectrum(evals)  # ascending, lambda_0 ~ 0 present
    evals = np.asarray(evals, dtype=float)
    evecs = check_array("evecs", evecs, ndim=2)
    if evecs.shape[1] != evals.size:
        raise ParameterError(f"evecs: expected {evals.size} columns (one per eigenvalue), got {evecs.shape[1]}")
    return evals, evecs


def _check_times(times: np.ndarray) -> np.ndarray:
    times = check_array("times", times, ndim=1).astype(float, copy=False)
    if times.size == 0 or np.any(times <= 0):
        raise ParameterError("times: expected a non-empty array of values > 0")
    return times


def hks_times(evals: np.ndarray, n_times: int = 100) -> np.ndarray:
    """Sun et al.'s times: ``n_times`` log-spaced values in ``[4 ln 10 / E_K, 4 ln 10 / E_1]``.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 included
    n_times : int, >= 1

    Returns
    -------
    (T,) float array, ascending, > 0
    """
    check_int("n_times", n_times)
    keep = nonzero_spectrum(evals)
    E = np.asarray(evals, dtype=float)[keep]
    return np.geomspace(4 * LN10 / E[-1], 4 * LN10 / E[0], n_times)


def hks(evals: np.ndarray, evecs: np.ndarray, times: np.ndarray, scaled: bool = True,
        mass: np.ndarray | None = None) -> np.ndarray:
    """HKS ``h(s, t) = sum_k exp(-lambda_k t) phi_k(s)^2``, divided by the heat trace ``sum_k exp(-lambda_k t)``
    (with ``mass``: by the heat per unit area of the vertex's own connected component); each value within
    ``HEAT_BOUND`` (1e-10) relative of the full sum (:mod:`~owks_cli.core.signatures.heat_diagonal`).

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 included
    evecs : (n, k) float array, M-orthonormal
    times : (T,) float array, > 0
    scaled : bool
        True (default): Sun et al.'s scaling by the heat trace, so the area-weighted mean over a
        unit-area surface is 1. False: the raw diagonal h, whose area-weighted sum is the heat trace.
    mass : (n,) float array, > 0, the lumped mass M, or None
        With ``scaled``, each vertex's h is divided by ``Z_c(t) = sum_{s in c} M_s h(s, t) / area(c)`` over its
        component c (:func:`component_heat`), so that the area-weighted average over each component is 1; on a
        connected unit-area surface Z is the heat trace. On one with a few specks (a scan's), the trace counts every
        speck's constant mode: three specks divide the body's HKS at large t by 4 and move its histograms as far as
        another class's. Per component, the body keeps its own HKS, whatever area the specks took from it.

    Returns
    -------
    (n, T) float array, > 0
    """
    evals, evecs = _check_pairs(evals, evecs)
    times = _check_times(times)
    H = np.empty((evecs.shape[0], times.size))
    for block, values in heat_diagonal_blocks(evals, evecs, times):
        H[block] = values
    if not scaled:
        return H
    if mass is None:
        return H / np.exp(-np.outer(evals, times)).sum(axis=0)
    return H / component_heat(evals, evecs, mass, H)


def component_heat(evals: np.ndarray, evecs: np.ndarray, mass: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``Z(s, t) = sum_{s' in c(s)} M_s' H(s', t) / area(c(s))``, the heat per unit area of the component c(s) of each
    vertex: (n, T).

    The components are read from the eigenpairs, not the faces: the eigenvectors of the zero eigenvalues
    (:func:`~owks_cli.core.signatures.wks.nonzero_spectrum`) span the components' indicators, so
    ``P = Phi_0 Phi_0^T`` is ``1 / area(c)`` between two vertices of one component c and 0 otherwise, whatever basis
    of that space the solver returned, and ``Z = P M H``. On a connected unit-area mesh it is the heat trace.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 included
    evecs : (n, k) float array, M-orthonormal
    mass : (n,) float array, > 0
    H : (n, T) float array, the raw diagonal of :func:`hks` (``scaled=False``)
    """
    mass = check_array("mass", mass, shape=(evecs.shape[0],)).astype(float, copy=False)
    if np.any(mass <= 0):
        raise ParameterError("mass: expected positive vertex areas")
    zero = np.asarray(evecs[:, ~nonzero_spectrum(evals)], dtype=float)
    share = (zero ** 2).sum(axis=1)  # diag P: 1 / area of the vertex's component
    if not np.all(share > 0):
        raise NumericalError(f"evecs: {int(np.sum(~(share > 0)))} vertices lie on no component of the zero "
                             "eigenvalues' eigenvectors (a zero eigenvalue missing from the spectrum)")
    return zero @ (zero.T @ (mass[:, None] * H))


def sihks(
    evals: np.ndarray,
    evecs: np.ndarray,
    base: float = 2.0,
    tau_range: tuple[float, float] = (-24.0, 8.0),
    tau_step: float = 1.0 / 16.0,
    n_freqs: int = 6,
) -> np.ndarray:
    """Scale-invariant HKS: ``|FFT|`` of ``d/dtau log h(s, base**tau)``, its first ``n_freqs`` frequencies.

    Scaling the surface by c multiplies h by 1/c^2 and shifts it by ``2 log_base(c)`` in tau; the log
    and the derivative remove the factor, the FFT magnitude the shift (Bronstein and Kokkinos 2010).
    The shift is exact only while the signal stays inside the window, so the defaults differ from
    the paper's (base 2, tau in [1, 25] by 1/16, 6 frequencies), which suit its un-normalised meshes:
    here base 2, tau in [-24, 8] by 1/16 (513 times, t from 6e-8 to 256). On a unit-area mesh with
    k = 300 (E_K ~ 4e3 by Weyl's law, E_1 ~ 1 to 30) the derivative is negligible at both ends, with
    about 5 octaves (scale factors up to ~5) to spare either side.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 included
    evecs : (n, k) float array, M-orthonormal
    base : float, > 1
    tau_range : (float, float), tau_min < tau_max
    tau_step : float, > 0
    n_freqs : int
        Number of frequencies kept, the zero frequency first.

    Returns
    -------
    (n, n_freqs) float array, >= 0
        ``|sum_j d_j exp(-2 pi i f j / N)| * tau_step`` for f = 0 .. n_freqs - 1, with the N forward
        differences ``d_j = (log h_{j+1} - log h_j) / tau_step``: the step factors make it approximate
        the continuous transform, whatever the sampling.

    Raises
    ------
    NumericalError
        When h is 0 at some vertex (every eigenvector vanishes there).
    """
    evals, evecs = _check_pairs(evals, evecs)
    base, tau_step = float(base), float(tau_step)
    if not (np.isfinite(base) and base > 1):
        raise ParameterError(f"base: expected a finite value > 1, got {base}")
    if not (np.isfinite(tau_step) and tau_step > 0):
        raise ParameterError(f"tau_step: expected a finite value > 0, got {tau_step}")
    try:
        lo, hi = (float(x) for x in tau_range)
    except (TypeError, ValueError):
        raise ParameterError(f"tau_range: expected a pair (tau_min, tau_max), got {tau_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ParameterError(f"tau_range: expected finite (tau_min, tau_max) with tau_min < tau_max, got {tau_range}")
    taus = np.arange(lo, hi + 0.5 * tau_step, tau_step)
    if taus.size < 3:
        raise ParameterError(f"tau_step: expected at most (tau_max - tau_min) / 2 = {(hi - lo) / 2}, got {tau_step}")
    n_avail = (taus.size - 1) // 2 + 1
    check_int("n_freqs", n_freqs, 1, n_avail)
    # The transform of the differences is linear in log h: one (n, T) x (T, 2 n_freqs) product of log h with the
    # differencing folded into the DFT's first n_freqs columns (N = T - 1), so the tau_step factors cancel:
    # sum_j (x_{j+1} - x_j) w^(f j) = sum_m x_m (w^(f (m - 1)) [m >= 1] - w^(f m) [m <= N - 1]), w = exp(-2 pi i / N).
    # Cheaper than a copy of the differences and full-length FFTs (a SHREC'11 mesh: 0.30 s against 0.54 s); a block
    # of h at a time, while it is in cache (with the low-rank heat weights: 40-44 ms a SHREC'11 mesh against 90 ms for
    # the full product of the whole h, docs/method.md §5).
    N = taus.size - 1
    m = np.arange(N + 1)[:, None]
    angle = -2 * np.pi * np.arange(n_freqs)[None, :] / N
    C = np.where(m >= 1, np.exp(1j * angle * (m - 1)), 0) - np.where(m <= N - 1, np.exp(1j * angle * m), 0)
    C = np.hstack([C.real, C.imag])
    X = np.empty((evecs.shape[0], 2 * n_freqs))
    vanishing = 0
    for block, H in heat_diagonal_blocks(evals, evecs, base**taus):
        # With lambda_0 ~ 0 present h >= phi_0(s)^2 at every t, so only a vertex where all modes vanish gives 0.
        positive = H > 0
        if not positive.all():
            vanishing += int(np.sum(~positive.all(axis=1)))
            continue
        X[block] = np.log(H) @ C
    if vanishing:
        raise NumericalError(f"sihks: the heat kernel diagonal is 0 at {vanishing} vertices (every eigenvector "
                             "vanishes there)")
    return np.hypot(X[:, :n_freqs], X[:, n_freqs:])
