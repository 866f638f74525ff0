"""Objectives for tuning the WKS variance alpha: the paper's class fitness and a discriminative one.

Both evaluate WKS at the first energy only, from cached squared eigenvectors, for a whole swarm at once:
one (n, K) @ (K, S) product per shape and iteration.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.histogram import pooled_quantile_from_tails, shared_ranges, tail_length, top_values, weighted_histograms
from owks_cli.core.signatures.wks import Spectrum
from owks_cli.errors import ParameterError


def _histogram_mse(v1, w1, v2, w2, bins: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """MSE between two shapes' histograms for each of S alphas; v1 (n1, S), v2 (n2, S) -> (S,)."""
    return np.mean((weighted_histograms(v1, w1, bins, lo, hi) - weighted_histograms(v2, w2, bins, lo, hi)) ** 2,
                   axis=1)


class ClassFitness:
    """The paper's per-class fitness: mean MSE between the reference's histogram and each other member's.

    Each pair's histograms share the bin range of the two shapes compared (docs/method.md §7). Callable on a swarm:
    ``(S, 1)`` alphas in, ``(S,)`` fitness out.
    """

    def __init__(self, shapes: list[Spectrum], reference: int = 0, bins: int = 10, quantile: float = 0.99,
                 weighted: bool = True):
        if len(shapes) < 2:
            raise ParameterError(f"shapes: the class fitness needs at least 2 shapes, got {len(shapes)}")
        if not 0 <= reference < len(shapes):
            raise ParameterError(f"reference: expected an index in 0..{len(shapes) - 1}, got {reference}")
        self.shapes, self.reference = shapes, reference
        self.bins, self.quantile, self.weighted = bins, quantile, weighted

    def __call__(self, X: np.ndarray) -> np.ndarray:
        alphas = np.asarray(X, float).reshape(len(X), -1)[:, 0]
        values = [s.owks(alphas) for s in self.shapes]
        weights = [s.mass if self.weighted else None for s in self.shapes]
        r, sizes = self.reference, [len(v) for v in values]
        # Each pair's range [0, q-quantile of both] comes from the shapes' largest values, found once per call
        # (an exact shortcut for np.quantile; WKS values are >= 0, so lo = 0).
        t = tail_length(sizes[r] + max(sizes), self.quantile)
        tails = [top_values(v, t) for v in values]
        out = np.zeros(len(alphas))
        for i in range(len(values)):
            if i == r:
                continue
            hi = pooled_quantile_from_tails([tails[r], tails[i]], [sizes[r], sizes[i]], self.quantile)
            out += _histogram_mse(values[r], weights[r], values[i], weights[i], self.bins, np.zeros_like(hi), hi)
        return out / (len(values) - 1)


class DiscriminativeFitness:
    """Mean within-class MSE divided by mean between-class MSE over all pairs of the given shapes.

    Histograms share the bin range of all shapes (docs/method.md §8). Lower is better; it cannot be won by flattening
    every signature to a constant, unlike :class:`ClassFitness`.
    """

    def __init__(self, shapes: list[Spectrum], labels, bins: int = 10, quantile: float = 0.99,
                 weighted: bool = True):
        labels = np.asarray(labels)
        if len(labels) != len(shapes):
            raise ParameterError(f"labels: expected {len(shapes)} entries, got {len(labels)}")
        same = labels[:, None] == labels[None, :]
        iu = np.triu_indices(len(shapes), 1)
        self.within, self.between = same[iu], ~same[iu]
        if not self.within.any() or not self.between.any():
            raise ParameterError("labels: the discriminative fitness needs two classes, one with >= 2 shapes")
        self.shapes, self.iu = shapes, iu
        self.bins, self.quantile, self.weighted = bins, quantile, weighted

    def histograms(self, alphas: np.ndarray) -> np.ndarray:
        """(S, N, b) histograms of every shape for every alpha, over the range shared by all shapes."""
        values = [s.owks(alphas) for s in self.shapes]
        lo, hi = shared_ranges(values, self.quantile)
        return np.stack([weighted_histograms(v, s.mass if self.weighted else None, self.bins, lo, hi)
                         for v, s in zip(values, self.shapes)], axis=1)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        alphas = np.asarray(X, float).reshape(len(X), -1)[:, 0]
        H = self.histograms(alphas)
        D = np.mean((H[:, :, None, :] - H[:, None, :, :]) ** 2, axis=-1)[:, self.iu[0], self.iu[1]]
        between = D[:, self.between].mean(axis=1)
        # All histograms identical gives 0/0: no discrimination at all, the ratio of a random descriptor.
        return np.where(between > 0, D[:, self.within].mean(axis=1) / np.where(between > 0, between, 1), 1.0)
