"""Compiled mean squared difference of every pair of histograms, for the discriminative fitness.

numpy's ``np.mean((H[:, i, None] - H[:, i + 1:]) ** 2, axis=-1)`` row by row forms two (S, N - i - 1, b) temporaries a
row; this loop forms each pair's b squares in a buffer and sums them as ``np.add.reduce`` does along a contiguous axis
of at most 128 values (numpy's pairwise summation: eight accumulators), then divides by b as ``np.mean`` does, so the
values agree bit for bit. SHREC'11's 300 training shapes x 100 particles x 10 bins:
0.086 s a call against numpy's 0.25 s, one core.

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`); imported only where the fitness runs.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled

#: numpy's pairwise summation sums up to this many values with eight accumulators (PW_BLOCKSIZE), more by halves.
BLOCK = 128


@compiled
def _block_sum(x, n):  # pragma: no cover (compiled; tested through pair_mse)
    """``np.add.reduce(x[:n])`` of a contiguous float64 array, n <= BLOCK, operation for operation."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += x[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    end = n - n % 8
    for i in range(8, end, 8):
        r0 += x[i]
        r1 += x[i + 1]
        r2 += x[i + 2]
        r3 += x[i + 3]
        r4 += x[i + 4]
        r5 += x[i + 5]
        r6 += x[i + 6]
        r7 += x[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(end, n):
        res += x[i]
    return res


@compiled
def _pair_mse(H):  # pragma: no cover (compiled; tested through pair_mse)
    S, N, b = H.shape
    out = np.empty((S, N * (N - 1) // 2))
    squares = np.empty(b)
    for s in range(S):
        p = 0
        for i in range(N - 1):
            for j in range(i + 1, N):
                for k in range(b):
                    t = H[s, i, k] - H[s, j, k]
                    squares[k] = t * t
                out[s, p] = (0.0 + _block_sum(squares, b)) / b
                p += 1
    return out


def pair_mse(H: np.ndarray) -> np.ndarray:
    """Mean over the last axis of ``(H[s, i] - H[s, j]) ** 2`` for every pair i < j.

    More than :data:`BLOCK` bins (numpy sums those by halves: a recursion, which numba's cache mishandles) take numpy's
    expression itself.

    Parameters
    ----------
    H : (S, N, b) float array

    Returns
    -------
    (S, N (N - 1) / 2) float64 array, the pairs in ``np.triu_indices(N, 1)`` order
    """
    H = np.ascontiguousarray(H, dtype=float)
    S, N, b = H.shape
    if b <= BLOCK:
        return _pair_mse(H)
    return np.concatenate([np.mean((H[:, i, None, :] - H[:, i + 1:, :]) ** 2, axis=-1) for i in range(N - 1)]
                          + [np.empty((S, 0))], axis=1)
