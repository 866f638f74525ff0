"""Compiled order statistics of two pooled value sets, for :func:`owks_cli.core.histogram.pooled_quantile_with`.

The class fitness pools the reference shape's values with each member's for the pair's bin range. Only the member's
values at or above the reference's own order statistic of the pooled rank can rank that high (module docstring of
:func:`owks_cli.core.histogram.pooled_quantile_with`), so one pass copies those (a few hundred of ~9.5k) beside the
reference's tail, and a quickselect over that small buffer finds the two order statistics: no partition of the
member's whole row (SHREC'11, 100 rows of ~9.4k float32 values a member: 1.25-1.57 ms with numpy's partitions,
0.67-0.97 ms).

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`); imported only where the fitness runs.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled


@compiled
def _select(buf, c, k):  # pragma: no cover (compiled; tested through pooled_quantile_with)
    """Reorder ``buf[:c]`` so that ``buf[k]`` is its k-th smallest value (0-based), everything before it <= it and
    everything after it >= it (a quickselect, median-of-three pivots; a sort of what is left after 64 rounds)."""
    lo, hi = 0, c - 1
    for _ in range(64):
        if hi <= lo:
            return
        mid = (lo + hi) // 2
        # median of three into buf[mid], then Hoare's partition around its value
        if buf[mid] < buf[lo]:
            buf[mid], buf[lo] = buf[lo], buf[mid]
        if buf[hi] < buf[lo]:
            buf[hi], buf[lo] = buf[lo], buf[hi]
        if buf[hi] < buf[mid]:
            buf[hi], buf[mid] = buf[mid], buf[hi]
        pivot = buf[mid]
        i, j = lo, hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
        # now buf[lo..j] <= pivot <= buf[i..hi], and buf[j+1..i-1] == pivot
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return
    buf[lo:hi + 1] = np.sort(buf[lo:hi + 1])


@compiled
def pooled_statistics(tops, values, r, below, above):  # pragma: no cover (compiled; tested through the caller)
    """Per row s, the r-th and (r - 1)-th largest (0-based) of ``tops[s]`` pooled with ``values[s]`` into ``below`` and
    ``above`` (float64; ``above = below`` for r = 0).

    Parameters
    ----------
    tops : (S, t) array, each row part A's t largest values, descending; t > r, or A whole (then every value of B is
        pooled)
    values : (S, n) array, part B's values, of the same dtype
    r : int, >= 0
    below, above : (S,) float64 arrays, overwritten
    """
    S, t = tops.shape
    n = values.shape[1]
    buf = np.empty(t + n + 1, tops.dtype)
    for s in range(S):
        tau = tops[s, r] if r < t else -np.inf
        for j in range(t):
            buf[j] = tops[s, j]
        c = t
        v = values[s]
        for i in range(n):
            x = v[i]
            buf[c] = x
            c += 1 if x >= tau else 0
        k = c - 1 - r
        _select(buf, c, k)
        below[s] = np.float64(buf[k])
        if r == 0:
            above[s] = below[s]
        else:
            m = buf[k + 1]
            for i in range(k + 2, c):
                if buf[i] < m:
                    m = buf[i]
            above[s] = np.float64(m)
