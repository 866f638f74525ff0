"""Bootstrap intervals of the mean over queries, for the report's metrics (docs/method.md §11).

A retrieval score is a mean over queries; how much it would move on another draw of queries from the same
classes is estimated by resampling the queries with replacement and reading the percentiles of the resampled
means (the percentile bootstrap). The resampling is seeded, so a report drawn twice shows the same intervals, and
every column of one call is resampled with the same queries (paired), so descriptors scored together are compared
on the same resamples.
"""

from __future__ import annotations

import numpy as np

from owks_cli.errors import ParameterError, check_array, check_int

#: Resamples and seed of the report's intervals (fixed: a report drawn again shows the same intervals).
RESAMPLES, SEED = 1000, 0


def bootstrap_interval(values, level: float = 0.95, resamples: int = RESAMPLES,
                       seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean over queries (rows) of each column of ``values``.

    Each resample draws ``q`` queries with replacement (the same draws for every column); the interval is the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles (linear interpolation) of the ``resamples`` means.

    Parameters
    ----------
    values : (q,) or (q, m) float array, finite, q >= 1
        Per-query scores (e.g. FT of each query), one column per score or descriptor; queries without a score
        (NaN, C = 0) must be left out by the caller.
    level : float in (0, 1)
        Coverage aimed at.
    resamples : int >= 1
    seed : int >= 0
        Seed of the resampling (:func:`numpy.random.default_rng`).

    Returns
    -------
    lo, hi : () float arrays for (q,) ``values``, (m,) for (q, m); ``lo <= hi``
    """
    values = check_array("values", values).astype(float, copy=False)
    if values.ndim not in (1, 2) or values.shape[0] == 0:
        raise ParameterError(f"values: expected a (q,) or (q, m) array with q >= 1, got shape {values.shape}")
    if not isinstance(level, (int, float)) or isinstance(level, bool) or not 0.0 < level < 1.0:
        raise ParameterError(f"level: expected a number in (0, 1), got {level!r}")
    resamples = check_int("resamples", resamples)
    seed = check_int("seed", seed, minimum=0)
    q = values.shape[0]
    draws = np.random.default_rng(seed).integers(0, q, size=(resamples, q))
    means = values[draws].mean(axis=1)  # (resamples,) or (resamples, m)
    lo, hi = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], axis=0)
    return lo, hi
