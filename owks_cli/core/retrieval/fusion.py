"""Fused dissimilarity: a weighted sum of descriptors' distance matrices, each divided by a robust scale.

``D_w = sum_j w_j D_j / s_j`` with ``s_j`` the median of ``D_j`` over distinct training pairs, so a weight
means the same whatever a descriptor's units (docs/method.md §13). The weights are tuned by MPSO on a
retrieval objective over training shapes only (:class:`FusionFitness`); :func:`cross_validated_fusion` decides
on held-out folds of the training split which components enter, how far the swarm's weights are pulled towards
equal weights and how much of a learnt metric is blended in (docs/method.md §16).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from owks_cli.core.retrieval.folds import OBJECTIVES, SCORES, fold_means, objective_per_query, pooled_mean, query_scores
from owks_cli.core.retrieval.metrics import Queries
from owks_cli.errors import ParameterError, check_array

__all__ = ["OBJECTIVES", "SCORES", "FusionFitness", "FusionChoice", "cross_validated_fusion", "fused_distance",
           "robust_scales"]

#: How far the swarm's weights are pulled towards equal weights over the kept components (0: the swarm's, 1: equal).
SHRINKAGES = (0.0, 0.25, 0.5, 0.75, 1.0)
#: The share of the learnt metric in the blend (0: none, 1: the learnt metric alone).
BLENDS = (0.0, 0.25, 0.5, 0.75, 1.0)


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


#: Fits fusion weights on some training shapes: (Ds (m, t', t'), labels (t',), scales (m,)) -> (weights (m,) >= 0,
#: anything the caller keeps of the fit, e.g. the swarm's traces).
WeightFit = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, object]]
#: The learnt metric's distances among the t training shapes, fitted on the rows of a (t,) bool mask.
LearntDistances = Callable[[np.ndarray], np.ndarray]


@dataclass
class FusionChoice:
    """What :func:`cross_validated_fusion` chose, and the held-out scores that chose it.

    weights : (m,) or (m + 1,) float array, per component relative to ``scales`` (the learnt metric last)
    scales : the same length, > 0
    chosen : ``"fusion"``, ``"<name> alone"`` or ``"the learnt metric alone"`` (a blend share of 1)
    kept, left_out : component names (the learnt metric not among them)
    shrinkage, blend : the chosen pull towards equal weights and share of the learnt metric
    estimates : held-out estimate of the objective: ``shrinkage`` -> {value: estimate}, ``blend`` -> {...},
        ``alone`` -> {name: training score} (a component alone fits nothing)
    estimate : the chosen setting's held-out estimate of the objective (a component alone: its training score)
    fold_scores : the chosen setting's objective, fold by fold
    held_out_ft : (t,) the chosen setting's held-out FT per training query (NaN: no class mate)
    elimination : the backward elimination's steps, (component left out, score without it)
    fit : what the weight fit on every training shape returned beside the weights
    """

    weights: np.ndarray
    scales: np.ndarray
    chosen: str
    kept: list[str]
    left_out: list[str]
    shrinkage: float
    blend: float
    estimates: dict = field(default_factory=dict)
    estimate: float = float("nan")
    fold_scores: list[float] = field(default_factory=list)
    held_out_ft: np.ndarray | None = None
    elimination: list[tuple[str, float]] = field(default_factory=list)
    fit: object = None


def _normalised(w: np.ndarray) -> np.ndarray:
    w = np.maximum(np.asarray(w, float), 0.0)
    return w / w.sum() if w.sum() > 0 else np.full(w.size, 1.0 / w.size)


def _eliminate(Ds: np.ndarray, names: list[str], queries: Queries, objective: str) -> tuple[list[int], list]:
    """Backward elimination with equal weights on the training queries: drop the component whose absence scores
    best while that beats the score with it. No component is fitted, so the training queries' scores are fair
    estimates of these choices. A component whose absence only ties stays: on a training split that every subset
    scores perfectly, removing down to the smallest perfect subset would follow the split's accidents (measured on
    TOSCA: the two components left reached test FT 0.986, every component 1.000)."""
    def score(subset: list[int]) -> float:
        return pooled_mean(objective_per_query(Ds[subset].mean(axis=0), queries, objective))

    kept, steps = list(range(len(names))), []
    current = score(kept)
    while len(kept) > 1:
        trial = {j: score([i for i in kept if i != j]) for j in kept}
        j = max(kept, key=lambda i: trial[i])  # the first among equals: the configured order
        if trial[j] <= current:
            break
        kept.remove(j)
        current = trial[j]
        steps.append((names[j], current))
    return kept, steps


def cross_validated_fusion(Ds: np.ndarray, names: list[str], labels, scales: np.ndarray, folds: np.ndarray,
                           fit_weights: WeightFit, objective: str = "ft+dcg",
                           learnt: LearntDistances | None = None) -> FusionChoice:
    """Choose the fusion on held-out folds of the training shapes.

    1. Components: backward elimination with equal weights (:func:`_eliminate`) on the scaled ``Ds``.
    2. Shrinkage: in each fold, ``fit_weights`` on the other folds' shapes gives weights ``w`` (normalised to sum
       1); ``(1 - lam) w + lam u`` (``u`` equal over the kept components) ranks the fold's queries among every
       training shape, for each ``lam`` of :data:`SHRINKAGES`; the best pooled estimate wins, the larger ``lam``
       among equals.
    3. Blend: with ``learnt``, the fused distance at the chosen ``lam`` and the learnt metric fitted without the
       fold (each divided by its median over training pairs) are mixed at each share of :data:`BLENDS`; the best
       wins, the smaller share among equals.
    4. A component alone whose training score is at least the chosen setting's held-out estimate replaces the
       fusion: the fusion must earn its place (measured on the demo collection, 3 training shapes a class: the
       fusion of the five components step 1 kept tied with shapedna alone on the folds and reached test FT 0.917,
       shapedna alone 1.000).
    5. The chosen setting is refitted on every training shape.

    Parameters
    ----------
    Ds : (m, t, t) float array, the components' distances among the training shapes
    names : m component names
    labels : (t,) the training shapes' classes
    scales : (m,) float array, > 0 (:func:`robust_scales` over the training shapes)
    folds : (t,) int array (:func:`owks_cli.core.retrieval.folds.stratified_folds`)
    fit_weights : :data:`WeightFit`, e.g. the MPSO of :class:`FusionFitness`
    objective : one of :data:`OBJECTIVES`
    learnt : :data:`LearntDistances`, or None for no learnt metric
    """
    Ds = check_array("Ds", Ds, ndim=3)
    labels, folds = np.asarray(labels), np.asarray(folds, dtype=int)
    scales = np.asarray(scales, float)
    m, t = Ds.shape[0], Ds.shape[1]
    if len(names) != m or scales.shape != (m,) or labels.shape != (t,) or folds.shape != (t,):
        raise ParameterError(f"Ds, names, scales, labels, folds: expected {m} components and {t} shapes, got "
                             f"{len(names)} names, scales {scales.shape}, labels {labels.shape}, folds {folds.shape}")
    queries = Queries(labels)
    scaled = Ds / scales[:, None, None]
    kept, steps = _eliminate(scaled, names, queries, objective)
    u = np.full(len(kept), 1.0 / len(kept))
    fold_ids = [f for f in range(int(folds.max()) + 1) if (folds == f).any()]
    fold_w = {}
    for f in fold_ids:
        fit = folds != f
        fold_w[f] = _normalised(fit_weights(Ds[kept][:, fit][:, :, fit], labels[fit], scales[kept])[0]
                                if len(kept) > 1 else u)

    def held_out(mix: Callable[[int], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        values, ft = np.full(t, np.nan), np.full(t, np.nan)
        for f in fold_ids:
            D, out = mix(f), folds == f
            value, score = query_scores(D, queries, objective)
            values[out], ft[out] = value[out], score[out]
        return values, ft

    def fused(f: int, lam: float) -> np.ndarray:
        return np.tensordot((1 - lam) * fold_w[f] + lam * u, scaled[kept], axes=1)

    by_lam = {lam: held_out(lambda f, lam=lam: fused(f, lam)) for lam in SHRINKAGES}
    lam_est = {lam: pooled_mean(v) for lam, (v, _) in by_lam.items()}
    lam = max(SHRINKAGES[::-1], key=lambda x: lam_est[x])
    chosen_values, chosen_ft = by_lam[lam]
    beta, beta_est = 0.0, {}
    if learnt is not None:
        iu = np.triu_indices(t, 1)
        learnt_folds = {}
        for f in fold_ids:
            L = learnt(folds != f)
            learnt_folds[f] = L / np.median(L[iu])
        by_beta = {b: held_out(lambda f, b=b: (1 - b) * fused(f, lam) + b * learnt_folds[f]) for b in BLENDS}
        beta_est = {b: pooled_mean(v) for b, (v, _) in by_beta.items()}
        beta = max(BLENDS, key=lambda b: beta_est[b])
        chosen_values, chosen_ft = by_beta[beta]
    estimate = pooled_mean(chosen_values)
    per_alone = [query_scores(scaled[j], queries, objective) for j in range(m)]
    alone = {names[j]: pooled_mean(per_alone[j][0]) for j in range(m)}
    best_alone = max(names, key=lambda n: alone[n])
    estimates = {"shrinkage": lam_est, "blend": beta_est, "alone": alone}
    left_out = [names[j] for j in range(m) if j not in kept]
    n_out = m + (learnt is not None)
    out_scales = np.r_[scales, 1.0] if learnt is not None else scales.copy()
    if alone[best_alone] >= estimate:
        j = names.index(best_alone)
        weights = np.zeros(n_out)
        weights[j] = 1.0
        return FusionChoice(weights, out_scales, f"{best_alone} alone", [best_alone],
                            [n for n in names if n != best_alone], lam, beta, estimates, alone[best_alone],
                            fold_means(per_alone[j][0], folds), per_alone[j][1], steps)
    w_full, fit = fit_weights(Ds[kept], labels, scales[kept]) if len(kept) > 1 and beta < 1 else (u, None)
    weights = np.zeros(n_out)
    weights[kept] = (1 - beta) * ((1 - lam) * _normalised(w_full) + lam * u)
    if learnt is not None:
        L = learnt(np.ones(t, bool))
        out_scales[-1] = float(np.median(L[np.triu_indices(t, 1)]))
        weights[-1] = beta
    chosen = "the learnt metric alone" if beta == 1 else "fusion"
    return FusionChoice(weights, out_scales, chosen, [names[j] for j in kept], left_out, lam, beta, estimates,
                        estimate, fold_means(chosen_values, folds), chosen_ft, steps, fit)
