"""Objectives for tuning the WKS variance alpha: the paper's class fitness, its mean over classes, and a
discriminative one.

All evaluate WKS at the first energy only, for every particle of a call at once (the R lockstep runs' swarms,
:func:`owks_cli.core.optimize.mpso.mpso_runs`): one rank-r product per shape and call
(:meth:`OwksBasis.owks_rows`), then histograms along rows. The objectives over many shapes take a
``map_`` for their independent pieces (classes, shapes): a thread pool's ``map`` runs them on its threads, with
results identical to the builtin ``map``'s.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.histogram import PooledRowQuantile, pooled_quantile_with, row_histograms, tail_length, top_values
from owks_cli.core.signatures.owks_basis import OwksBasis
from owks_cli.errors import ParameterError

#: Most particles per block of the discriminative fitness's rows: a (32, 9.6k) float32 block is 1.2 MB, still in cache
#: when its tails are taken or it is binned (TOSCA's 38 training shapes, 100 particles: 5-11 % quicker a call than all
#: particles' rows at once, the same results bit for bit; the class fitness, whose members' rows are used once each,
#: gains nothing from blocks).
ROWS = 32
#: Most bytes of float32 OWKS rows the discriminative fitness holds at once (one block of particles, every shape).
HELD_BYTES = 512 << 20


def _alphas(X) -> np.ndarray:
    return np.asarray(X, float).reshape(len(X), -1)[:, 0]


def _blocks(S: int, most: int = ROWS) -> list[slice]:
    """S particles in blocks of at most ``min(most, ROWS)``, of nearly equal sizes (no block of one row alone where
    S > 1 and ``most`` > 1, so each block's product stays a matrix product)."""
    count = -(-S // max(1, min(most, ROWS)))
    edges = np.linspace(0, S, count + 1).round().astype(int)
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


class ClassFitness:
    """The paper's per-class fitness: mean MSE between the reference's histogram and each other member's.

    Each pair's histograms share the bin range of the two shapes compared (docs/method.md §7). Callable on a swarm:
    ``(S, 1)`` alphas in, ``(S,)`` fitness out.
    """

    def __init__(self, shapes: list[OwksBasis], reference: int = 0, bins: int = 10, quantile: float = 0.99,
                 weighted: bool = True):
        if len(shapes) < 2:
            raise ParameterError(f"shapes: the class fitness needs at least 2 shapes, got {len(shapes)}")
        if not 0 <= reference < len(shapes):
            raise ParameterError(f"reference: expected an index in 0..{len(shapes) - 1}, got {reference}")
        self.shapes, self.reference = shapes, reference
        self.bins, self.quantile, self.weighted = bins, quantile, weighted

    def __call__(self, X: np.ndarray) -> np.ndarray:
        alphas = _alphas(X)
        r, shapes = self.reference, self.shapes
        reference = shapes[r].owks_rows(alphas)
        weights = [s.mass if self.weighted else None for s in shapes]
        # Each pair's range [0, q-quantile of both] comes from the shapes' largest values (an exact shortcut for
        # np.quantile; WKS values are >= 0, so lo = 0).
        t = tail_length(shapes[r].n + max(s.n for s in shapes), self.quantile)
        top = top_values(reference, t, axis=1)
        # One member at a time, its values used while they are in cache and then dropped; then the reference over
        # every pair's range in one pass (docs/method.md §8).
        members = [i for i in range(len(shapes)) if i != r]
        his, histograms = [], []
        for i in members:
            values = shapes[i].owks_rows(alphas)
            hi = pooled_quantile_with(top, shapes[r].n, values, self.quantile)
            his.append(hi)
            histograms.append(row_histograms(values, weights[i], self.bins, np.zeros_like(hi), hi))
        his = np.stack(his, axis=1)  # (S, members)
        ref = row_histograms(reference, weights[r], self.bins, np.zeros_like(his), his)
        out = np.zeros(len(alphas))
        for j, h in enumerate(histograms):
            out += np.mean((ref[:, j] - h) ** 2, axis=1)
        return out / (len(shapes) - 1)


class MeanClassFitness:
    """Mean of the class fitness over several classes (the ``global`` objective of docs/method.md §9); ``map_``
    evaluates the classes."""

    def __init__(self, parts: list[ClassFitness], map_=map):
        if not parts:
            raise ParameterError("parts: the mean class fitness needs at least one class with >= 2 shapes")
        self.parts, self.map = parts, map_

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.mean(list(self.map(lambda f: f(X), self.parts)), axis=0)


class DiscriminativeFitness:
    """Mean within-class MSE divided by mean between-class MSE over all pairs of the given shapes.

    Histograms share the bin range of all shapes (docs/method.md §8). Lower is better; it cannot be won by flattening
    every signature to a constant, unlike :class:`ClassFitness`. ``map_`` evaluates the shapes.
    """

    def __init__(self, shapes: list[OwksBasis], labels, bins: int = 10, quantile: float = 0.99,
                 weighted: bool = True, map_=map):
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
        self._range = PooledRowQuantile([s.n for s in shapes], quantile)
        self.map = map_

    def histograms(self, alphas: np.ndarray) -> np.ndarray:
        """(S, N, b) histograms of every shape for every alpha, over the range shared by all shapes.

        A block of particles at a time (:func:`_blocks`, at most :data:`HELD_BYTES` of rows): every shape's OWKS rows
        of the block are computed once and held for both the range's tails and the histograms (SHREC'11's 300
        training shapes: 25 particles' rows take 285 MB; all 100 particles' would take 1.1 GB).
        """
        C = list(self.map(lambda s: s.coefficients(alphas), self.shapes))
        weights = [s.mass if self.weighted else None for s in self.shapes]
        out = np.empty((len(alphas), len(self.shapes), self.bins))
        for b in _blocks(len(alphas), max(1, HELD_BYTES // (4 * sum(s.n for s in self.shapes)))):
            rows = list(self.map(lambda j: self.shapes[j].rows(C[j][:, b]), range(len(self.shapes))))
            hi = self._range(lambda j: rows[j], self.map)  # WKS >= 0: lo = 0
            lo = np.zeros_like(hi)
            out[b] = np.stack(list(self.map(lambda j: row_histograms(rows[j], weights[j], self.bins, lo, hi),
                                            range(len(self.shapes)))), axis=1)
            rows = None  # this block's rows go before the next block's are made
        return out

    def __call__(self, X: np.ndarray) -> np.ndarray:
        from owks_cli.core.optimize.pair_mse import pair_mse  # here: the command line starts without numba

        D = pair_mse(self.histograms(_alphas(X)))  # (S, pairs) in np.triu_indices order
        between = D[:, self.between].mean(axis=1)
        # All histograms identical gives 0/0: no discrimination at all, the ratio of a random descriptor.
        return np.where(between > 0, D[:, self.within].mean(axis=1) / np.where(between > 0, between, 1), 1.0)
