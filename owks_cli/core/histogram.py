"""Global descriptors: area-weighted, normalised histograms of a per-vertex signature over a shared range."""

from __future__ import annotations

import numpy as np

from owks_cli.errors import ParameterError, check_array, check_int


def shared_range(values_list, quantile: float = 0.99) -> tuple[float, float]:
    """Bin range common to several shapes: ``[0, q-quantile]`` of all their values pooled (docs/method.md §7).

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
    arrays = [check_array(f"values_list[{i}]", v).astype(float, copy=False).reshape(-1, 1)
              for i, v in enumerate(values_list)]
    lo, hi = shared_ranges(arrays, quantile)
    return float(lo[0]), float(hi[0])


def shared_ranges(values_list, quantile: float = 0.99) -> tuple[np.ndarray, np.ndarray]:
    """:func:`shared_range` of each column: S ranges at once, for a swarm of S alphas.

    Parameters
    ----------
    values_list : sequence of (n_i, S) float arrays, pooled along axis 0 (finite, not re-checked here)
    quantile : float in (0.5, 1]

    Returns
    -------
    lo, hi : (S,) float arrays
    """
    return shared_row_ranges([np.asarray(v).T for v in values_list], quantile)


#: Rows per pass of :func:`shared_row_ranges` over the parts.
RANGE_ROWS = 16


def shared_row_ranges(rows_list, quantile: float = 0.99, map_=map) -> tuple[np.ndarray, np.ndarray]:
    """:func:`shared_ranges` of parts given as rows: row s of every part pooled, for each s.

    A row of values >= 0 (every signature owks bins) gets its upper end from each part's largest values
    (:class:`PooledRowQuantile`: ``np.quantile`` of the pooled float64 values bit for bit, without pooling them); a
    row with a negative value pools its float64 values for both ends. SHREC'11's retrieve stage, 242 rows of 300
    training shapes' 4096 samples: 1.2 s, against 7.4 s pooled and partitioned row by row.

    Parameters
    ----------
    rows_list : sequence of (S, n_i) float arrays, in any float precision (finite, not re-checked here)
    quantile : float in (0.5, 1]
    map_ : takes each part's tails (a thread pool's ``map`` spreads them over its threads; the result does not depend
        on it)

    Returns
    -------
    lo, hi : (S,) float arrays
    """
    q = float(quantile)
    if not 0.5 < q <= 1:
        raise ParameterError(f"quantile: expected a value in (0.5, 1], got {quantile}")
    parts = [np.asarray(r) for r in rows_list if np.shape(r)[1]]
    if not parts:
        raise ParameterError("values_list: expected at least one value, got none")
    S = parts[0].shape[0]
    lo, hi = np.zeros(S), np.empty(S)
    signed = np.zeros(S, dtype=bool)
    for p in parts:
        signed |= p.min(axis=1) < 0
    positive = np.flatnonzero(~signed)
    # A few rows at a time: each part's rows are then small contiguous blocks, and the tails' work stays in cache.
    top = PooledRowQuantile([p.shape[1] for p in parts], q)
    for i in range(0, len(positive), RANGE_ROWS):
        rows = positive[i:i + RANGE_ROWS]
        block = slice(rows[0], rows[-1] + 1) if rows[-1] - rows[0] == len(rows) - 1 else rows
        hi[rows] = top(lambda j: parts[j][block], map_)
    # Signed rows pool their float64 values, one row's copy at a time (not all rows': 2.3 GB for 300 SHREC'11
    # shapes' multi-scale samples).
    for c in np.flatnonzero(signed):
        pooled = np.concatenate([np.asarray(p[c], dtype=float) for p in parts])
        hi[c], lo[c] = np.quantile(pooled, q), np.quantile(pooled, 1.0 - q)
    if not np.all(hi > lo):
        j = int(np.argmax(~(hi > lo)))
        raise ParameterError(f"values_list: the range [{lo[j]:.4g}, {hi[j]:.4g}] is empty (constant values?)")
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
    check_int("bins", bins)
    lo, hi = shared_range([values]) if range_ is None else _check_range(range_)
    return weighted_histograms(values[:, None], weights, bins, np.array([lo]), np.array([hi]))[0]


def top_values(values: np.ndarray, count: int, axis: int = 0) -> np.ndarray:
    """The ``count`` largest values of each column (``axis=0``: (n, S) -> (count, S)) or each row
    (``axis=1``: (S, n) -> (S, count)), descending along ``axis``."""
    n = values.shape[axis]
    count = min(count, n)
    top = np.partition(values, n - count, axis=axis)
    top = top[n - count:] if axis == 0 else top[:, n - count:]
    return -np.sort(-top, axis=axis)


def tail_length(n_pooled: int, quantile: float) -> int:
    """How many of the largest values of each pooled part determine its ``quantile`` (linear interpolation)."""
    return int(np.ceil((n_pooled - 1) * (1.0 - quantile))) + 2


def pooled_quantile_with(tops: np.ndarray, size: int, values: np.ndarray, quantile: float) -> np.ndarray:
    """``np.quantile`` (linear method) of each row of two value sets pooled, one given by its largest values only.

    Exact from the other set's values at or above the first set's own order statistic of the pooled rank: the first
    set alone holds that many values at or above it, so no smaller value of the second can rank that high (the compiled
    loops of :mod:`owks_cli.core.selection`; no partition of the second set's whole rows).

    Parameters
    ----------
    tops : (S, t) float array, each row the first set's t largest values, descending (:func:`top_values`, axis 1),
        ``t >= min(size, tail_length(size + n, quantile))``
    size : int, the first set's full length
    values : (S, n) float array, the second set, whole
    quantile : float in (0.5, 1]

    Returns
    -------
    (S,) float array, equal bit for bit to ``np.quantile(concatenate([first, values], axis=1), quantile, axis=1)`` in
    float64
    """
    from owks_cli.core.selection import pooled_statistics  # here: the command line starts without numba

    dtype = np.result_type(tops, values)
    tops = np.ascontiguousarray(tops, dtype=dtype)
    values = np.ascontiguousarray(values, dtype=dtype)
    if tops.ndim != 2 or values.ndim != 2 or len(tops) != len(values):
        raise ParameterError(f"tops, values: expected (S, t) and (S, n) arrays, got {tops.shape} and {values.shape}")
    r, gamma = _rank(int(size) + values.shape[1], quantile)
    if tops.shape[1] <= r and tops.shape[1] < size:
        raise ParameterError(f"tops: need the {r + 1} largest values of each row, got {tops.shape[1]}")
    below, above = np.empty(len(tops)), np.empty(len(tops))
    pooled_statistics(tops, values, r, below, above)
    return _interpolated(below, above, gamma)


def _rank(N: int, quantile: float) -> tuple[int, float]:
    """Where numpy's linear ``quantile`` of N values sits: the rank from the top of the lower order statistic,
    and the interpolation weight towards the next larger one."""
    h = (N - 1) * float(quantile)
    low = int(np.floor(h))
    return N - 1 - low, h - low


def _top_statistic(merged: np.ndarray, r: int, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The r-th largest value of each row of ``merged`` (S, M), and the quantile interpolated from it towards the
    (r - 1)-th with numpy's formula, operation for operation (so that the results agree bit for bit).

    ``merged`` is the caller's scratch: partitioned in place, in its own precision (order statistics are exact in
    any), only the two values per row taken to float64 (300 SHREC'11 shapes' float32 tails: 60 MB, where a float64
    copy and a partitioned copy of it take 240 MB more).
    """
    M = merged.shape[1]
    merged.partition([M - 1 - r] + ([M - r] if r >= 1 else []), axis=1)  # a partition, not a sort
    below = merged[:, M - 1 - r].astype(float)
    above = merged[:, M - r].astype(float) if r >= 1 else below
    return below, _interpolated(below, above, gamma)


def _interpolated(below: np.ndarray, above: np.ndarray, gamma: float) -> np.ndarray:
    """numpy's linear interpolation between two order statistics, operation for operation."""
    d = above - below
    return above - d * (1 - gamma) if gamma >= 0.5 else below + d * gamma


#: Safety factor of :class:`PooledRowQuantile`'s first tails over each part's share of the pooled tail.
TAIL_SAFETY = 3
#: A part whose tail fell short next keeps this many times the values it turned out to need.
TAIL_GROWTH = 1.5


class PooledRowQuantile:
    """``np.quantile`` (linear) of each row pooled over several parts, from a few of each part's largest values.

    Each part first contributes ``TAIL_SAFETY`` times its proportional share of the pooled tail. The result is
    exact where every truncated part's smallest kept value is at most the order statistic found (no value left
    out can then rank above it). Where a part's tail fell short in some row, only that part is computed again,
    for the values above the tails' statistic (a lower bound of the pooled one), and it keeps a longer tail on
    later calls: parts are computed about once a call even when a few of them hold most of the top (SHREC'11's
    300 shapes' OWKS, the discriminative fitness). The tail lengths change only the work, never the result.

    Parameters
    ----------
    sizes : list of int, n_j, the parts' lengths along axis 1
    quantile : float in (0.5, 1]
    """

    def __init__(self, sizes: list[int], quantile: float):
        self.sizes = [int(n) for n in sizes]
        N = sum(self.sizes)
        self.r, self.gamma = _rank(N, quantile)
        self.counts = [min(n, int(np.ceil(TAIL_SAFETY * (self.r + 2) * n / N)) + 2) for n in self.sizes]

    def __call__(self, part, map_=map) -> np.ndarray:
        """The quantile of each row; ``part(j)`` -> (S, n_j) float array, the same each call.

        ``map_`` runs the parts' first pass (a thread pool's ``map`` spreads it over threads; the result does not
        depend on it).

        Returns
        -------
        (S,) float array, equal bit for bit to ``np.quantile(concatenate(parts, axis=1), quantile, axis=1)`` in
        float64
        """
        r, gamma = self.r, self.gamma
        tails = list(map_(lambda j: top_values(part(j), self.counts[j], axis=1), range(len(self.sizes))))
        below, out = _top_statistic(np.concatenate(tails, axis=1), r, gamma)
        # short[j, b]: part j may have left out a value >= below[b] (values left out are <= its smallest kept one).
        short = np.array([(t[:, -1] >= below) & (c < n) for t, c, n in zip(tails, self.counts, self.sizes)])
        bad = np.flatnonzero(short.any(axis=0))
        if not len(bad):
            return out
        # Every value >= below, from every part, holds the pooled order statistics; for the parts that are not short
        # in a row their tails already hold all of those.
        floor_ = below[bad]
        kept = [[t[i][t[i] >= floor_[b]] for t in tails] for b, i in enumerate(bad)]
        recomputed = np.flatnonzero(short[:, bad].any(axis=1))
        for j in recomputed:
            for b, row in enumerate(part(j)[bad]):
                kept[b][j] = row[row >= floor_[b]]
        statistic = np.empty(len(bad))
        for b, i in enumerate(bad):
            lower, value = _top_statistic(np.concatenate(kept[b])[None, :], r, gamma)
            statistic[b], out[i] = lower[0], value[0]
        # A part needs its values at or above the pooled statistic (not above the floor, which a short part holding
        # much of the top pulls far down: every part would then keep ~3 times its share for the rest of the run).
        for j in recomputed:
            needed = max(int(np.count_nonzero(kept[b][j] >= statistic[b])) for b in range(len(bad)))
            self.counts[j] = min(self.sizes[j], max(self.counts[j], int(np.ceil(TAIL_GROWTH * needed)) + 2))
        return out


def weighted_histograms(values: np.ndarray, weights: np.ndarray | None, bins: int, lo: np.ndarray,
                        hi: np.ndarray) -> np.ndarray:
    """:func:`weighted_histogram` of each column over its own range: S histograms in one pass.

    Bin j of column s holds ``lo_s + j w_s <= v < lo_s + (j + 1) w_s`` with ``w_s = (hi_s - lo_s) / bins``,
    values clipped into the first and last bins (as numpy's histogram, up to rounding exactly at an edge).

    Parameters
    ----------
    values : (n, S) float array
    weights : (n,) float array, > 0, or None (validated by the caller)
    bins : int
    lo, hi : (S,) float arrays, lo < hi

    Returns
    -------
    (S, bins) float array, each row >= 0 and summing to 1
    """
    return row_histograms(np.asarray(values).T, weights, bins, lo, hi)


def row_histograms(values: np.ndarray, weights: np.ndarray | None, bins: int, lo: np.ndarray,
                   hi: np.ndarray) -> np.ndarray:
    """:func:`weighted_histograms` of the rows of ``values`` (S, n): the optimizer's layout, one row a particle.

    The bin index is ``floor((v - lo) * (bins / (hi - lo)))`` in float64, whatever the values' precision, clipped
    into the first and last bins; the compiled loops of :mod:`owks_cli.core.binning` count them.

    Parameters
    ----------
    values : (S, n) float array
    weights : (n,) float array, > 0, or None
    bins : int
    lo, hi : (S,) float arrays, lo < hi: one range a row; or (S, R): R ranges a row, binned in one pass

    Returns
    -------
    (S, bins) float array, or (S, R, bins) for (S, R) ranges; each histogram >= 0 and summing to 1
    """
    from owks_cli.core.binning import bin_rows  # here: the command line starts without numba

    values = check_array("values", values, ndim=2, finite=False)  # NaN: counted by the loop, no extra pass
    S, n = values.shape
    lo = check_array("lo", np.asarray(lo, float))
    if lo.ndim not in (1, 2) or lo.shape[0] != S:
        raise ParameterError(f"lo: expected shape ({S},) or ({S}, R), got {lo.shape}")
    hi = check_array("hi", np.asarray(hi, float), shape=lo.shape)
    w = np.ones(n) if weights is None else check_array("weights", np.asarray(weights, float), shape=(n,))
    R = 1 if lo.ndim == 1 else lo.shape[1]
    counts = np.empty((S, R, check_int("bins", bins)))
    nan = bin_rows(values, lo.reshape(S, R), (bins / (hi - lo)).reshape(S, R), w, bins, counts)
    if nan:
        raise ParameterError(f"values: expected finite values and ranges, {nan} NaN of {counts.size // bins * n}")
    return (counts / counts.sum(axis=-1, keepdims=True)).reshape(*lo.shape, bins)
