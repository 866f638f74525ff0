"""Classical (Torgerson) multidimensional scaling of a dissimilarity matrix, as in the paper's Figs. 7-8."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from owks_cli.core.retrieval.distances import check_distance_matrix
from owks_cli.errors import ParameterError, check_int


def classical_mds(D, dim: int = 2) -> np.ndarray:
    """Embed N shapes in ``dim`` dimensions; each axis's largest-magnitude coordinate is positive.

    ``B = -0.5 J D^2 J`` with ``J = I - 11^T / N`` (double centring of the squared dissimilarities); the
    coordinates are the ``dim`` eigenvectors of ``B`` with the largest eigenvalues, each scaled by
    ``sqrt(max(eigenvalue, 0))``. For Euclidean distances between points of R^dim this recovers the
    points up to a rigid motion, centred at the origin.

    Parameters
    ----------
    D : (N, N) float array, symmetric dissimilarities (relative asymmetry up to 1e-8 is averaged away)
    dim : int, 1 <= dim <= N

    Returns
    -------
    Y : (N, dim) float array, axes by decreasing eigenvalue; an axis whose eigenvalue is <= 0 (D not
        Euclidean enough to fill it) is all zeros. Axes of equal eigenvalues are determined only up to a
        rotation within their eigenspace.
    """
    D, _ = check_distance_matrix(D)
    n = D.shape[0]
    check_int("dim", dim, 1, n)
    asym = np.abs(D - D.T).max()
    if asym > 1e-8 * max(np.abs(D).max(), np.finfo(float).tiny):
        raise ParameterError(f"D: expected a symmetric matrix, got max |D - D^T| = {asym:.3g}")
    S = (0.5 * (D + D.T)) ** 2
    # double centring without forming J: subtract row and column means, add back the grand mean
    row = S.mean(axis=1)
    B = -0.5 * (S - row[:, None] - row[None, :] + row.mean())
    evals, evecs = sla.eigh(B, subset_by_index=[n - dim, n - 1])
    evals, evecs = evals[::-1], evecs[:, ::-1]
    Y = evecs * np.sqrt(np.maximum(evals, 0.0))
    idx = np.argmax(np.abs(Y), axis=0)
    signs = np.sign(Y[idx, np.arange(dim)])
    signs[signs == 0] = 1.0
    return Y * signs
