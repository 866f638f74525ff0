"""Compiled inner loops of :func:`owks_cli.core.histogram.row_histograms`: weighted bin counts of rows of values.

numpy needs four passes a row (scale, clip, truncate to integers, a weighted ``np.bincount``) and float64
temporaries between them; this loop takes each value once. Its arithmetic is numpy's, operation for operation:
the bin index ``floor(clip((float64(v) - lo) * scale, 0, bins - 1))`` and each bin's weights summed in vertex
order, so the counts agree bit for bit (one core, 100 rows x 9.6k float32 values: OWKS rows 5.1 -> 2.2 ms, random
values 4.3 -> 1.3 ms; neighbouring vertices' values share a bin, and each addition to it waits for the previous one).
It runs without the GIL: the thread pools of the global objectives run it in parallel. It indexes without bounds
checks, so its caller checks the shapes, and it counts the NaN values it skips (numpy's bincount refused them).

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`: machine code cached on disk); the module is
imported only where histograms are binned, so that the command line starts without numba.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled


@compiled
def _clipped(x, top):  # pragma: no cover (compiled)
    """numpy's ``clip(x, 0, top)`` of a bin coordinate ``x = (v - lo) * scale`` (NaN stays NaN)."""
    if x < 0.0:
        x = 0.0
    elif x > top:
        x = top
    return x


@compiled
def bin_rows(values, lo, scale, weights, bins, out):  # pragma: no cover (compiled; tested through row_histograms)
    """Weighted bin counts of each row of ``values`` (S, n) into ``out`` (S, bins), float64; returns how many values
    (or rows' ``lo``, ``scale``) were NaN and left out.

    Parameters
    ----------
    values : (S, n) float32 or float64 array, finite
    lo, scale : (S,) float64 arrays, each row's lower edge and bins per unit of value
    weights : (n,) float64 array
    bins : int
    out : (S, bins) float64 array, overwritten
    """
    S, n = values.shape
    top = bins - 1.0
    nan = 0
    for s in range(S):
        for b in range(bins):
            out[s, b] = 0.0
        low, sc = lo[s], scale[s]
        for i in range(n):
            x = _clipped((np.float64(values[s, i]) - low) * sc, top)
            if x != x:
                nan += 1
                continue
            out[s, int(x)] += weights[i]
    return nan


@compiled
def bin_rows_over(values, lo, scale, weights, bins, out):  # pragma: no cover (compiled; tested through row_histograms)
    """:func:`bin_rows` of each row over R ranges of its own, in one pass, into ``out`` (S, R, bins); the same counts
    bit for bit. Each value is read once for all R, and the R histograms' additions do not wait for each other (the
    class fitness bins its reference over every pair's range: a SHREC'11 class's 9 ranges, 100 rows x 9.5k values,
    14.4-17.1 ms against 18.5 ms in 9 passes of :func:`bin_rows`).

    Parameters
    ----------
    values : (S, n) float32 or float64 array
    lo, scale : (S, R) float64 arrays
    weights : (n,) float64 array
    bins : int
    out : (S, R, bins) float64 array, overwritten
    """
    S, n = values.shape
    R = lo.shape[1]
    top = bins - 1.0
    nan = 0
    counts = np.zeros((R, bins))  # one row's, kept in cache
    for s in range(S):
        counts[:] = 0.0
        low, sc = lo[s], scale[s]
        for i in range(n):
            v = np.float64(values[s, i])
            for q in range(R):
                x = _clipped((v - low[q]) * sc[q], top)
                if x != x:
                    nan += 1
                    continue
                counts[q, int(x)] += weights[i]
        out[s] = counts
    return nan
