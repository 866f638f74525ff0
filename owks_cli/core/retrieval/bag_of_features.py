"""Bag of features (ShapeGoogle, Bronstein et al. 2011): per-vertex signatures quantised on a learnt vocabulary.

A shape becomes the area-weighted histogram of its vertices' soft word assignments (docs/method.md §13). The
vocabulary (feature standardisation, k-means words, assignment width) is learnt from training shapes only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from owks_cli.errors import NumericalError, ParameterError, check_array, check_int


def bof_features(signature: np.ndarray, columns: int) -> np.ndarray:
    """Log of ``columns`` evenly spaced columns of a positive multi-scale signature: (n, columns) float array.

    The logarithm makes the scales' values, which span orders of magnitude (HKS at small and large times),
    comparable in one Euclidean feature space.
    """
    S = check_array("signature", signature, ndim=2)
    check_int("columns", columns, 1, S.shape[1])
    pick = np.unique(np.linspace(0, S.shape[1] - 1, columns).round().astype(int))
    return np.log(np.maximum(np.asarray(S[:, pick], dtype=float), np.finfo(np.float32).tiny))


@dataclass(frozen=True)
class Vocabulary:
    """Words ``(W, f)`` in standardised feature space, the standardisation ``mean, scale (f,)`` and the soft
    assignment width ``sigma`` (median distance of a training feature to its nearest word)."""

    words: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    sigma: float

    def histogram(self, features: np.ndarray, mass: np.ndarray) -> np.ndarray:
        """Area-weighted soft word histogram of one shape, summing to 1: (W,) float array.

        Each vertex spreads its area over the words with weights ``exp(-d^2 / (2 sigma^2))``, normalised to 1
        (``d`` its distance to the word), so the histogram varies smoothly with the features.
        """
        Z = (np.asarray(features, float) - self.mean) / self.scale
        d2 = _squared_distances(Z, self.words)
        logits = -(d2 - d2.min(axis=1, keepdims=True)) / (2.0 * self.sigma**2)  # shifted: no underflow to 0/0
        A = np.exp(logits)
        A /= A.sum(axis=1, keepdims=True)
        h = np.asarray(mass, float) @ A
        return h / h.sum()


def _squared_distances(Z: np.ndarray, C: np.ndarray) -> np.ndarray:
    return np.maximum((Z * Z).sum(1)[:, None] - 2.0 * Z @ C.T + (C * C).sum(1)[None, :], 0.0)


def learn_vocabulary(samples: np.ndarray, n_words: int, seed: int = 0, iterations: int = 30) -> Vocabulary:
    """k-means (k-means++ start, ``scipy.cluster.vq.kmeans2``, seeded) on standardised training features: the words of
    ``kmeans2(Z, n_words, iter=iterations, minit="++", seed=seed)``, bit for bit (:func:`_kmeans_pp`).

    Parameters
    ----------
    samples : (m, f) float array, features of training vertices only, m >= n_words
    n_words : int >= 2, vocabulary size W
    seed : int, fixes the k-means++ draws: the same samples and seed give the same words
    iterations : int >= 1, Lloyd iterations

    Returns
    -------
    Vocabulary
    """
    X = check_array("samples", samples, ndim=2).astype(float, copy=False)
    check_int("n_words", n_words, 2)
    if X.shape[0] < n_words:
        raise ParameterError(f"samples: expected at least n_words = {n_words} feature vectors, got {X.shape[0]}")
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale == 0] = 1.0
    Z = (X - mean) / scale
    from scipy.cluster.vq import kmeans2  # here: placing a query in a vocabulary needs no scipy.spatial

    words, _ = kmeans2(Z, _kmeans_pp(Z, n_words, seed), iter=check_int("iterations", iterations), minit="matrix")
    near = np.sqrt(_squared_distances(Z, words).min(axis=1))
    sigma = float(np.median(near))
    if not sigma > 0:
        raise NumericalError("samples: half the training features coincide with a word (sigma = 0); "
                             "the signatures are degenerate")
    return Vocabulary(words, mean, scale, sigma)


def _kmeans_pp(Z: np.ndarray, k: int, seed: int) -> np.ndarray:
    """The k-means++ start of ``kmeans2(Z, k, minit="++", seed=seed)``, bit for bit: (k, f) float array.

    scipy recomputes every chosen word's distances to all the points for each new word (k^2 / 2 distance passes:
    3.6 s of SHREC'11's 300 000 features, 64 words); the running minimum of each word's distances, taken once, is
    the same minimum, and the draws are scipy's (a ``RandomState(seed)``, as ``check_random_state`` makes).
    """
    from scipy.spatial.distance import cdist

    rng = np.random.RandomState(seed)
    words = np.empty((k, Z.shape[1]))
    words[0] = Z[rng.randint(Z.shape[0], dtype=np.int64)]
    D2 = np.full(Z.shape[0], np.inf)
    for i in range(1, k):
        np.minimum(D2, cdist(words[i - 1:i], Z, metric="sqeuclidean")[0], out=D2)
        cumprobs = (D2 / D2.sum()).cumsum()
        words[i] = Z[int(np.searchsorted(cumprobs, rng.uniform()))]
    return words
