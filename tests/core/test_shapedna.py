"""ShapeDNA against the sphere's analytic spectrum, its three forms by hand, and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.shapedna import shape_dna
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import ParameterError

from conftest import icosphere, random_rotation


def unit_area_spectrum(V, F, k=20):
    Vn, _, _ = normalize_unit_area(V, F)
    L, M = cotangent_laplacian(Vn, F)
    return eigenpairs(L, M, k=k).evals


def test_unit_sphere_gives_the_analytic_spectrum():
    # Unit area: R^2 = 1 / (4 pi), lambda_l = l (l + 1) 4 pi with multiplicity 2l + 1.
    V, F = icosphere(4)
    dna = shape_dna(unit_area_spectrum(V, F), 15, "raw")
    exact = np.repeat([2.0, 6.0, 12.0], [3, 5, 7]) * 4 * np.pi
    np.testing.assert_allclose(dna, exact, rtol=0.02)


def test_forms_by_hand():
    evals = np.array([0.0, 2.0, 6.0, 12.0])
    np.testing.assert_allclose(shape_dna(evals, 3, "raw"), [2, 6, 12])
    np.testing.assert_allclose(shape_dna(evals, 3, "scaled"), [2, 3, 4])
    np.testing.assert_allclose(shape_dna(evals, 2, "log"), np.log([2, 6]))
    # lambda_i / i = 2, 3, 4: less their median over the n kept
    np.testing.assert_allclose(shape_dna(evals, 3, "weyl"), np.log([2 / 3, 1, 4 / 3]))
    np.testing.assert_allclose(shape_dna(evals, 2, "weyl"), [-0.5 * np.log(1.5), 0.5 * np.log(1.5)])
    np.testing.assert_allclose(shape_dna(evals, 1, "weyl"), [0.0])


def test_the_weyl_form_needs_no_unit_area():
    V, F = icosphere(3)
    L, M = cotangent_laplacian(V * np.array([1.0, 0.8, 0.6]), F)  # an ellipsoid of area ~ 9.3, not normalised
    raw = eigenpairs(L, M, k=30).evals
    np.testing.assert_allclose(shape_dna(raw * 7.3, 20, "weyl"), shape_dna(raw, 20, "weyl"), atol=1e-12)
    # the unit-area sphere's analytic spectrum, 4 pi l (l + 1) with multiplicity 2l + 1, at any radius
    exact = np.repeat([2.0, 6.0, 12.0, 20.0], [3, 5, 7, 9]) * 4 * np.pi
    offset = np.log(exact / np.arange(1, 25))
    sphere = unit_area_spectrum(*icosphere(4), k=25) * 3.0
    np.testing.assert_allclose(shape_dna(sphere, 24, "weyl"), offset - np.median(offset), atol=0.03)


def test_invariant_under_rigid_motion_and_vertex_order():
    V, F = icosphere(3)
    V = V * np.array([1.0, 0.8, 0.6])  # an ellipsoid: no symmetry to hide a mistake
    rng = np.random.default_rng(4)
    perm = rng.permutation(len(V))
    inv = np.argsort(perm)
    moved = (V @ random_rotation(rng).T + [3.0, -1.0, 2.0])[perm]
    a = shape_dna(unit_area_spectrum(V, F), 19)
    b = shape_dna(unit_area_spectrum(moved, inv[F]), 19)
    np.testing.assert_allclose(a, b, rtol=1e-7)


@pytest.mark.parametrize("n, form, match", [(4, "scaled", "n: expected"), (0, "raw", "n: expected"),
                                            (2, "sqrt", "form: expected")])
def test_errors(n, form, match):
    with pytest.raises(ParameterError, match=match):
        shape_dna(np.array([0.0, 2.0, 6.0, 12.0]), n, form)
