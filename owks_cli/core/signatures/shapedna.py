"""ShapeDNA (Reuter, Wolter and Peinecke 2006): the first eigenvalues of the unit-area shape as its descriptor.

The eigenvalues already computed for every other signature cost nothing more; isometric shapes have equal
spectra, so the spectrum is pose-invariant by construction (docs/method.md §13).
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.retrieval.distances import cross_distances, pairwise_distances
from owks_cli.core.retrieval.folds import Choice, query_scores, settle
from owks_cli.core.retrieval.metrics import ExternalQueries, Queries
from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import ParameterError, check_int

#: ``raw``: lambda_1..lambda_N; ``log``: their logarithms; ``scaled``: lambda_i / i, which Weyl's law
#: (lambda_i ~ 4 pi i / area) makes of one order of magnitude, so no few large eigenvalues dominate a distance;
#: ``weyl``: log(lambda_i / i) less its median over the n compared, a scale set by Weyl's law instead of the area,
#: which a missing part shifts (docs/method.md §13).
FORMS = ("raw", "log", "scaled", "weyl")


def shape_dna(evals: np.ndarray, n: int, form: str = "scaled") -> np.ndarray:
    """The first ``n`` nonzero eigenvalues of a unit-area shape, in the comparison form ``form`` (all > 0 but in
    the logarithmic forms).

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 ~ 0 included (as ``eigen.h5`` stores them)
    n : int >= 1, eigenvalues kept; at most the number of nonzero ones
    form : {"raw", "log", "scaled", "weyl"}, see :data:`FORMS`

    Returns
    -------
    (n,) float array
    """
    if form not in FORMS:
        raise ParameterError(f"form: expected one of {FORMS}, got {form!r}")
    E = np.asarray(evals, dtype=float)[nonzero_spectrum(evals)]
    check_int("n", n, 1, E.size)
    E = E[:n]
    if form == "weyl":
        # A scale read from the compared eigenvalues themselves, their median offset from Weyl's line lambda_i ~
        # 4 pi i / area: where a cut removes part of the area, the first eigenvalues move less than the area does
        # (docs/method.md §13), and the median ignores the few that move most. Beyond the n compared, a scan's
        # spikes add eigenvalues of their own and would move it.
        offset = np.log(E / np.arange(1, n + 1))
        return offset - np.median(offset)
    if form == "log":
        return np.log(E)
    if form == "scaled":
        return E / np.arange(1, n + 1)
    return E


#: The lengths the folds choose ShapeDNA's N from, each kept when shorter than every shape's nonzero spectrum (the
#: longest common length is always a candidate).
LENGTHS = (10, 20, 30, 50, 75, 100, 150, 200, 300)


def choose_spectrum(spectra: list[np.ndarray], labels, folds: np.ndarray, form: str = "scaled",
                    metrics=("l1", "l2"), objective: str = "ft+dcg", lengths=LENGTHS,
                    copies: tuple[list[np.ndarray], np.ndarray] | None = None) -> Choice:
    """Choose ShapeDNA's length and metric, the :class:`~owks_cli.core.retrieval.folds.Choice` of setting
    ``(n, metric)``, on the training shapes' queries, each ranking every other training shape (nothing is fitted,
    so every query is held out); the shortest length, then the first metric, among equal estimates.

    Parameters
    ----------
    spectra : t (k_i,) float arrays, the training shapes' eigenvalues as :func:`shape_dna` takes them
    labels : (t,) their classes
    folds : (t,) int array, for the fold means reported
    copies : the eigenvalues of perturbed copies of training shapes (a arrays) and the position of each copy's
        source in ``spectra`` (a,) (``robustness.augment``), or None. Each copy ranks every training shape, and the
        estimate weighs the copies as much as the training queries
        (:func:`~owks_cli.core.retrieval.folds.with_copies`); no length longer than a copy's spectrum is tried.
    """
    extra, source = copies if copies is not None and len(copies[1]) else ([], None)
    longest = min(int(nonzero_spectrum(e).sum()) for e in [*spectra, *extra])
    if longest < 1:
        raise ParameterError("spectra: a training shape or a copy has no nonzero eigenvalue")
    labels, folds = np.asarray(labels), np.asarray(folds, int)
    queries = Queries(labels)
    outside = ExternalQueries(labels[source], labels) if extra else None
    candidates = [(n, metric) for n in sorted({n for n in lengths if n < longest} | {longest}) for metric in metrics]
    values, fts, cvalues = {}, {}, {}
    for n, metric in candidates:
        X = np.stack([shape_dna(e, n, form) for e in spectra])
        values[(n, metric)], fts[(n, metric)] = query_scores(pairwise_distances(X, metric), queries, objective)
        if outside is not None:
            Xc = np.stack([shape_dna(e, n, form) for e in extra])
            cvalues[(n, metric)] = query_scores(cross_distances(Xc, X, metric), outside, objective)[0]
    return settle(values, fts, folds, (cvalues, folds[source]) if outside is not None else None)
