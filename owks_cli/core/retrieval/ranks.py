"""Compiled ranks of each query's class mates, for the metrics of small classes (:meth:`metrics.Queries.relevance`,
:meth:`metrics.ExternalQueries.relevance`).

The PSB metrics need only where each query's class mates fall in its ranked list. Counting, for each mate, the other
shapes ranked before it (nearer, or as near with a lower index: the stable sort's order, the query excluded where it
is one of the collection's shapes) gives
the same positions as sorting every row, in ``N C`` comparisons a row instead of a sort: SHREC'11's fusion, 300
training shapes in classes of 10, 100 particles, one thread: 0.098 s a call instead of 0.295 s (the fusion's swarm
4.2 s instead of 9.4 s on two threads), the same metrics bit for bit.

numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`); imported only where it runs.
"""

from __future__ import annotations

from owks_cli.core.compiled import compiled


@compiled
def mark_class_mates(D, codes, query_codes, own, G):  # pragma: no cover (compiled; tested against the sorted ranks)
    """Set ``G[q, r]`` where rank r (0-based) of query q's ranked list holds a shape of its class.

    Parameters
    ----------
    D : (q, N) float64 array, finite
    codes : (N,) int array, the collection's class codes
    query_codes : (q,) int array, the queries' class codes, in the same coding
    own : (q,) int array, each query's index in the collection, excluded from its list; -1: a query from outside,
        whose list is the whole collection
    G : (q, N) bool array (N - 1 columns suffice where every query is in the collection), all False on entry
    """
    Q, N = D.shape
    for q in range(Q):
        for j in range(N):
            if j == own[q] or codes[j] != query_codes[q]:
                continue
            d = D[q, j]
            r = 0
            for k in range(N):
                x = D[q, k]
                if k != own[q] and (x < d or (x == d and k < j)):
                    r += 1
            G[q, r] = True
