"""Compiled ranks of each query's class mates, for the metrics of small classes (:meth:`metrics.Queries.relevance`).

The PSB metrics need only where each query's class mates fall in its ranked list. Counting, for each mate, the other
shapes ranked before it (nearer, or as near with a lower index: the stable sort's order, the query excluded) gives
the same positions as sorting every row, in ``N C`` comparisons a row instead of a sort: SHREC'11's fusion, 300
training shapes in classes of 10, 100 particles, one thread: 0.098 s a call instead of 0.295 s (the fusion's swarm
4.2 s instead of 9.4 s on two threads), the same metrics bit for bit.

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`); imported only where it runs.
"""

from __future__ import annotations

from owks_cli.core.compiled import compiled


@compiled
def mark_class_mates(D, codes, G):  # pragma: no cover (compiled; tested against the sorted ranks)
    """Set ``G[q, r]`` where rank r (0-based) of query q's ranked list holds a shape of its class.

    Parameters
    ----------
    D : (N, N) float64 array, finite
    codes : (N,) int array, class codes
    G : (N, N - 1) bool array, all False on entry
    """
    N = D.shape[0]
    for q in range(N):
        for j in range(N):
            if j == q or codes[j] != codes[q]:
                continue
            d = D[q, j]
            r = 0
            for k in range(N):
                x = D[q, k]
                if k != q and (x < d or (x == d and k < j)):
                    r += 1
            G[q, r] = True
