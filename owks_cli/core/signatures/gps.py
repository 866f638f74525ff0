"""Global point signature (Rustamov 2007): the embedding ``phi_i / sqrt(E_i)`` and its distance histogram."""

from __future__ import annotations

import numpy as np

from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import ParameterError, check_array, check_int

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
        check_int("n_components", n_components)
        idx = idx[:n_components]
    E = np.asarray(evals, dtype=float)[idx]
    return np.asarray(evecs, dtype=float)[:, idx] / np.sqrt(E)


def gps_pair_distances(embedding: np.ndarray, mass: np.ndarray, n_pairs: int = 100_000, seed=0) -> np.ndarray:
    """GPS distances between random vertex pairs drawn with probability proportional to vertex area.

    Both ends of a pair are drawn independently, so the pairs sample the surface, not the mesh, and
    their distribution does not depend on the resolution. Pairs that draw the same vertex twice are
    discarded (a zero-measure event on the surface). Pool these over a collection with
    :func:`~owks_cli.core.histogram.shared_range` to get the range that a histogram of these distances needs.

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
    check_int("n_pairs", n_pairs)
    rng = np.random.default_rng(seed)
    p = mass / mass.sum()
    i = rng.choice(n, size=n_pairs, p=p)
    j = rng.choice(n, size=n_pairs, p=p)
    distinct = i != j
    i, j = i[distinct], j[distinct]
    if i.size == 0:
        raise ParameterError("mass: every sampled pair drew the same vertex twice; increase n_pairs")
    return np.concatenate(
        [np.linalg.norm(embedding[i[s : s + _CHUNK]] - embedding[j[s : s + _CHUNK]], axis=1)
         for s in range(0, i.size, _CHUNK)]
    )
