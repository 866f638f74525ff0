import numpy as np
import pytest
import scipy.sparse as sp

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.spectral.checks import quality
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import NumericalError, ParameterError

from conftest import icosphere, random_rotation


def operator(V, F):
    Vn, _, _ = normalize_unit_area(V, F)
    return cotangent_laplacian(Vn, F)


def square_grid(n):
    """Unit square [0,1]^2 in the plane z=0, n x n vertices, right triangles."""
    x = np.linspace(0, 1, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


@pytest.fixture(scope="module")
def sphere_pairs():
    V, F = icosphere(4)
    L, m = operator(V, F)
    return V, F, L, m, eigenpairs(L, m, k=36)


def test_sphere_spectrum_and_multiplicities(sphere_pairs):
    # Unit-area sphere: radius^2 = 1/(4 pi), eigenvalues 4 pi l (l + 1) with multiplicity 2l + 1.
    *_, res = sphere_pairs
    expected = np.concatenate([np.full(2 * l + 1, 4 * np.pi * l * (l + 1)) for l in range(6)])
    assert res.evals[0] == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(res.evals[1:], expected[1:36], rtol=1.5e-2)
    # Within a multiplet the discrete eigenvalues agree far better than with the continuum.
    for l in range(1, 5):
        block = res.evals[l * l : (l + 1) ** 2]
        assert np.ptp(block) / block.mean() < 3e-3


def test_neumann_square_spectrum():
    # Unit square with free boundary: pi^2 (i^2 + j^2), i, j >= 0.
    V, F = square_grid(41)
    L, m = operator(V, F)
    res = eigenpairs(L, m, k=10)
    expected = np.sort([np.pi ** 2 * (i * i + j * j) for i in range(5) for j in range(5)])[:10]
    np.testing.assert_allclose(res.evals[1:], expected[1:], rtol=1e-2)


def test_m_orthonormal_sorted_signs(sphere_pairs):
    *_, L, m, res = sphere_pairs
    G = res.evecs.T @ (res.evecs * m[:, None])
    np.testing.assert_allclose(G, np.eye(G.shape[0]), atol=1e-10)
    assert np.all(np.diff(res.evals) >= 0)
    idx = np.argmax(np.abs(res.evecs), axis=0)
    assert np.all(res.evecs[idx, np.arange(res.evecs.shape[1])] > 0)
    r, o = quality(L, m, res.evals, res.evecs)
    assert r == res.residual and r < 1e-8 and o < 1e-10


def test_spectrum_invariant_under_rigid_motion_scaling_and_reordering(sphere_pairs):
    V, F, _, _, res = sphere_pairs
    rng = np.random.default_rng(3)
    # Deform the sphere so that the spectrum has no multiplicities worth worrying about.
    W = V * (1 + 0.2 * V[:, [0]] ** 2 + 0.1 * V[:, [1]])
    base = eigenpairs(*operator(W, F), k=20).evals
    moved = 2.5 * W @ random_rotation(rng).T + np.array([1.0, 2.0, 3.0])
    perm = rng.permutation(len(W))
    inv = np.argsort(perm)
    moved, Fp = moved[perm], inv[F]
    other = eigenpairs(*operator(moved, Fp), k=20)
    np.testing.assert_allclose(other.evals, base, rtol=1e-9, atol=1e-9)


def test_deterministic(sphere_pairs):
    *_, L, m, res = sphere_pairs
    again = eigenpairs(L, m, k=36)
    np.testing.assert_array_equal(again.evals, res.evals)
    np.testing.assert_array_equal(again.evecs, res.evecs)


def test_k_clamped_on_tiny_mesh():
    V, F = icosphere(0)  # 12 vertices
    res = eigenpairs(*operator(V, F), k=300)
    assert res.evals.shape == (11,) and res.evecs.shape == (12, 11)


def test_tolerance_failure_raises(sphere_pairs):
    *_, L, m, _ = sphere_pairs
    with pytest.raises(NumericalError, match="tolerance"):
        eigenpairs(L, m, k=10, tol=1e-30)


def test_bad_arguments(sphere_pairs):
    *_, L, m, _ = sphere_pairs
    with pytest.raises(ParameterError, match="k"):
        eigenpairs(L, m, k=0)
    with pytest.raises(ParameterError, match="solver"):
        eigenpairs(L, m, k=5, solver="magic")
    with pytest.raises(ParameterError, match="3 vertices"):
        eigenpairs(sp.eye(2).tocsc(), np.ones(2), k=1)


def test_auto_uses_fast_and_falls_back_to_reference(sphere_pairs, monkeypatch):
    from owks_cli.core.spectral import eigen

    *_, L, m, res = sphere_pairs
    auto = eigenpairs(L, m, k=36, solver="auto")
    assert auto.solver in ("fast (superlu)", "fast (cholmod)")
    np.testing.assert_allclose(auto.evals, res.evals, rtol=1e-9, atol=1e-9)

    def refuses(*args, **kwargs):
        raise NumericalError("cannot certify")

    monkeypatch.setitem(eigen.SOLVERS, "fast", refuses)
    fell_back = eigenpairs(L, m, k=36, solver="auto")
    assert fell_back.solver == "reference (fast: cannot certify)"
    np.testing.assert_array_equal(fell_back.evals, res.evals)


def test_canonicalize_by_hand():
    """Ascending pairs; each column flipped so that its largest-magnitude entry, the first one on ties, is positive."""
    from owks_cli.core.spectral.eigen import canonicalize

    evecs = np.array([[0.5, -0.5, 0.0, 0.2],
                      [-0.5, 0.5, 0.0, -0.9],
                      [0.1, 0.1, 0.0, 0.3]])
    evals = np.array([1.0, 2.0, 3.0, 0.5])
    got_vals, got = canonicalize(evals, evecs)
    np.testing.assert_array_equal(got_vals, [0.5, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(got, [[-0.2, 0.5, 0.5, 0.0], [0.9, -0.5, -0.5, 0.0], [-0.3, 0.1, -0.1, 0.0]])
    assert evecs[0, 1] == -0.5  # the input is not modified
    _, same = canonicalize(evals[:3], evecs[:, :3])  # already ascending: the plain-copy path
    np.testing.assert_array_equal(same, [[0.5, 0.5, 0.0], [-0.5, -0.5, 0.0], [0.1, -0.1, 0.0]])
    own = evecs[:, :3].copy()
    _, flipped = canonicalize(evals[:3], own, copy=False)  # a solver's own array: flipped in place
    assert flipped is own and np.array_equal(own, same)


def test_float32_orthogonality_bound_holds_for_rounded_eigenvectors():
    """The bound stored for float32 eigenvectors (eigen.h5's info) against the Gram matrix of the rounded values,
    measured in float64: M-orthonormal columns of uneven magnitude, some entries far below float32's normal range."""
    from owks_cli.core.spectral.checks import float32_orthogonality_bound, orthogonality

    rng = np.random.default_rng(11)
    n, k = 4000, 60
    mass = rng.uniform(0.2, 2.0, n)
    mass /= mass.sum()
    X = rng.standard_normal((n, k)) * np.geomspace(1.0, 1e-45, n)[:, None] ** rng.uniform(0, 1, (n, 1))
    Q, _ = np.linalg.qr(np.sqrt(mass)[:, None] * X)
    phi = Q / np.sqrt(mass)[:, None]
    bound = float32_orthogonality_bound(orthogonality(phi, mass), n)
    measured = orthogonality(phi.astype(np.float32), mass)
    assert measured <= bound < 2e-7
    assert measured > 0  # the rounding shows: the bound is not vacuous against an exact copy
