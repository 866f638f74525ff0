"""Choices made on held-out folds of the training split (docs/method.md §16): ShapeDNA's length and metric, the
metrics of the descriptors beyond the paper and the learnt metric ``lda``; the fusion's choices are
:mod:`owks_cli.stages.fusion`'s. Only the training shapes' labels are read here: a test label changes no choice.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.distance import cdist

from owks_cli.config import Config, histogram_block
from owks_cli.core.retrieval.discriminant import (
    Discriminant,
    Standardizer,
    choose_discriminant,
    discriminant_distances,
    fit_discriminant,
    standardizer,
)
from owks_cli.core.retrieval.folds import choose_metric, pooled_mean, setting_name, stratified_folds
from owks_cli.core.signatures.shapedna import choose_spectrum
from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.io.dataset import Dataset

#: The learnt metric's name, and the descriptors it never takes as input (itself, and the fusion built on it).
LEARNT, NOT_INPUTS = "lda", ("lda", "owks-fused")


@dataclass(frozen=True)
class TrainingFolds:
    """The training shapes (indices into the collection), their classes and their folds, each (t,)."""

    train: np.ndarray
    labels: np.ndarray
    folds: np.ndarray


def training_folds(ds: Dataset, cfg: Config) -> TrainingFolds | None:
    """The seeded stratified folds of ``ds``'s training split; None when no training class has 2 shapes (nothing
    can be scored on it)."""
    train = np.asarray(ds.train, dtype=int)
    labels = np.asarray(ds.labels)[train]
    if train.size < 2 or np.unique(labels, return_counts=True)[1].max(initial=0) < 2:
        return None
    return TrainingFolds(train, labels, stratified_folds(labels, cfg.selection.folds, cfg.selection.seed))


def choose_shapedna(spectra: list[np.ndarray], cv: TrainingFolds | None, cfg: Config,
                    metric: str | None,
                    copies: tuple[list[np.ndarray], np.ndarray] | None = None) -> tuple[int, str, dict | None]:
    """ShapeDNA's length and metric for every shape's ``spectra``, and the record of the choice (None when it was
    not made here: ``selection.spectrum`` off, or no usable training split). ``metric``: the one the config names
    for ShapeDNA in ``retrieval.metrics``, which the folds then keep; None lets them choose l1 or l2. ``copies``:
    the ``robustness.augment`` copies' eigenvalues and the position of each one's source in the training split,
    scored as queries too."""
    longest = min(int(nonzero_spectrum(e).sum()) for e in spectra)
    fixed = metric or cfg.spectrum.metric
    if not cfg.selection.spectrum or cv is None:
        return min(cfg.spectrum.n, longest), fixed, None
    t0 = time.perf_counter()
    choice = choose_spectrum([spectra[i] for i in cv.train], cv.labels, cv.folds, cfg.spectrum.form,
                             metrics=(metric,) if metric else ("l1", "l2"), objective=cfg.fusion.objective,
                             copies=copies)
    chosen_n, chosen_metric = choice.setting
    n = min(chosen_n, longest)
    record = {"n": n, "metric": chosen_metric, "chosen": setting_name(choice.setting),
              "estimates": choice.estimates, "ft": choice.ft,
              "fold_scores": choice.fold_scores, "cv_ft": pooled_mean(choice.held_out_ft),
              "copies": 0 if copies is None else len(copies[1]), "seconds": round(time.perf_counter() - t0, 3)}
    if n < chosen_n:
        record["note"] = (f"the folds chose {chosen_n} eigenvalues; a shape outside the training split has only "
                          f"{longest} nonzero ones")
    return n, chosen_metric, record


#: The descriptors beyond the paper whose metric the folds choose (``selection.metrics``), each with its candidates:
#: the paper's baselines keep the paper's l1, so that they stay the baselines it compares.
METRIC_CANDIDATES = {"wks-multiscale": ("l1", "l2", "chi2", "emd"), "hks-multiscale": ("l1", "l2", "chi2", "emd"),
                     "bof-wks": ("l1", "l2", "chi2"), "bof-hks": ("l1", "l2", "chi2")}


def choose_metrics(X: dict[str, np.ndarray], cv: TrainingFolds | None, cfg: Config,
                   configured: dict[str, str | None],
                   copies: tuple[dict[str, np.ndarray], np.ndarray] | None = None) -> tuple[dict[str, str],
                                                                                         dict[str, dict]]:
    """The metric the folds choose for each descriptor of :data:`METRIC_CANDIDATES` in ``X`` (name -> (N, b)) whose
    metric the config does not name (``configured``: name -> the ``retrieval.metrics`` entry or None), and the
    record of each choice; nothing without ``selection.metrics`` or a usable training split. ``copies``: the rows of
    the ``robustness.augment`` copies (name -> (a, b)) and the position of each one's source in the training split
    (a,), scored as queries too."""
    if not cfg.selection.metrics or cv is None:
        return {}, {}
    chosen, records = {}, {}
    for name, candidates in METRIC_CANDIDATES.items():
        if name not in X or configured.get(name):
            continue
        t0 = time.perf_counter()
        extra = (copies[0][name], copies[1]) if copies is not None and name in copies[0] else None
        choice = choose_metric(np.asarray(X[name], float)[cv.train], cv.labels, cv.folds, candidates,
                               cfg.fusion.objective, block=histogram_block(name, cfg), copies=extra)
        chosen[name] = choice.setting[0]
        records[name] = {"metric": chosen[name], "chosen": setting_name(choice.setting),
                         "estimates": choice.estimates, "ft": choice.ft, "fold_scores": choice.fold_scores,
                         "copies": 0 if extra is None else len(extra[1]),
                         "seconds": round(time.perf_counter() - t0, 3)}
    return chosen, records


@dataclass
class Learnt:
    """The learnt metric of the collection: its ``inputs`` (descriptor names, concatenated in this order),
    the fitted :class:`Standardizer` and :class:`Discriminant`, every shape's projection ``X`` (N, q) and
    distances ``D`` (N, N), ``refit`` (a training mask (t,) -> the metric fitted on the masked shapes and their
    copies: the distances from the training shapes (t, t), then from the copies (a, t), to the training shapes, for
    the fusion's folds) and the record of the choice."""

    inputs: list[str]
    standardize: Standardizer
    project: Discriminant
    X: np.ndarray
    D: np.ndarray
    refit: Callable[[np.ndarray], np.ndarray]
    record: dict


def learn_metric(X: dict[str, np.ndarray], inputs: list[str], cv: TrainingFolds, cfg: Config,
                 extra: tuple[dict[str, np.ndarray], np.ndarray] | None = None) -> Learnt:
    """Fit the learnt metric on the training shapes' rows of the descriptors ``inputs`` of ``X`` (name -> (N, d)),
    its rank and shrinkage chosen on the folds. ``extra``: perturbed copies of training shapes to fit on as well,
    their rows (name -> (a, d)) and the position of each copy's source in the training split (a,)."""
    t0 = time.perf_counter()
    blocks = [np.asarray(X[n], float) for n in inputs]
    standardize = standardizer(blocks, cv.train)  # the clean training shapes' scale: the copies only add examples
    Z = standardize(np.hstack(blocks))
    Zt = Z[cv.train]
    source = extra[1] if extra is not None else np.zeros(0, int)
    Ze = (standardize(np.hstack([np.asarray(extra[0][n], float) for n in inputs])) if extra is not None else
          np.zeros((0, Z.shape[1])))
    choice = choose_discriminant(Zt, cv.labels, cv.folds, cfg.fusion.objective,
                                 extra=(Ze, cv.labels[source], cv.folds[source]))
    rank, shrinkage = choice.setting

    def fitted(mask: np.ndarray) -> Discriminant:
        """Fitted on the masked training shapes and the copies of those."""
        keep = mask[source]
        return fit_discriminant(np.vstack([Zt[mask], Ze[keep]]), np.concatenate([cv.labels[mask],
                                                                                  cv.labels[source][keep]]),
                                rank, shrinkage)

    project = fitted(np.ones(len(cv.train), bool))
    P = project(Z)

    def refit(mask: np.ndarray) -> np.ndarray:
        fit = project if mask.all() else fitted(mask)  # all: fitted already
        Pt = fit(Zt)
        return np.vstack([discriminant_distances(Pt), cdist(fit(Ze), Pt)])

    record = {"inputs": inputs, "rank": rank, "shrinkage": shrinkage, "chosen": setting_name(choice.setting),
              "dimensions": int(P.shape[1]),
              "estimates": choice.estimates, "ft": choice.ft, "fold_scores": choice.fold_scores,
              "cv_ft": pooled_mean(choice.held_out_ft), "seconds": round(time.perf_counter() - t0, 3)}
    return Learnt(inputs, standardize, project, P, discriminant_distances(P), refit, record)


def learnt_row(rows: dict[str, np.ndarray], inputs: list[str], standardize: Standardizer,
               project: Discriminant) -> np.ndarray:
    """One shape's learnt-metric row (q,) from its descriptor ``rows`` (a query's, placed among the collection)."""
    return project(standardize(np.concatenate([np.asarray(rows[n], float).ravel() for n in inputs])[None]))[0]
