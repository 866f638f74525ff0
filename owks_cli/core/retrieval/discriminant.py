"""A learnt metric on the concatenated descriptors: shrunk linear discriminant analysis (docs/method.md §16).

The ``lda`` entry. Every input descriptor (a histogram, a spectrum, a bag of words) is one block of columns; each
column is centred and scaled by the training shapes' mean and standard deviation (clipped at :data:`CLIP` of them),
and each block divided by the square root of its width, so every descriptor enters with the same total variance
whatever its length. On the
training shapes, a principal subspace of ``rank`` dimensions (at most the training shapes less one), then the
discriminant directions of that subspace: the generalized eigenvectors of the between-class scatter against the
within-class scatter shrunk towards its mean variance, ``(1 - s) S_w + s tr(S_w) / r I``, at most C - 1 of them.
Shapes are compared by the Euclidean distance of their projections. ``rank`` and ``s`` are chosen on held-out folds
of the training split (:func:`choose_discriminant`): with ten shapes a class the training shapes separate
perfectly at any setting, so their own scores cannot choose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.spatial.distance import cdist

from owks_cli.core.retrieval.folds import Choice, query_scores, settle
from owks_cli.core.retrieval.metrics import Queries
from owks_cli.errors import ParameterError, check_array

#: The settings the folds choose from: principal dimensions kept, and the within-class scatter's shrinkage.
RANKS, SHRINKAGES = (16, 32, 64, 128, 256), (0.01, 0.1, 0.3, 0.6)


#: Standardised values are clipped to this many training standard deviations. A scan's outliers put a value where
#: no training shape has one: on SHREC'11 with shot noise one bag-of-words column of a query stood 216 deviations
#: out (a clean shape's largest, 5.1), and unclipped the learnt metric ranked such queries at random.
CLIP = 6.0


@dataclass(frozen=True)
class Standardizer:
    """Per column ``clip((x - mean) / scale, -bound, bound)``: each block's columns standardised on the training
    shapes, divided by the square root of the block's width, and clipped at :data:`CLIP` standard deviations.

    mean, scale, bound : (d,) float arrays, scale > 0, bound > 0
    """

    mean: np.ndarray
    scale: np.ndarray
    bound: np.ndarray

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """(N, d) rows in, (N, d) standardised rows out."""
        X = check_array("X", X, ndim=2)
        if X.shape[1] != self.mean.size:
            raise ParameterError(f"X: expected {self.mean.size} columns, got {X.shape[1]}")
        return np.clip((np.asarray(X, float) - self.mean) / self.scale, -self.bound, self.bound)


def standardizer(blocks: list[np.ndarray], train: np.ndarray) -> Standardizer:
    """The :class:`Standardizer` of the concatenated ``blocks`` (each (N, d_j)) fitted on the rows ``train``.

    A column constant over the training shapes keeps scale 1: it carries nothing the training shapes could weigh.
    """
    if not blocks:
        raise ParameterError("blocks: expected at least one descriptor block, got none")
    train = np.asarray(train, dtype=int)
    means, scales, bounds = [], [], []
    for j, B in enumerate(blocks):
        B = check_array(f"blocks[{j}]", B, ndim=2)
        sd = B[train].std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        means.append(B[train].mean(axis=0))
        scales.append(sd * np.sqrt(B.shape[1]))
        bounds.append(np.full(B.shape[1], CLIP / np.sqrt(B.shape[1])))
    return Standardizer(np.concatenate(means), np.concatenate(scales), np.concatenate(bounds))


@dataclass(frozen=True)
class Discriminant:
    """``(z - center) @ P``: a fitted projection of standardised rows.

    center : (d,) float array
    P : (d, q) float array, q <= C - 1
    """

    center: np.ndarray
    P: np.ndarray

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        """(N, d) standardised rows in, (N, q) projections out."""
        return (np.asarray(Z, float) - self.center) @ self.P


class _Subspace:
    """The centred training rows' principal directions, computed once for every rank and shrinkage tried."""

    def __init__(self, Z: np.ndarray):
        self.center = Z.mean(axis=0)
        _, s, Vt = np.linalg.svd(Z - self.center, full_matrices=False)
        keep = s > s[0] * 1e-10 if s.size and s[0] > 0 else np.zeros(s.size, bool)
        self.basis = Vt[keep].T  # (d, r_max)
        self.Y = (Z - self.center) @ self.basis  # (t, r_max)

    def fit(self, labels: np.ndarray, rank: int, shrinkage: float) -> Discriminant:
        r = min(rank, self.basis.shape[1])
        if r < 1:
            raise ParameterError("Z: the training rows are all equal: no direction to learn")
        Y = self.Y[:, :r]
        classes, codes = np.unique(labels, return_inverse=True)
        means = np.stack([Y[codes == c].mean(axis=0) for c in range(classes.size)])
        within = Y - means[codes]
        Sw = within.T @ within / len(Y)
        weights = np.bincount(codes) / len(Y)
        Sb = (means * weights[:, None]).T @ means  # the rows are centred: the grand mean is 0
        Sw = (1.0 - shrinkage) * Sw + shrinkage * np.trace(Sw) / r * np.eye(r)
        q = min(classes.size - 1, r)
        if q < 1:
            raise ParameterError("labels: expected at least 2 classes to discriminate, got 1")
        _, E = sla.eigh(Sb, Sw, subset_by_index=(r - q, r - 1))
        return Discriminant(self.center, self.basis[:, :r] @ E[:, ::-1])


def fit_discriminant(Z: np.ndarray, labels, rank: int, shrinkage: float) -> Discriminant:
    """The discriminant projection of standardised training rows ``Z`` (t, d) with classes ``labels`` (t,).

    Parameters
    ----------
    rank : int >= 1, principal dimensions kept (at most the rank of the centred rows)
    shrinkage : float in [0, 1], towards the mean within-class variance; 0 needs more shapes than dimensions
    """
    Z = check_array("Z", Z, ndim=2)
    labels = np.asarray(labels)
    if labels.shape != (Z.shape[0],):
        raise ParameterError(f"labels: expected {Z.shape[0]} labels, got shape {labels.shape}")
    if not 0.0 <= shrinkage <= 1.0:
        raise ParameterError(f"shrinkage: expected a value in [0, 1], got {shrinkage}")
    return _Subspace(np.asarray(Z, float)).fit(labels, int(rank), float(shrinkage))


def discriminant_distances(P: np.ndarray) -> np.ndarray:
    """Euclidean distances between projected rows ``P`` (N, q): (N, N), exactly symmetric, zero diagonal."""
    D = cdist(P, P)
    D = np.maximum(D, D.T)
    np.fill_diagonal(D, 0.0)
    return D


def choose_discriminant(Z: np.ndarray, labels, folds: np.ndarray, objective: str = "ft+dcg",
                        ranks=RANKS, shrinkages=SHRINKAGES, extra: tuple | None = None) -> Choice:
    """Choose ``rank`` and ``shrinkage``, the :class:`~owks_cli.core.retrieval.folds.Choice` of setting
    ``(rank, shrinkage)``, on held-out folds of the training rows ``Z`` (t, d).

    For each fold, the projection is fitted on the other folds at every setting and every training row projected;
    each query of the fold ranks every other training shape. A setting's estimate is the objective's mean over all
    held-out queries; the highest wins, the smallest rank and shrinkage first among equals. ``extra``: more rows
    to fit on, ``(Z_extra (a, d), labels (a,), folds (a,))`` (perturbed copies of training shapes, each in its
    source's fold, so that no copy of a held-out query is fitted on); they are never queries.
    """
    Z = np.asarray(check_array("Z", Z, ndim=2), float)
    labels, folds = np.asarray(labels), np.asarray(folds, dtype=int)
    Ze, le, fe = extra if extra is not None else (np.zeros((0, Z.shape[1])), labels[:0], folds[:0])
    queries = Queries(labels)
    t = len(labels)
    settings = [(r, float(s)) for r in sorted(set(min(int(r), t - 1) for r in ranks)) for s in sorted(shrinkages)]
    values = {st: np.full(t, np.nan) for st in settings}
    fts = {st: np.full(t, np.nan) for st in settings}
    for f in range(int(folds.max()) + 1):
        out, fit = folds == f, folds != f
        if np.unique(labels[fit]).size < 2 or not out.any():
            continue
        space = _Subspace(np.vstack([Z[fit], Ze[fe != f]]))
        fit_labels = np.concatenate([labels[fit], le[fe != f]])
        for st in settings:
            D = discriminant_distances(space.fit(fit_labels, *st)(Z))
            value, ft = query_scores(D, queries, objective)
            values[st][out], fts[st][out] = value[out], ft[out]
    return settle(values, fts, folds)
