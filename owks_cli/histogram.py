"""Global descriptors: area-weighted, normalised histograms of a per-vertex signature over a shared range."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError, check_array


def shared_range(values_list, quantile: float = 0.99) -> tuple[float, float]:
    """Bin range common to several shapes: ``[0, q-quantile]`` of all their values pooled (SPEC 4).

    Parameters
    ----------
    values_list : sequence of float arrays (any shapes; every entry is pooled, unweighted)
    quantile : float in (0.5, 1]
        The upper end is this quantile of the pooled values (1 = the maximum).

    Returns
    -------
    lo, hi : float, lo < hi
        ``lo = 0`` when every value is >= 0 (all the project's signatures); otherwise, for signed
        values, ``lo`` is the ``1 - quantile`` quantile.

    Raises
    ------
    ParameterError
        When there are no values, a value is not finite, or the range is empty (all values equal 0).
    """
    q = float(quantile)
    if not 0.5 < q <= 1:
        raise ParameterError(f"quantile: expected a value in (0.5, 1], got {quantile}")
    arrays = [check_array(f"values_list[{i}]", v).astype(float, copy=False).ravel() for i, v in enumerate(values_list)]
    pooled = np.concatenate(arrays) if arrays else np.empty(0)
    if pooled.size == 0:
        raise ParameterError("values_list: expected at least one value, got none")
    lo = 0.0 if pooled.min() >= 0 else float(np.quantile(pooled, 1.0 - q))
    hi = float(np.quantile(pooled, q))
    if not hi > lo:
        raise ParameterError(f"values_list: the range [{lo:.4g}, {hi:.4g}] is empty (constant values?)")
    return lo, hi


def _check_range(range_) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in range_)
    except (TypeError, ValueError):
        raise ParameterError(f"range_: expected a pair (lo, hi), got {range_!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ParameterError(f"range_: expected finite (lo, hi) with lo < hi, got {range_!r}")
    return lo, hi


def weighted_histogram(values: np.ndarray, weights: np.ndarray | None, bins: int = 10, range_=None) -> np.ndarray:
    """Normalised histogram of ``values`` with vertex-area ``weights``; out-of-range values are clipped.

    Values below ``lo`` are counted in the first bin and values above ``hi`` in the last, so every
    vertex contributes and the result sums to 1.

    Parameters
    ----------
    values : (n,) float array
    weights : (n,) float array, > 0, or None
        Vertex areas (mass diagonal): the histogram then does not depend on the mesh resolution.
        None: plain vertex counts (the paper's literal reading).
    bins : int, >= 1
        Equal-width bins over ``range_``.
    range_ : (lo, hi) or None
        Shared range of the shapes compared (see :func:`shared_range`). None: ``shared_range([values])``,
        this shape's own range, which makes histograms of different shapes incomparable.

    Returns
    -------
    (bins,) float array, >= 0, summing to 1
    """
    values = check_array("values", values, ndim=1).astype(float, copy=False)
    if values.size == 0:
        raise ParameterError("values: expected at least one value, got none")
    if weights is not None:
        weights = check_array("weights", weights, shape=(values.size,)).astype(float, copy=False)
        if np.any(weights <= 0):
            raise ParameterError(f"weights: expected values > 0, got {int(np.sum(weights <= 0))} that are not")
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ParameterError(f"bins: expected an integer >= 1, got {bins!r}")
    lo, hi = shared_range([values]) if range_ is None else _check_range(range_)
    # np.histogram puts hi itself in the last bin, so clipping to [lo, hi] is all the clamping needed.
    counts, _ = np.histogram(np.clip(values, lo, hi), bins=bins, range=(lo, hi), weights=weights)
    return counts / counts.sum()
