import numpy as np
import pytest
import scipy.sparse as sp

from owks_cli.core.mesh.laplacian import cotangent_laplacian, face_areas, normalize_unit_area
from owks_cli.errors import ParameterError

from conftest import random_rotation


def test_unit_area_and_centroid(sphere3):
    V, F = sphere3
    rng = np.random.default_rng(1)
    W = 3.7 * V @ random_rotation(rng).T + np.array([5.0, -2.0, 1.0])
    Vn, centroid, scale = normalize_unit_area(W, F)
    A = face_areas(Vn, F)
    assert A.sum() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose((A[:, None] * Vn[F].mean(1)).sum(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(centroid, [5.0, -2.0, 1.0], atol=1e-2)  # sphere: centroid = centre
    assert scale == pytest.approx(1 / np.sqrt(face_areas(W, F).sum()))


def test_stiffness_symmetric_psd_zero_rows_and_mass(sphere3):
    V, F = sphere3
    Vn, _, _ = normalize_unit_area(V, F)
    L, m = cotangent_laplacian(Vn, F)
    assert abs(L - L.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-10)
    assert np.all(L.diagonal() > 0)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((len(Vn), 5))
    assert np.all(np.einsum("ij,ij->j", X, L @ X) >= -1e-10)
    assert np.all(m > 0) and m.sum() == pytest.approx(1.0, rel=1e-12)


def test_rejects_bad_arguments(sphere3):
    V, F = sphere3
    with pytest.raises(ParameterError, match="V"):
        normalize_unit_area(V[:, :2], F)
    with pytest.raises(ParameterError, match="mass"):
        cotangent_laplacian(V, F, mass="full")
    with pytest.raises(ParameterError, match="total area"):
        normalize_unit_area(np.zeros_like(V), F)


def test_face_areas_by_hand_and_as_numpys_cross_product_bit_for_bit():
    V = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    F = np.array([[0, 1, 2], [0, 3, 4], [2, 1, 0]])  # a 3-4-5 right triangle, a collinear one, the first reversed
    np.testing.assert_array_equal(face_areas(V, F), [6.0, 0.0, 6.0])
    rng = np.random.default_rng(0)
    V = rng.standard_normal((500, 3)) * 10.0 ** rng.integers(-3, 3, (500, 1))
    F = rng.integers(0, 500, (2000, 3))
    want = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    np.testing.assert_array_equal(face_areas(V, F), want)


def test_a_sphere_scaled_to_the_edge_of_the_float_range_has_the_unit_area_spectrum():
    """Scale invariance at 1e-160 and 1e+150, where the raw area under- or overflows (issue 38, section 6)."""
    from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
    from owks_cli.core.mesh.validate import clean_mesh
    from owks_cli.core.spectral.eigen import eigenpairs

    from conftest import icosphere

    V, F = icosphere(2)
    ref = eigenpairs(*cotangent_laplacian(normalize_unit_area(V, F)[0], F), k=12).evals
    for factor in (1e-160, 1e150):
        mesh = clean_mesh("scaled.off", V * factor, [F])
        assert not mesh.repairs, mesh.repairs  # no face taken for degenerate
        Vn, centroid, scale = normalize_unit_area(mesh.V, mesh.F)
        np.testing.assert_allclose(eigenpairs(*cotangent_laplacian(Vn, mesh.F), k=12).evals, ref, rtol=1e-9,
                                   atol=1e-9)
        assert np.isclose(scale * factor, normalize_unit_area(V, F)[2], rtol=1e-12)


def _smallest_eigenvalue(L, m) -> float:
    import scipy.linalg as sla

    return float(sla.eigh(L.toarray(), np.diag(m), eigvals_only=True)[0])


def test_the_robust_laplacian_is_the_cotangent_one_on_a_delaunay_mesh():
    from owks_cli.core.mesh.laplacian import laplacian

    from conftest import icosphere

    V, F = icosphere(2)  # near-equilateral triangles: every edge is locally Delaunay
    L_cot, m_cot = laplacian(V, F, "cotangent", mass="barycentric")
    L_rob, m_rob = laplacian(V, F, "robust")
    scale = abs(L_cot).max()
    assert abs(L_rob - L_cot).max() <= 1e-4 * scale  # the mollification lengthens every edge by 1e-5 of the mean
    np.testing.assert_allclose(m_rob, m_cot, rtol=1e-4)


def _fan_with_a_fin():
    """A flat fan of 6 triangles and a fin: a seventh and eighth triangle on one of its edges (3 faces on an edge: not
    a manifold), with a sliver among them."""
    ring = [(np.cos(t), np.sin(t), 0.0) for t in np.linspace(0, 2 * np.pi, 7)[:-1]]
    V = np.array([(0.0, 0.0, 0.0), *ring, (0.5, 0.0, 0.8), (0.5, 1e-4, -0.8)])
    F = np.array([(0, i, i % 6 + 1) for i in range(1, 7)] + [(0, 1, 7), (1, 0, 8)])
    return V, F


def test_the_robust_laplacian_stays_psd_with_a_finite_spectrum_where_cotangent_weights_turn_negative():
    from owks_cli.core.mesh.laplacian import laplacian

    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 2)
    V = np.c_[grid + 0.45 * rng.uniform(-1, 1, grid.shape), 0.05 * rng.standard_normal(len(grid))]
    idx = np.arange(64).reshape(8, 8)
    quads = [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]) for i in range(7) for j in range(7)]
    # split each jittered quad along a random diagonal: many obtuse triangles, some nearly degenerate
    F = np.array([t for a, b, c, d in quads for t in (((a, b, c), (a, c, d)) if rng.random() < 0.5 else
                                                     ((a, b, d), (b, c, d)))])
    negative = []
    for V_, F_ in ((V, F), _fan_with_a_fin()):
        L_cot, _ = laplacian(V_, F_, "cotangent")
        L_rob, m_rob = laplacian(V_, F_, "robust")
        assert (L_rob - sp.diags(L_rob.diagonal())).max() <= 1e-12  # every off-diagonal -w_ij with w_ij >= 0
        assert -1e-9 <= _smallest_eigenvalue(L_rob, m_rob) <= 1e-9  # PSD, the constants its null space
        assert np.all(np.isfinite(L_rob.data)) and np.all(m_rob > 0)
        negative.append((L_cot - sp.diags(L_cot.diagonal())).max() > 0)
    assert negative[0]  # the jittered grid's cotangent weights turn negative somewhere: why the option exists


def test_the_operator_is_refused_by_name():
    from owks_cli.core.mesh.laplacian import laplacian

    V, F = _fan_with_a_fin()
    with pytest.raises(ParameterError, match="operator"):
        laplacian(V, F, "intrinsic")
