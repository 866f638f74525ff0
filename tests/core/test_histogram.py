"""Histograms: hand-computed cases, clipping, shared range, and invariance of the OWKS histogram."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.histogram import shared_range, weighted_histogram
from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.wks import Spectrum
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import ParameterError

from conftest import icosphere, random_rotation


def owks_and_mass(V, F):
    Vn, _, _ = normalize_unit_area(V, F)
    L, mass = cotangent_laplacian(Vn, F)
    r = eigenpairs(L, mass, 60)
    return Spectrum.from_eigen(r.evals, r.evecs).owks(7.0)[:, 0], mass


def test_hand_computed_with_clipping():
    values = np.array([0.1, 0.2, 0.6, 0.9, 1.5, -0.3])
    weights = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    # bin [0, 0.5): 0.1, 0.2 and -0.3 clipped to 0 -> 1 + 2 + 6; bin [0.5, 1]: 0.6, 0.9, 1.5 clipped -> 3 + 4 + 5
    np.testing.assert_allclose(weighted_histogram(values, weights, bins=2, range_=(0.0, 1.0)), [9 / 21, 12 / 21])
    np.testing.assert_allclose(weighted_histogram(values, None, bins=2, range_=(0.0, 1.0)), [0.5, 0.5])
    # The upper end itself belongs to the last bin.
    np.testing.assert_allclose(weighted_histogram(np.array([0.0, 1.0]), None, bins=4, range_=(0.0, 1.0)),
                               [0.5, 0, 0, 0.5])


def test_sums_to_one():
    rng = np.random.default_rng(0)
    h = weighted_histogram(rng.random(500) * 3, rng.random(500) + 0.1, bins=10, range_=(0.5, 2.0))
    assert h.shape == (10,) and np.all(h >= 0)
    assert h.sum() == pytest.approx(1.0, abs=1e-12)


def test_shared_range_by_hand():
    # 0.99 quantile of 1..100 with linear interpolation: position 0.99 * 99 = 98.01 -> 99.01
    assert shared_range([np.arange(1.0, 51.0), np.arange(51.0, 101.0)]) == pytest.approx((0.0, 99.01))
    assert shared_range([np.array([3.0, 1.0, 2.0])], quantile=1.0) == (0.0, 3.0)
    # Signed values: symmetric quantiles.
    assert shared_range([np.arange(-50.0, 51.0)], quantile=0.9) == pytest.approx((-40.0, 40.0))


def test_owks_histogram_invariant_to_rigid_motion_scale_and_vertex_order():
    rng = np.random.default_rng(2)
    V, F = icosphere(3)
    V = V * (1 + 0.15 * rng.random((len(V), 1)))
    values, mass = owks_and_mass(V, F)
    lohi = shared_range([values])
    ref = weighted_histogram(values, mass, range_=lohi)

    moved, mass_m = owks_and_mass(2.5 * V @ random_rotation(rng).T + rng.standard_normal(3), F)
    np.testing.assert_allclose(weighted_histogram(moved, mass_m, range_=lohi), ref, atol=1e-12)

    perm = rng.permutation(len(V))  # new vertex i is old vertex perm[i]
    inverse = np.argsort(perm)
    values_p, mass_p = owks_and_mass(V[perm], inverse[F])
    np.testing.assert_allclose(values_p, values[perm], rtol=1e-8)
    np.testing.assert_allclose(weighted_histogram(values_p, mass_p, range_=lohi), ref, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(values=np.ones((2, 2)), weights=None), "values"),
        (dict(values=np.array([0.1, np.nan]), weights=None), "values"),
        (dict(values=np.ones(3), weights=np.ones(2)), "weights"),
        (dict(values=np.ones(3), weights=np.array([1.0, 0.0, 1.0])), "weights"),
        (dict(values=np.ones(3), weights=None, bins=0), "bins"),
        (dict(values=np.ones(3), weights=None, range_=(1.0, 1.0)), "range_"),
        (dict(values=np.ones(3), weights=None, range_=(0.0,)), "range_"),
    ],
)
def test_weighted_histogram_rejects(kwargs, match):
    kwargs.setdefault("range_", (0.0, 2.0))
    with pytest.raises(ParameterError, match=match):
        weighted_histogram(**kwargs)


def test_shared_range_rejects():
    with pytest.raises(ParameterError, match="empty"):
        shared_range([np.zeros(4)])
    with pytest.raises(ParameterError, match="quantile"):
        shared_range([np.ones(4)], quantile=0.2)
    with pytest.raises(ParameterError, match="at least one"):
        shared_range([])


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from owks_cli.core.histogram import pooled_quantile_with, tail_length, top_values  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 300), st.integers(1, 300), st.sampled_from([0.51, 0.9, 0.99, 0.999, 1.0]),
       st.integers(0, 10_000), st.booleans())
def test_pooled_quantile_with_equals_numpy_quantile(na, nb, q, seed, ties):
    """The first set by its tail (of the pooled length's, or whole when shorter), the second whole."""
    rng = np.random.default_rng(seed)
    A, B = ((rng.integers(0, 5, (3, n)).astype(float) if ties else rng.random((3, n))) for n in (na, nb))
    got = pooled_quantile_with(top_values(A, tail_length(na + nb, q), axis=1), na, B, q)
    np.testing.assert_array_equal(got, np.quantile(np.concatenate([A, B], axis=1), q, axis=1))


def test_top_values_descending():
    v = np.array([[3.0, 1.0], [1.0, 5.0], [2.0, 4.0]])
    np.testing.assert_array_equal(top_values(v, 2), [[3.0, 5.0], [2.0, 4.0]])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=5), st.sampled_from([0.51, 0.9, 0.99, 1.0]),
       st.integers(0, 10_000), st.booleans(), st.booleans())
def test_pooled_row_quantile_is_numpy_quantile_bit_for_bit(sizes, q, seed, ties, skewed):
    from owks_cli.core.histogram import PooledRowQuantile

    rng = np.random.default_rng(seed)
    quantile = PooledRowQuantile(sizes, q)
    for _ in range(3):  # later calls run with the tail lengths the earlier ones learned
        parts = [(rng.integers(0, 5, (3, n)) if ties else rng.random((3, n))).astype(np.float32) for n in sizes]
        if skewed:  # one part holds the whole top: its proportional share of the tail is too short
            parts[0] = parts[0] + 10.0
        got = quantile(lambda j: parts[j])
        want = np.quantile(np.concatenate(parts, axis=1).astype(float), q, axis=1)
        np.testing.assert_array_equal(got, want)


def test_pooled_row_quantile_recomputes_only_the_parts_that_fell_short():
    from owks_cli.core.histogram import PooledRowQuantile

    rng = np.random.default_rng(0)
    sizes = [2000] * 6
    parts = [rng.random((4, n)) for n in sizes]
    parts[2] = parts[2] + 1.0  # part 2 holds the whole top 1 %: six times its proportional share
    calls = []

    def part(j):
        calls.append(j)
        return parts[j]

    quantile = PooledRowQuantile(sizes, 0.99)
    want = np.quantile(np.concatenate(parts, axis=1), 0.99, axis=1)
    np.testing.assert_array_equal(quantile(part), want)
    assert calls == [0, 1, 2, 3, 4, 5, 2]
    calls.clear()
    np.testing.assert_array_equal(quantile(part), want)  # the longer tail of part 2 now suffices
    assert calls == [0, 1, 2, 3, 4, 5]


def test_row_histograms_equal_numpy_histograms():
    from owks_cli.core.histogram import row_histograms

    rng = np.random.default_rng(0)
    V = rng.random((7, 1000)).astype(np.float32)
    w = rng.uniform(0.5, 2, 1000)
    hi = np.quantile(V, 0.9, axis=1)
    got = row_histograms(V, w, 10, np.zeros(7), hi)
    for i in range(7):
        h, _ = np.histogram(np.minimum(V[i].astype(float), hi[i] * (1 - 1e-12)), bins=10, range=(0, hi[i]), weights=w)
        np.testing.assert_allclose(got[i], h / h.sum(), rtol=1e-12)


def _numpy_counts(values, weights, bins, lo, hi):
    """The bin counts of row_histograms written with numpy's passes: scale, clip, truncate, weighted bincount."""
    x = np.subtract(values, lo[:, None], dtype=np.float64) * (bins / (hi - lo))[:, None]
    idx = np.clip(x, 0, bins - 1).astype(np.intp)
    return np.array([np.bincount(r, weights=weights, minlength=bins) for r in idx], dtype=float)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("S", [6, 8, 21])
def test_row_histograms_count_bit_for_bit_as_numpy(dtype, signed, S):
    """The compiled loop against numpy's passes: values on the edges, below and above the range, strided rows,
    weighted and not, fewer rows than the loop adds at once, as many, and groups of them with rows left over; equal
    bit for bit (the counts, hence the normalised rows)."""
    from owks_cli.core.histogram import row_histograms

    rng = np.random.default_rng(7)
    n, bins = 3001, 7
    V = (rng.random((S, n)) * 4 - (2 if signed else 0)).astype(dtype)
    lo = rng.uniform(-1.5, -0.5, S) if signed else np.zeros(S)
    hi = rng.uniform(1.0, 1.8, S)
    V[:, :50] = (lo + (hi - lo) * rng.integers(0, bins + 1, (50, 1)) / bins).T  # exactly on edges
    w = rng.uniform(0.1, 3.0, n)
    for values in (V, np.asfortranarray(V), V[:, ::-1]):
        for weights in (w, None):
            counts = _numpy_counts(values, weights, bins, lo, hi)
            np.testing.assert_array_equal(row_histograms(values, weights, bins, lo, hi),
                                          counts / counts.sum(axis=1, keepdims=True))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_row_histograms_over_several_ranges_a_row_are_the_one_range_histograms_bit_for_bit(dtype):
    """(S, R) ranges, one pass (the class fitness's reference over every pair's range): each of the R histograms equals
    row_histograms over that range alone, for values on the edges, below and above, signed ranges, weighted or not."""
    from owks_cli.core.histogram import row_histograms

    rng = np.random.default_rng(11)
    S, n, bins, R = 5, 2003, 6, 4
    V = (rng.random((S, n)) * 4 - 1).astype(dtype)
    lo = rng.uniform(-1.5, 0.5, (S, R))
    hi = lo + rng.uniform(0.5, 3.0, (S, R))
    V[:, :R * (bins + 1)] = (lo[:, :, None] + (hi - lo)[:, :, None] * np.arange(bins + 1) / bins).reshape(S, -1)
    w = rng.uniform(0.1, 3.0, n)
    for weights in (w, None):
        got = row_histograms(V, weights, bins, lo, hi)
        assert got.shape == (S, R, bins)
        for q in range(R):
            np.testing.assert_array_equal(got[:, q], row_histograms(V, weights, bins, lo[:, q], hi[:, q]))
    V[2, 5] = np.nan
    with pytest.raises(ParameterError, match=f"values: expected finite values and ranges, {R} NaN of {S * R * n}"):
        row_histograms(V, w, bins, lo, hi)
    with pytest.raises(ParameterError, match="hi: expected shape"):
        row_histograms(V, w, bins, lo, hi[:, :2])
    with pytest.raises(ParameterError, match="lo: expected shape"):
        row_histograms(V, w, bins, lo[None], hi[None])


def test_a_row_histogram_depends_on_its_row_alone():
    """The lockstep swarm's runs share a call: a row's bins must not change with its neighbours or its place (rows
    of 9.6k values: np.add.reduceat over the flattened rows once summed the bins of 5 of these 100 rows differently by
    their offsets)."""
    from owks_cli.core.histogram import row_histograms

    rng = np.random.default_rng(7)
    S = 100
    V = rng.random((S, 9612)).astype(np.float32)
    w = rng.uniform(0.1, 2, 9612)
    hi = rng.uniform(0.05, 1.0, S)
    stacked = row_histograms(V, w, 10, np.zeros(S), hi)
    flipped = row_histograms(V[::-1], w, 10, np.zeros(S), hi[::-1])
    for s in range(S):
        np.testing.assert_array_equal(row_histograms(V[s:s + 1], w, 10, np.zeros(1), hi[s:s + 1])[0], stacked[s])
        np.testing.assert_array_equal(flipped[S - 1 - s], stacked[s])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=6).filter(any), st.sampled_from([0.51, 0.9, 0.99, 1.0]),
       st.integers(0, 10_000), st.sampled_from([np.float32, np.float64]), st.booleans())
def test_shared_row_ranges_are_numpy_quantiles_of_the_pooled_rows(sizes, q, seed, dtype, skewed):
    from owks_cli.core.histogram import RANGE_ROWS, shared_ranges, shared_row_ranges

    rng = np.random.default_rng(seed)
    S = RANGE_ROWS + 5  # two passes, the second one short
    parts = [(rng.random((S, n)) * 4).astype(dtype) for n in sizes]
    if skewed:  # one part holds the whole top of every row
        parts[int(np.argmax(sizes))] += 10
    for p in parts:  # signed rows (both ends pooled), ties, a constant-but-for-one row
        p[3] -= 2.0
        p[7] = np.round(p[7])
        p[9] = 1.0
    parts[int(np.argmax(sizes))][9, 0] = 2.0
    pooled = np.concatenate(parts, axis=1).astype(float)  # independent truth: numpy's quantile of all values
    want_hi = np.quantile(pooled, q, axis=1)
    want_lo = np.where(pooled.min(axis=1) < 0, np.quantile(pooled, 1 - q, axis=1), 0.0)
    if not np.all(want_hi > want_lo):  # e.g. row 9's quantile at its constant: an empty range is refused
        with pytest.raises(ParameterError, match="is empty"):
            shared_row_ranges(parts, q)
        return
    lo, hi = shared_row_ranges(parts, q)
    np.testing.assert_array_equal(hi, want_hi)
    np.testing.assert_array_equal(lo, want_lo)
    lo_c, hi_c = shared_ranges([p.T for p in parts], q)  # the column layout gives the same
    np.testing.assert_array_equal(hi_c, hi)
    np.testing.assert_array_equal(lo_c, lo)


@pytest.mark.slow  # a fresh process compiling numba's loops
def test_row_histograms_work_where_numba_cannot_cache(tmp_path):
    """Where numba finds no folder to cache the compiled loop in (a read-only installation and home folder), the
    loop is compiled in the process instead of failing."""
    import os
    import subprocess
    import sys

    (tmp_path / "nowhere.py").write_text("class Never:\n    @classmethod\n    def from_function(cls, func, path):\n"
                                         "        return None\n")
    code = ("import numpy as np; from owks_cli.core.histogram import row_histograms; "
            "print(row_histograms(np.array([[0.1, 0.6, 0.9]]), None, 2, np.zeros(1), np.ones(1)).tolist())")
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="nowhere.Never",
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str([[1 / 3, 2 / 3]])


def test_row_histograms_refuse_nan_and_mismatched_shapes():
    """The compiled loop indexes without bounds checks: shapes are checked before it runs, and a NaN value (which
    numpy's bincount refuses, and which has no bin) is an error naming how many there were."""
    from owks_cli.core.histogram import row_histograms

    V = np.random.default_rng(1).random((3, 50))
    ok = (V, np.ones(50), 4, np.zeros(3), np.ones(3))
    row_histograms(*ok)
    V[1, 7] = V[2, 9] = np.nan
    with pytest.raises(ParameterError, match="values: expected finite values and ranges, 2 NaN of 150"):
        row_histograms(V, *ok[1:])
    for bad, match in (({1: np.ones(49)}, "weights: expected shape"), ({3: np.zeros(2)}, "lo: expected shape"),
                       ({4: np.ones(4)}, "hi: expected shape"), ({0: V[0]}, "values: expected a 2-D array"),
                       ({2: 0}, "bins: expected an integer")):
        args = list(ok)
        for i, v in bad.items():
            args[i] = v
        with pytest.raises(ParameterError, match=match):
            row_histograms(*args)
    # +-inf go to the end bins, as numpy's clip put them
    W = np.array([[-np.inf, 0.2, np.inf, 0.9]])
    np.testing.assert_array_equal(row_histograms(W, None, 2, np.zeros(1), np.ones(1)), [[0.5, 0.5]])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("q", [0.51, 0.9, 0.99, 1.0])
def test_pooled_quantile_with_a_whole_second_set_is_numpys_quantile_bit_for_bit(dtype, q):
    """The first set by its tail, the second whole: np.quantile of both pooled, with ties (rounded values), a second set
    that holds most of the top, or none of it, and rows of one value."""
    rng = np.random.default_rng(int(q * 100))
    S, na, nb = 9, 700, 1300
    A = rng.random((S, na)).astype(dtype)
    B = rng.random((S, nb)).astype(dtype)
    B[1] += 1  # the second set holds the whole top
    B[2] -= 1  # none of it
    A[3], B[3] = np.round(A[3] * 4) / 4, np.round(B[3] * 4) / 4  # ties
    A[4], B[4] = 0.5, 0.5
    t = tail_length(na + nb, q)
    got = pooled_quantile_with(top_values(A, t, axis=1), na, B, q)
    np.testing.assert_array_equal(got, np.quantile(np.concatenate([A, B], axis=1).astype(float), q, axis=1))
    with pytest.raises(ParameterError, match="tops: need the"):
        pooled_quantile_with(top_values(A, 1, axis=1), na, B, 0.9)
