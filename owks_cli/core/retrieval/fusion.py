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

from owks_cli.core.retrieval.folds import (
    OBJECTIVES,
    SCORES,
    fold_means_with_copies,
    pooled_mean,
    query_scores,
    with_copies,
)
from owks_cli.core.retrieval.metrics import ExternalQueries, Queries
from owks_cli.errors import ParameterError, check_array

__all__ = ["OBJECTIVES", "SCORES", "Copies", "FusionFitness", "FusionChoice", "cross_validated_fusion",
           "fused_distance", "robust_scales"]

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


@dataclass
class Copies:
    """Perturbed copies of training shapes as extra queries (``robustness.augment``): ``D`` (m, a, t), each
    component's distances from each copy to each training shape, and ``source`` (a,), the position of each copy's
    source in the training split (its class and its fold). A copy ranks every training shape, its source among them
    (relevant, as the clean self of a scan in a collection is)."""

    D: np.ndarray
    source: np.ndarray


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
    copies : :class:`Copies` of these training shapes, or None; with copies the score is
        :func:`~owks_cli.core.retrieval.folds.with_copies` of the training queries' and the copies' objective
    """

    def __init__(self, Ds: np.ndarray, labels, scales: np.ndarray, objective: str = "ft+dcg", map_=map,
                 copies: Copies | None = None):
        if objective not in OBJECTIVES:
            raise ParameterError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
        # C-contiguous, so that each particle's tensordot reads the matrices in place: the training block of the
        # whole collection's matrices (a fancy-indexed copy) is not, and tensordot copied its 6.5 MB per particle.
        Ds = np.ascontiguousarray(check_array("Ds", Ds, ndim=3))
        if len(np.asarray(labels)) != Ds.shape[1]:
            raise ParameterError(f"labels: expected {Ds.shape[1]} entries, got {len(labels)}")
        self.Ds, self.labels, self.scales, self.objective = Ds, np.asarray(labels), np.asarray(scales, float), objective
        self.queries = Queries(self.labels)  # the labels' part of the metrics, once for every particle
        self.copies, self.outside = _checked_copies(copies, Ds.shape[0], self.labels)
        self.map = map_

    def score(self, weights: np.ndarray) -> float:
        """The objective's retrieval score (higher is better) at one weight vector (m,)."""
        keys = SCORES[self.objective]
        m = self.queries.mean(fused_distance(self.Ds, self.scales, weights), keys)
        clean = float(np.mean([m[k] for k in keys]))
        if self.copies is None:
            return clean
        per = self.outside.per_query(fused_distance(self.copies.D, self.scales, weights), keys)
        return 0.5 * (clean + float(np.mean([np.nanmean(per[k]) for k in keys])))

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.array(list(self.map(lambda w: 1.0 - self.score(w) if np.any(w > 0) else 1.0, np.asarray(X, float))))


def _checked_copies(copies: Copies | None, m: int, labels: np.ndarray) -> tuple[Copies | None,
                                                                                 ExternalQueries | None]:
    """``copies`` checked against m components and the t training ``labels``, and their queries (None, None without
    copies or with none)."""
    if copies is None or len(copies.source) == 0:
        return None, None
    D, source = check_array("copies.D", copies.D, ndim=3), np.asarray(copies.source, dtype=int)
    if D.shape != (m, source.size, labels.size) or source.min() < 0 or source.max() >= labels.size:
        raise ParameterError(f"copies: expected distances ({m}, {source.size}, {labels.size}) and sources in 0.."
                             f"{labels.size - 1}, got {D.shape} and {source.min()}..{source.max()}")
    return Copies(np.ascontiguousarray(D), source), ExternalQueries(labels[source], labels)


#: Fits fusion weights on some training shapes: (Ds (m, t', t'), labels (t',), scales (m,), copies of those shapes
#: (:class:`Copies`, sources among the t') or None) -> (weights (m,) >= 0, anything the caller keeps of the fit, e.g.
#: the swarm's traces).
WeightFit = Callable[[np.ndarray, np.ndarray, np.ndarray, "Copies | None"], tuple[np.ndarray, object]]
#: The learnt metric fitted on the rows of a (t,) bool mask (and the copies of those): its distances from the t
#: training shapes, then from the a copies, to the training shapes, (t + a, t).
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
        ``alone`` -> {name: training score} (a component alone fits nothing); ``shrinkage margin`` and ``blend
        margin`` -> {value: pooled held-out margin}, the tie-break
    estimate : the chosen setting's held-out estimate of the objective (a component alone: its training score)
    fold_scores : the chosen setting's objective, fold by fold
    held_out_ft : (t,) the chosen setting's held-out FT per training query (NaN: no class mate)
    copies_ft : the chosen setting's held-out FT over the perturbed copies (NaN: no copies)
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
    copies_ft: float = float("nan")
    elimination: list[tuple[str, float]] = field(default_factory=list)
    fit: object = None


def _normalised(w: np.ndarray) -> np.ndarray:
    w = np.maximum(np.asarray(w, float), 0.0)
    return w / w.sum() if w.sum() > 0 else np.full(w.size, 1.0 / w.size)


def _eliminate(score: Callable[[list[int]], float], names: list[str]) -> tuple[list[int], list]:
    """Backward elimination with equal weights on the training queries (``score``: a subset of the components ->
    its estimate): drop the component whose absence scores best while that beats the score with it. No component
    is fitted, so the training queries' scores are fair estimates of these choices. A component whose absence only
    ties stays: on a training split that every subset scores perfectly, removing down to the smallest perfect subset
    would follow the split's accidents (measured on TOSCA: the two components left reached test FT 0.986, every
    component 1.000)."""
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
                           learnt: LearntDistances | None = None, copies: Copies | None = None) -> FusionChoice:
    """Choose the fusion on held-out folds of the training shapes.

    1. Components: backward elimination with equal weights (:func:`_eliminate`) on the scaled ``Ds``.
    2. Shrinkage: in each fold, ``fit_weights`` on the other folds' shapes gives weights ``w`` (normalised to sum
       1); ``(1 - lam) w + lam u`` (``u`` equal over the kept components) ranks the fold's queries among every
       training shape, for each ``lam`` of :data:`SHRINKAGES`; the best pooled estimate wins; among equals the
       larger pooled margin (:func:`~owks_cli.core.retrieval.metrics.ft_margins`), then the larger ``lam``.
    3. Blend: with ``learnt``, the fused distance at the chosen ``lam`` and the learnt metric fitted without the
       fold (each divided by its median over training pairs) are mixed at each share of :data:`BLENDS`; the best
       wins; among equals the larger pooled margin, then the smaller share. Where every setting ranks every class
       mate first (a small or easy training split), the estimates all saturate at 1 and only the margin still says
       which setting separates the classes more widely (measured on SHREC'11: the shares 0.25, 0.5 and 0.75 all
       scored 1; the smallest reached test FT 0.988, the widest margin's, 0.75, 0.994).
    4. A component alone whose training score is at least the chosen setting's held-out estimate replaces the
       fusion: the fusion must earn its place (measured on the demo collection, 3 training shapes a class: the
       fusion of the five components step 1 kept tied with shapedna alone on the folds and reached test FT 0.917,
       shapedna alone 1.000).
    5. The chosen setting is refitted on every training shape.

    With ``copies``, every estimate above is :func:`~owks_cli.core.retrieval.folds.with_copies` of the training
    queries' and the copies' scores: a copy is held out with its source's fold (fitted on neither, weights nor
    learnt metric) and ranks every training shape; the weight fits get the copies of the shapes they fit on.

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
    copies : :class:`Copies` of training shapes (``robustness.augment``), or None
    """
    Ds = check_array("Ds", Ds, ndim=3)
    labels, folds = np.asarray(labels), np.asarray(folds, dtype=int)
    scales = np.asarray(scales, float)
    m, t = Ds.shape[0], Ds.shape[1]
    if len(names) != m or scales.shape != (m,) or labels.shape != (t,) or folds.shape != (t,):
        raise ParameterError(f"Ds, names, scales, labels, folds: expected {m} components and {t} shapes, got "
                             f"{len(names)} names, scales {scales.shape}, labels {labels.shape}, folds {folds.shape}")
    copies, outside = _checked_copies(copies, m, labels)
    source = copies.source if copies is not None else np.zeros(0, int)
    copy_folds = folds[source]
    queries = Queries(labels)
    scaled = Ds / scales[:, None, None]
    scaled_copies = copies.D / scales[:, None, None] if copies is not None else None

    def scores(D: np.ndarray, Dc: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-query objective and FT of the training queries (t,) and of the copies (a,) (empty without)."""
        value, ft = query_scores(D, queries, objective)
        cvalue, cft = query_scores(Dc, outside, objective) if copies is not None else (np.zeros(0), np.zeros(0))
        return value, ft, cvalue, cft

    def margins(D: np.ndarray, Dc: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per-query margin (:func:`~owks_cli.core.retrieval.metrics.ft_margins`) of the training queries (t,) and of
        the copies (a,) (empty without): only the pull and the share need them, to tell equal estimates apart."""
        return queries.margins(D), outside.margins(Dc) if copies is not None else np.zeros(0)

    def estimate_of(per: tuple) -> float:
        return with_copies(per[0], per[2] if copies is not None else None)

    def margin_of(per: tuple) -> float:
        """The pooled held-out margin (NaN where no query has one), which tells equal estimates apart."""
        return with_copies(per[4], per[5] if copies is not None else None)

    def ranked(estimates: dict, margins: dict) -> Callable[[float], tuple[float, float]]:
        return lambda x: (estimates[x], np.nan_to_num(margins[x], nan=-np.inf))

    kept, steps = _eliminate(lambda subset: estimate_of(scores(
        scaled[subset].mean(axis=0), scaled_copies[subset].mean(axis=0) if copies is not None else None)), names)
    u = np.full(len(kept), 1.0 / len(kept))
    fold_ids = [f for f in range(int(folds.max()) + 1) if (folds == f).any()]

    def copies_of(mask: np.ndarray, components: list[int]) -> Copies | None:
        """The copies of the masked training shapes, their distances to those shapes, sources renumbered."""
        if copies is None:
            return None
        keep = mask[source]
        return Copies(copies.D[components][:, keep][:, :, mask], (np.cumsum(mask) - 1)[source[keep]])

    fold_w = {}
    for f in fold_ids:
        fit = folds != f
        fold_w[f] = _normalised(fit_weights(Ds[kept][:, fit][:, :, fit], labels[fit], scales[kept],
                                            copies_of(fit, kept))[0] if len(kept) > 1 else u)

    def held_out(mix: Callable[[int], tuple[np.ndarray, np.ndarray | None]]) -> tuple[np.ndarray, ...]:
        """Each fold's queries and copies scored on ``mix(fold)`` (distances (t, t), copies' (a, t) or None): the
        objective, FT, the copies' objective and FT, the margins and the copies' margins, per query."""
        out = [np.full(n, np.nan) for n in (t, t, source.size, source.size, t, source.size)]
        for f in fold_ids:
            D, Dc = mix(f)
            per = scores(D, Dc) + margins(D, Dc)
            for k, rows in enumerate((folds == f,) * 2 + (copy_folds == f,) * 2 + (folds == f, copy_folds == f)):
                out[k][rows] = per[k][rows]
        return tuple(out)

    def fused(f: int, lam: float) -> tuple[np.ndarray, np.ndarray | None]:
        w = (1 - lam) * fold_w[f] + lam * u
        return (np.tensordot(w, scaled[kept], axes=1),
                np.tensordot(w, scaled_copies[kept], axes=1) if copies is not None else None)

    by_lam = {lam: held_out(lambda f, lam=lam: fused(f, lam)) for lam in SHRINKAGES}
    lam_est = {lam: estimate_of(per) for lam, per in by_lam.items()}
    lam_margin = {lam: margin_of(per) for lam, per in by_lam.items()}
    lam = max(SHRINKAGES[::-1], key=ranked(lam_est, lam_margin))
    chosen = by_lam[lam]
    beta, beta_est, beta_margin = 0.0, {}, {}
    if learnt is not None:
        iu = np.triu_indices(t, 1)
        learnt_folds = {}
        for f in fold_ids:
            L = learnt(folds != f)
            learnt_folds[f] = L / np.median(L[:t][iu])

        def blended(f: int, b: float) -> tuple[np.ndarray, np.ndarray | None]:
            D, Dc = fused(f, lam)
            L = learnt_folds[f]
            return (1 - b) * D + b * L[:t], (1 - b) * Dc + b * L[t:] if copies is not None else None

        by_beta = {b: held_out(lambda f, b=b: blended(f, b)) for b in BLENDS}
        beta_est = {b: estimate_of(per) for b, per in by_beta.items()}
        beta_margin = {b: margin_of(per) for b, per in by_beta.items()}
        beta = max(BLENDS, key=ranked(beta_est, beta_margin))
        chosen = by_beta[beta]
    estimate = estimate_of(chosen)
    per_alone = [scores(scaled[j], scaled_copies[j] if copies is not None else None) for j in range(m)]
    alone = {names[j]: estimate_of(per_alone[j]) for j in range(m)}
    best_alone = max(names, key=lambda n: alone[n])
    estimates = {"shrinkage": lam_est, "blend": beta_est, "alone": alone, "shrinkage margin": lam_margin,
                 "blend margin": beta_margin}
    left_out = [names[j] for j in range(m) if j not in kept]
    n_out = m + (learnt is not None)
    out_scales = np.r_[scales, 1.0] if learnt is not None else scales.copy()

    def folded(per: tuple) -> list[float]:
        return fold_means_with_copies(per[0], folds, per[2] if copies is not None else None, copy_folds)

    if alone[best_alone] >= estimate:
        j = names.index(best_alone)
        weights = np.zeros(n_out)
        weights[j] = 1.0
        return FusionChoice(weights, out_scales, f"{best_alone} alone", [best_alone],
                            [n for n in names if n != best_alone], lam, beta, estimates, alone[best_alone],
                            folded(per_alone[j]), per_alone[j][1], pooled_mean(per_alone[j][3]), steps)
    w_full, fit = (fit_weights(Ds[kept], labels, scales[kept], copies_of(np.ones(t, bool), kept))
                   if len(kept) > 1 and beta < 1 else (u, None))
    weights = np.zeros(n_out)
    weights[kept] = (1 - beta) * ((1 - lam) * _normalised(w_full) + lam * u)
    if learnt is not None:
        L = learnt(np.ones(t, bool))[:t]
        out_scales[-1] = float(np.median(L[np.triu_indices(t, 1)]))
        weights[-1] = beta
    label = "the learnt metric alone" if beta == 1 else "fusion"
    return FusionChoice(weights, out_scales, label, [names[j] for j in kept], left_out, lam, beta, estimates,
                        estimate, folded(chosen), chosen[1], pooled_mean(chosen[3]), steps, fit)
