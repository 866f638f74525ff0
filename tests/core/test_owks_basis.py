import numpy as np
import pytest

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.owks_basis import COLUMNS, PROJECTION_BOUND, OwksBasis, _error
from owks_cli.core.signatures.wks import Spectrum, _weights
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import NumericalError, ParameterError

from conftest import icosphere


def _random_spectrum(rng, n=400, K=60, dtype=np.float64):
    evals = np.concatenate([[0.0], np.sort(rng.uniform(1.0, 400.0, K))])
    evecs = rng.standard_normal((n, K + 1))
    mass = rng.uniform(0.5, 1.5, n) / n
    return Spectrum.from_eigen(evals, evecs, mass, 100, dtype)


@pytest.fixture(scope="module")
def bumpy_sphere():
    V, F = icosphere(4)
    V = V * (1 + 0.2 * V[:, [0]] ** 2 + 0.1 * np.sin(3 * V[:, [1]]))
    Vn, _, _ = normalize_unit_area(V, F)
    L, m = cotangent_laplacian(Vn, F)
    r = eigenpairs(L, m, k=200)
    return Spectrum.from_eigen(r.evals, r.evecs, m, 100, np.float32)


@pytest.mark.parametrize("seed", range(4))
def test_rows_stay_within_the_bound_of_the_exact_product(seed):
    rng = np.random.default_rng(seed)
    s = _random_spectrum(rng)
    b = OwksBasis.from_spectrum(s, (1.0, 30.0))
    for alphas in (np.array([1.0, 30.0]), rng.uniform(1, 30, 9), np.geomspace(1, 30, 300)):
        rows = b.owks_rows(alphas)
        assert rows.dtype == np.float32 and rows.shape == (len(alphas), s.phi2.shape[0])
        exact = s.owks(alphas).T  # float64 phi^2 @ float64 weights
        # the projection's bound, plus the float32 rounding of the result (half a unit in the last place)
        assert np.all(np.abs(rows - exact) <= PROJECTION_BOUND * (1 + 1e-6) + 2.0 ** -24 * np.abs(exact))


def test_a_row_depends_on_its_own_coefficients_only():
    # What the discriminative fitness's blocks of rows rely on: any subset of columns gives the same rows, bit for bit.
    from owks_cli.core.optimize.fitness import _blocks

    b = OwksBasis.from_spectrum(_random_spectrum(np.random.default_rng(7), n=3000), (1.0, 30.0))
    for S in (1, 2, 31, 33, 64, 65, 100):
        C = b.coefficients(np.geomspace(1.0, 30.0, S))
        full = b.rows(C)
        blocks = _blocks(S)
        assert [x for blk in blocks for x in range(S)[blk]] == list(range(S))
        assert S == 1 or min(blk.stop - blk.start for blk in blocks) >= 2
        for blk in blocks:
            np.testing.assert_array_equal(b.rows(C[:, blk]), full[blk])
        np.testing.assert_array_equal(b.rows(C[:, S // 2:S // 2 + 1]), full[S // 2:S // 2 + 1])


@pytest.mark.parametrize("n", [COLUMNS - 1, COLUMNS, COLUMNS + 1, 3 * COLUMNS + 7])
def test_rows_by_vertex_chunks_are_the_one_product_rounded(n):
    """rows() multiplies COLUMNS vertices at a time: each value is still one dot product over the rank, so the rows
    equal the whole product rounded to float32, bit for bit, at every chunk boundary."""
    b = OwksBasis.from_spectrum(_random_spectrum(np.random.default_rng(n), n=n), (1.0, 30.0))
    for S in (1, 7, 100):
        C = b.coefficients(np.geomspace(1.0, 30.0, S))
        np.testing.assert_array_equal(b.rows(C), (C.T @ b.Bt).astype(np.float32))
        np.testing.assert_array_equal(b.rows(np.asfortranarray(C)), (C.T @ b.Bt).astype(np.float32))


def test_the_bound_holds_the_projections_true_error(bumpy_sphere):
    s = bumpy_sphere
    b = OwksBasis.from_spectrum(s, (1.0, 30.0))
    alphas = np.random.default_rng(0).uniform(1, 30, 50)
    W = _weights(s.log_E, s.e1, alphas * s.delta)
    DW = W * b.colmax[:, None]
    projected = (b.U @ (b.U.T @ DW)) / b.colmax[:, None]
    phi2 = s.phi2.astype(float)
    true_error = np.abs(phi2 @ (W - projected)).max(axis=0)
    assert np.all(true_error <= _error(b.U, DW))
    assert np.all(_error(b.U, DW) <= PROJECTION_BOUND)


def test_a_real_spectrum_needs_a_small_rank(bumpy_sphere):
    b = OwksBasis.from_spectrum(bumpy_sphere, (1.0, 30.0))
    K = bumpy_sphere.phi2.shape[1]
    assert b.rank <= K // 5  # 199 eigenvalues: the memory and the product shrink 5x or more
    assert b.Bt.shape == (b.rank, b.n) and b.n == bumpy_sphere.phi2.shape[0]


@pytest.mark.parametrize("span", [(1.0, 30.0), (3.0, 12.0), (7.0, 7.0)])
def test_the_rank_is_the_smallest_that_meets_the_bound(bumpy_sphere, span):
    """Ranks whose singular values rule them out are skipped: the one chosen is still the first of all that passes."""
    from owks_cli.core.signatures.owks_basis import GRID, RANK_MARGIN

    b = OwksBasis.from_spectrum(bumpy_sphere, span)
    s = bumpy_sphere
    colmax = np.maximum(s.phi2.max(axis=0).astype(float), np.finfo(float).tiny)
    grid = np.geomspace(*span, GRID)
    fit = _weights(s.log_E, s.e1, grid * s.delta) * colmax[:, None]
    check = np.hstack([fit, _weights(s.log_E, s.e1, np.sqrt(grid[1:] * grid[:-1]) * s.delta) * colmax[:, None]])
    U = np.linalg.svd(fit, full_matrices=False)[0]
    passing = [r for r in range(1, U.shape[1] + 1) if _error(U[:, :r], check).max() <= PROJECTION_BOUND / RANK_MARGIN]
    assert b.rank == passing[0]


def test_the_rank_follows_the_range(bumpy_sphere):
    narrow = OwksBasis.from_spectrum(bumpy_sphere, (7.0, 7.0))
    wide = OwksBasis.from_spectrum(bumpy_sphere, (1.0, 30.0))
    assert narrow.rank == 1 < wide.rank  # one alpha: its own weight vector spans it
    np.testing.assert_allclose(narrow.owks_rows([7.0]), bumpy_sphere.owks([7.0]).T, rtol=0, atol=2e-7)


def test_an_alpha_outside_the_range_is_refused_not_approximated(bumpy_sphere):
    b = OwksBasis.from_spectrum(bumpy_sphere, (10.0, 30.0))
    b.owks_rows([10.0, 30.0])
    with pytest.raises(NumericalError, match=r"alpha = 1: the OWKS basis fitted to alpha in \[10, 30\]"):
        b.owks_rows([20.0, 1.0])


def test_a_short_spectrum_is_projected_exactly():
    rng = np.random.default_rng(5)
    s = _random_spectrum(rng, n=50, K=6)
    b = OwksBasis.from_spectrum(s, (1.0, 30.0))
    assert b.rank <= 6
    alphas = np.linspace(1, 30, 11)
    np.testing.assert_allclose(b.owks_rows(alphas), s.owks(alphas).T, rtol=1e-6, atol=0)


@pytest.mark.parametrize("span", [(0.0, 5.0), (5.0, 1.0), (np.nan, 2.0), "ab", (1.0,)])
def test_bad_ranges(span):
    s = _random_spectrum(np.random.default_rng(0), n=30, K=5)
    with pytest.raises(ParameterError, match="alpha_range"):
        OwksBasis.from_spectrum(s, span)


def test_bad_alphas():
    b = OwksBasis.from_spectrum(_random_spectrum(np.random.default_rng(0), n=30, K=5), (1.0, 30.0))
    with pytest.raises(ParameterError, match="alpha"):
        b.owks_rows([np.nan])
