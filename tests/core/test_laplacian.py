import numpy as np
import pytest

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
