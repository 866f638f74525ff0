"""Global point signature (Rustamov 2007): the embedding ``phi_i / sqrt(E_i)`` and its distance histogram."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError, check_array
from .histogram import weighted_histogram
from .wks import nonzero_spectrum

#: Pairs whose difference vectors are formed at once: bounds memory to about 10 MB at K = 300.
_CHUNK = 4096


def gps_embedding(evals: np.ndarray, evecs: np.ndarray, n_components: int | None = None) -> np.ndarray:
    """GPS coordinates ``phi_i(s) / sqrt(E_i)`` over the nonzero eigenvalues, lowest frequency first.

    Euclidean distances in this space are invariant to eigenvector signs and to rotations inside an
    eigenspace that is kept whole.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 included
    evecs : (n, k) float array, M-orthonormal
    n_components : int or None
        Keep the first this many nonzero eigenpairs; None keeps all. Clamped to the number available
        (as eigenpairs clamps k on tiny meshes).

    Returns
    -------
    (n, K) float array
    """
    keep = nonzero_spectrum(evals)
    evecs = check_array("evecs", evecs, ndim=2)
    if evecs.shape[1] != keep.size:
        raise ParameterError(f"evecs: expected {keep.size} columns (one per eigenvalue), got {evecs.shape[1]}")
    idx = np.flatnonzero(keep)
    if n_components is not None:
        if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise ParameterError(f"n_components: expected an integer >= 1 or None, got {n_components!r}")
        idx = idx[:n_components]
    E = np.asarray(evals, dtype=float)[idx]
    return np.asarray(evecs, dtype=float)[:, idx] / np.sqrt(E)


def gps_pair_distances(embedding: np.ndarray, mass: np.ndarray, n_pairs: int = 100_000, seed=0) -> np.ndarray:
    """GPS distances between random vertex pairs drawn with probability proportional to vertex area.

    Both ends of a pair are drawn independently, so the pairs sample the surface, not the mesh, and
    their distribution does not depend on the resolution. Pairs that draw the same vertex twice are
    discarded (a zero-measure event on the surface). Pool these over a collection with
    :func:`~owks_cli.histogram.shared_range` to get the range that :func:`gps_distance_histogram` needs.

    Parameters
    ----------
    embedding : (n, K) float array, from :func:`gps_embedding`
    mass : (n,) float array, > 0, vertex areas (mass diagonal)
    n_pairs : int, >= 1, pairs drawn (before discarding self-pairs)
    seed : int or numpy.random.Generator
        Seeds ``numpy.random.default_rng``: the same seed gives the same pairs.

    Returns
    -------
    (p,) float array, >= 0, ``p <= n_pairs``
    """
    embedding = check_array("embedding", embedding, ndim=2).astype(float, copy=False)
    n = embedding.shape[0]
    if n < 2:
        raise ParameterError(f"embedding: expected at least 2 vertices, got {n}")
    mass = check_array("mass", mass, shape=(n,)).astype(float, copy=False)
    if np.any(mass <= 0):
        raise ParameterError(f"mass: expected values > 0, got {int(np.sum(mass <= 0))} that are not")
    if isinstance(n_pairs, bool) or not isinstance(n_pairs, (int, np.integer)) or n_pairs < 1:
        raise ParameterError(f"n_pairs: expected an integer >= 1, got {n_pairs!r}")
    rng = np.random.default_rng(seed)
    p = mass / mass.sum()
    i = rng.choice(n, size=n_pairs, p=p)
    j = rng.choice(n, size=n_pairs, p=p)
    distinct = i != j
    i, j = i[distinct], j[distinct]
    if i.size == 0:
        raise ParameterError("mass: every sampled pair drew the same vertex twice; increase n_pairs")
    return np.concatenate(
        [np.linalg.norm(embedding[i[s : s + _CHUNK]] - embedding[j[s : s + _CHUNK]], axis=1) for s in range(0, i.size, _CHUNK)]
    )


def gps_distance_histogram(
    embedding: np.ndarray,
    mass: np.ndarray,
    n_pairs: int = 100_000,
    bins: int = 10,
    seed=0,
    range_=None,
) -> np.ndarray:
    """Rustamov's global descriptor: normalised histogram of :func:`gps_pair_distances` (unweighted counts).

    Parameters
    ----------
    embedding : (n, K) float array, from :func:`gps_embedding`
    mass : (n,) float array, > 0, vertex areas (mass diagonal)
    n_pairs : int, >= 1
    bins : int, >= 1
    seed : int or numpy.random.Generator
    range_ : (lo, hi) or None
        Shared distance range of the shapes compared; None: this shape's own ``[0, 99 % quantile]``.
        Distances outside are clipped into the end bins (see :func:`~owks_cli.histogram.weighted_histogram`).

    Returns
    -------
    (bins,) float array, summing to 1
    """
    d = gps_pair_distances(embedding, mass, n_pairs=n_pairs, seed=seed)
    return weighted_histogram(d, None, bins=bins, range_=range_)
