"""Compiled inner loops of :func:`owks_cli.core.histogram.row_histograms`: weighted bin counts of rows of values.

numpy needs four passes a row (scale, clip, truncate to integers, a weighted ``np.bincount``) and float64
temporaries between them. Here each row's bin indices come from one vectorised pass, then the weights are added to
the bins of eight rows at once. Neighbouring vertices' values share a bin, so each addition to a bin waits for the
previous one to it; eight rows' additions do not wait for each other. The arithmetic is numpy's, operation for
operation: the bin index ``floor(clip((float64(v) - lo) * scale, 0, bins - 1))`` and each bin's weights summed in
vertex order, so the counts agree bit for bit (one core, 100 SHREC'11 OWKS rows x 9.4k float32 values: one loop a
row takes 2.6 ms, eight rows at once 0.89 ms; the class fitness's reference over 9 ranges: 7.6 ms against 18.2).
It runs without the GIL: the thread pools of the global objectives run it in parallel. It indexes without bounds
checks, so its caller checks the shapes, and it counts the NaN values it skips (the caller refuses them, as numpy's
bincount does).

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`: machine code cached on disk); the module is
imported only where histograms are binned, so that the command line starts without numba.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled

#: Rows whose weights are added in one pass (independent chains of additions; 4: 1.06 ms, 8: 0.89 ms, 1: 2.6 ms for
#: the 100 rows above).
LANES = 8


@compiled
def _indices(v, low, scale, top, idx):  # pragma: no cover (compiled)
    """Bin index of each value of the row ``v`` into ``idx`` (int32), -1 for NaN; returns the NaN count.

    Branch-free selects, so that the loop vectorises: ``clip(x, 0, top)`` as numpy's (NaN stays NaN, then -1).
    """
    nan = 0
    for i in range(v.shape[0]):
        x = (np.float64(v[i]) - low) * scale
        ok = x == x
        x = 0.0 if x < 0.0 else x
        x = top if x > top else x
        nan += 0 if ok else 1
        idx[i] = np.int32(x) if ok else np.int32(-1)
    return nan


@compiled
def _add8(idx, weights, out, r):  # pragma: no cover (compiled)
    """Add ``weights[i]`` to ``out[r + t, idx[t, i]]`` for the 8 rows t, in vertex order (idx -1: skipped)."""
    i0, i1, i2, i3, i4, i5, i6, i7 = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6], idx[7]
    o0, o1, o2, o3, o4, o5, o6, o7 = out[r], out[r + 1], out[r + 2], out[r + 3], out[r + 4], out[r + 5], \
        out[r + 6], out[r + 7]
    for i in range(weights.shape[0]):
        w = weights[i]
        if i0[i] >= 0:
            o0[i0[i]] += w
        if i1[i] >= 0:
            o1[i1[i]] += w
        if i2[i] >= 0:
            o2[i2[i]] += w
        if i3[i] >= 0:
            o3[i3[i]] += w
        if i4[i] >= 0:
            o4[i4[i]] += w
        if i5[i] >= 0:
            o5[i5[i]] += w
        if i6[i] >= 0:
            o6[i6[i]] += w
        if i7[i] >= 0:
            o7[i7[i]] += w


@compiled
def bin_rows(values, lo, scale, weights, bins, out):  # pragma: no cover (compiled; tested through row_histograms)
    """Weighted bin counts of each row of ``values`` over each of its R ranges into ``out``; returns how many
    values (or ranges' ``lo``, ``scale``) were NaN and left out.

    Parameters
    ----------
    values : (S, n) float32 or float64 array
    lo, scale : (S, R) float64 arrays, each range's lower edge and bins per unit of value
    weights : (n,) float64 array
    bins : int
    out : (S, R, bins) float64 array, C-contiguous, overwritten
    """
    S, n = values.shape
    R = lo.shape[1]
    top = bins - 1.0
    flat_lo, flat_scale = lo.ravel(), scale.ravel()
    counts = out.reshape(S * R, bins)  # "rows" below: one per (row, range)
    counts[:] = 0.0
    idx = np.empty((LANES, n), np.int32)
    nan = 0
    r = 0
    while r < S * R:
        m = min(LANES, S * R - r)
        for t in range(m):
            nan += _indices(values[(r + t) // R], flat_lo[r + t], flat_scale[r + t], top, idx[t])
        if m == LANES:
            _add8(idx, weights, counts, r)
        else:  # the last rows, beside rows of nothing but -1, into a scratch block
            idx[m:] = -1
            tail = np.zeros((LANES, bins))
            _add8(idx, weights, tail, 0)
            counts[r:] = tail[:m]
        r += m
    return nan
