"""Fused dissimilarity: a weighted sum of descriptors' distance matrices, each divided by a robust scale.

``D_w = sum_j w_j D_j / s_j`` with ``s_j`` the median of ``D_j`` over distinct training pairs, so a weight
means the same whatever a descriptor's units (docs/method.md §13). The weights are tuned by MPSO on a
retrieval objective over training shapes only (:class:`FusionFitness`).
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.retrieval.metrics import Queries
from owks_cli.errors import ParameterError, check_array

#: Objectives of :class:`FusionFitness`, each one minus a mean over training queries.
OBJECTIVES = ("ft", "dcg", "ft+dcg")
#: The scores (:data:`owks_cli.core.retrieval.metrics.METRIC_NAMES`) each objective averages.
SCORES = {"ft": ("FT",), "dcg": ("DCG",), "ft+dcg": ("FT", "DCG")}


def robust_scales(Ds: np.ndarray, train: np.ndarray) -> np.ndarray:
    """Median of each ``Ds[j]`` over distinct pairs of training shapes: (m,) float array, > 0.

    Parameters
    ----------
    Ds : (m, N, N) float array, the descriptors' distance matrices
    train : (t,) int array, t >= 2, indices of the training shapes
    """
    Ds = check_array("Ds", Ds, ndim=3)
    train = np.asarray(train, dtype=int)
    if train.size < 2:
        raise ParameterError(f"train: expected at least 2 training shapes, got {train.size}")
    iu = np.triu_indices(train.size, 1)
    s = np.array([np.median(D[np.ix_(train, train)][iu]) for D in Ds])
    if not np.all(s > 0):
        raise ParameterError(f"Ds: descriptor {int(np.argmax(~(s > 0)))} has a median training distance of 0")
    return s


def fused_distance(Ds: np.ndarray, scales: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum_j weights_j Ds[j] / scales_j``: (N, N) float array.

    Parameters
    ----------
    Ds : (m, N, N) float array
    scales : (m,) float array, > 0 (see :func:`robust_scales`)
    weights : (m,) float array, >= 0, not all 0
    """
    w = check_array("weights", weights, shape=(len(Ds),)).astype(float)
    if np.any(w < 0) or not np.any(w > 0):
        raise ParameterError(f"weights: expected non-negative weights, not all 0, got {w.tolist()}")
    return np.tensordot(w / np.asarray(scales, float), Ds, axes=1)


class FusionFitness:
    """One minus a retrieval score of the fused distance, over training queries among training shapes.

    Callable on a swarm: ``(S, m)`` weights in, ``(S,)`` fitness in [0, 1] out (lower is better). All-zero
    weights (a particle on the lower bound everywhere) rank nothing and score the worst value, 1.

    Parameters
    ----------
    Ds : (m, t, t) float array, the descriptors' distances among the training shapes only
    labels : (t,) array, the training shapes' classes
    scales : (m,) float array, > 0
    objective : one of :data:`OBJECTIVES`: FT, DCG or their mean
    map_ : evaluates the particles (a thread pool's ``map`` spreads them over its threads: the sorts and products
        release the GIL; the results do not depend on it)
    """

    def __init__(self, Ds: np.ndarray, labels, scales: np.ndarray, objective: str = "ft+dcg", map_=map):
        if objective not in OBJECTIVES:
            raise ParameterError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
        # C-contiguous, so that each particle's tensordot reads the matrices in place: the training block of the
        # whole collection's matrices (a fancy-indexed copy) is not, and tensordot copied its 6.5 MB per particle.
        Ds = np.ascontiguousarray(check_array("Ds", Ds, ndim=3))
        if len(np.asarray(labels)) != Ds.shape[1]:
            raise ParameterError(f"labels: expected {Ds.shape[1]} entries, got {len(labels)}")
        self.Ds, self.labels, self.scales, self.objective = Ds, np.asarray(labels), np.asarray(scales, float), objective
        self.queries = Queries(self.labels)  # the labels' part of the metrics, once for every particle
        self.map = map_

    def score(self, weights: np.ndarray) -> float:
        """The objective's retrieval score (higher is better) at one weight vector (m,)."""
        keys = SCORES[self.objective]
        m = self.queries.mean(fused_distance(self.Ds, self.scales, weights), keys)
        return float(np.mean([m[k] for k in keys]))

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.array(list(self.map(lambda w: 1.0 - self.score(w) if np.any(w > 0) else 1.0, np.asarray(X, float))))
