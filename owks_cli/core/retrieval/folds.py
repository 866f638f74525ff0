"""Stratified folds of the training shapes and the held-out scores that choose a setting (docs/method.md §16).

A choice made on the training split (a ShapeDNA length, a shrinkage, a blend) is scored on queries that the
setting's fit did not see: the training shapes are dealt into ``k`` folds, class by class; a setting fitted
without fold ``f`` ranks, for each query of fold ``f``, every other training shape, and the scores of those
queries are its held-out scores. Settings fitted on nothing (a distance, a length) score the same with or without
folds; their fold means are still reported, to show how much a choice moves from fold to fold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from owks_cli.core.retrieval.distances import cross_distances, pairwise_distances
from owks_cli.core.retrieval.metrics import ExternalQueries, Queries
from owks_cli.errors import ParameterError, check_int

#: The objectives a choice maximises, each a mean over queries: FT, DCG or their mean.
OBJECTIVES = ("ft", "dcg", "ft+dcg")
#: The scores (:data:`owks_cli.core.retrieval.metrics.METRIC_NAMES`) each objective averages.
SCORES = {"ft": ("FT",), "dcg": ("DCG",), "ft+dcg": ("FT", "DCG")}


def stratified_folds(labels, k: int, seed: int = 0) -> np.ndarray:
    """Fold of each shape: (t,) int array with values in ``0 .. k - 1``.

    Each class's shapes are shuffled (seeded) and dealt to the folds in turn from a random first fold, so every
    fold holds ``floor`` or ``ceil`` of ``size / k`` of each class, and a class of at most ``k`` shapes has each in
    a fold of its own (leave-one-out within that class).

    Parameters
    ----------
    labels : (t,) array, the shapes' classes
    k : int >= 2, number of folds
    seed : int, seeds the shuffles
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or labels.size < 2:
        raise ParameterError(f"labels: expected an (t,) array of at least 2 labels, got shape {labels.shape}")
    check_int("k", k, 2)
    rng = np.random.default_rng(seed)
    folds = np.empty(labels.size, dtype=int)
    for c in np.unique(labels):
        members = rng.permutation(np.flatnonzero(labels == c))
        folds[members] = (int(rng.integers(k)) + np.arange(members.size)) % k
    return folds


def query_scores(D: np.ndarray, queries, objective: str) -> tuple[np.ndarray, np.ndarray]:
    """The objective's value and FT of every query of ``D`` (q, N), each (q,), from one ranking (the objective: the
    mean of its scores); NaN for queries without a class mate. ``queries``: a
    :class:`~owks_cli.core.retrieval.metrics.Queries` (``D`` (t, t), each training query among the others) or an
    :class:`~owks_cli.core.retrieval.metrics.ExternalQueries` (perturbed copies among the training shapes)."""
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
    per = queries.per_query(D, tuple(dict.fromkeys(("FT", *SCORES[objective]))))
    return np.mean([per[k] for k in SCORES[objective]], axis=0), per["FT"]


def fold_means(values: np.ndarray, folds: np.ndarray) -> list[float]:
    """Mean of the per-query ``values`` (t,) over each fold's scored queries (NaN: not scored), fold by fold; NaN
    for a fold without a scored query."""
    out = []
    for f in range(int(folds.max()) + 1):
        v = values[(folds == f) & ~np.isnan(values)]
        out.append(float(v.mean()) if v.size else float("nan"))
    return out


def pooled_mean(values: np.ndarray) -> float:
    """Mean of the per-query ``values`` over every scored query (the held-out estimate of a setting)."""
    v = values[~np.isnan(values)]
    return float(v.mean()) if v.size else float("nan")


def with_copies(values: np.ndarray, copies: np.ndarray | None = None) -> float:
    """The estimate of a setting from the training queries' ``values`` and, where there are any, the perturbed
    copies' (``robustness.augment``): the mean of the two pooled means, so that what survives a scanner counts as
    much as the clean queries however many copies each shape has. Without scored copies, :func:`pooled_mean`."""
    clean = pooled_mean(values)
    if copies is None or np.isnan(copies).all():
        return clean
    return 0.5 * (clean + pooled_mean(copies))


def fold_means_with_copies(values: np.ndarray, folds: np.ndarray, copies: np.ndarray | None = None,
                           copy_folds: np.ndarray | None = None) -> list[float]:
    """:func:`with_copies` over each fold's queries and copies, fold by fold (NaN: a fold without a scored
    query)."""
    if copies is None:
        return fold_means(values, folds)
    return [with_copies(values[folds == f], copies[copy_folds == f]) if (folds == f).any() else float("nan")
            for f in range(int(folds.max()) + 1)]



@dataclass(frozen=True)
class Choice:
    """A setting chosen on held-out queries: the chosen ``setting`` (a tuple of values), each candidate's estimate
    of the objective and of FT (``"a/b"`` -> value), the chosen one's fold means and its per-query FT (t,)."""

    setting: tuple
    estimates: dict[str, float]
    ft: dict[str, float]
    fold_scores: list[float]
    held_out_ft: np.ndarray


def setting_name(setting: tuple) -> str:
    """A setting as the report and the artefacts name it: its values joined by '/' (``"50/l1"``, ``"32/0.1"``)."""
    return "/".join(f"{v:g}" if isinstance(v, float) else str(v) for v in setting)


def settle(values: dict[tuple, np.ndarray], fts: dict[tuple, np.ndarray], folds: np.ndarray,
           copies: tuple[dict[tuple, np.ndarray], np.ndarray] | None = None) -> Choice:
    """The candidate of the highest pooled estimate among ``values`` (setting -> its held-out per-query objective
    (t,)), the first in ``values``' order among equals (list the simplest first); ``fts``: the same per-query FT.
    ``copies``: the perturbed copies' per-query objective for each setting (a,) and each copy's fold (a,); the
    estimate is then :func:`with_copies` of both (the FT reported stays the training queries')."""
    cvalues, copy_folds = copies if copies is not None else ({}, None)
    estimates = {c: with_copies(v, cvalues.get(c)) for c, v in values.items()}
    chosen = max(values, key=lambda c: np.nan_to_num(estimates[c], nan=-1.0))
    return Choice(chosen, {setting_name(c): e for c, e in estimates.items()},
                  {setting_name(c): pooled_mean(fts[c]) for c in values},
                  fold_means_with_copies(values[chosen], np.asarray(folds, int), cvalues.get(chosen), copy_folds),
                  fts[chosen])


def choose_metric(X: np.ndarray, labels, folds: np.ndarray, metrics, objective: str = "ft+dcg",
                  block: int | None = None, copies: tuple[np.ndarray, np.ndarray] | None = None) -> Choice:
    """Choose the dissimilarity of one descriptor, the :class:`Choice` of setting ``(metric,)``, on the training
    rows ``X`` (t, b): each training query ranks every other training shape (nothing is fitted); the first of
    ``metrics`` among equal estimates. ``block``: the values per histogram, for ``emd``. ``copies``: the rows of
    perturbed copies of training shapes (a, b) and the position of each copy's source in ``X`` (a,)
    (``robustness.augment``): each copy ranks every training shape, and the estimate weighs the copies as much as
    the training queries (:func:`with_copies`), so that a metric that survives the perturbation is preferred."""
    labels, folds = np.asarray(labels), np.asarray(folds, int)
    queries = Queries(labels)
    rows, source = copies if copies is not None and len(copies[1]) else (None, None)
    outside = ExternalQueries(labels[source], labels) if rows is not None else None
    values, fts, cvalues = {}, {}, {}
    for metric in metrics:
        b = block if metric == "emd" else None
        values[(metric,)], fts[(metric,)] = query_scores(pairwise_distances(X, metric, block=b), queries, objective)
        if outside is not None:
            cvalues[(metric,)] = query_scores(cross_distances(rows, X, metric, block=b), outside, objective)[0]
    return settle(values, fts, folds, (cvalues, folds[source]) if outside is not None else None)
