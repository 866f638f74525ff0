"""GPS: the embedding's definition and identities, sign/eigenspace invariance, mass-weighted pair sampling."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.histogram import weighted_histogram
from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.gps import gps_embedding, gps_pair_distances
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import ParameterError


@pytest.fixture(scope="module")
def sphere_spectrum(sphere3):
    Vn, _, _ = normalize_unit_area(*sphere3)
    L, mass = cotangent_laplacian(Vn, sphere3[1])
    r = eigenpairs(L, mass, 49)  # l <= 6 exactly: no eigenspace cut by the truncation
    return r.evals, r.evecs, mass


def test_embedding_by_hand():
    evecs = np.arange(12.0).reshape(4, 3)
    emb = gps_embedding(np.array([1e-13, 4.0, 9.0]), evecs)
    np.testing.assert_allclose(emb, evecs[:, 1:] / [2.0, 3.0])
    np.testing.assert_allclose(gps_embedding(np.array([0.0, 4.0, 9.0]), evecs, n_components=1), evecs[:, 1:2] / 2.0)
    # More components than there are is clamped, as eigenpairs clamps k.
    assert gps_embedding(np.array([0.0, 4.0, 9.0]), evecs, n_components=50).shape == (4, 2)


def test_embedding_identities(sphere_spectrum):
    evals, evecs, mass = sphere_spectrum
    emb = gps_embedding(evals, evecs)
    # Every phi_i (i >= 1) is M-orthogonal to the constant: the area-weighted centroid is the origin.
    np.testing.assert_allclose(mass @ emb, 0.0, atol=1e-10)
    # Area-weighted squared norm = sum_i 1 / E_i (M-orthonormality): the trace of the Green's function.
    assert mass @ (emb**2).sum(axis=1) == pytest.approx(np.sum(1.0 / evals[1:]), rel=1e-10)


def test_distances_ignore_signs_and_eigenspace_bases(sphere_spectrum):
    evals, evecs, mass = sphere_spectrum
    rng = np.random.default_rng(5)
    flipped = evecs * rng.choice([-1.0, 1.0], size=evecs.shape[1])
    rotated = evecs.copy()
    # l = 1 and l = 2 stay exactly degenerate on the icosphere (higher l split): rotate each whole.
    for block in (slice(1, 4), slice(4, 9)):
        assert np.ptp(evals[block]) < 1e-9 * evals[block].mean()
        size = block.stop - block.start
        rotated[:, block] = evecs[:, block] @ np.linalg.qr(rng.standard_normal((size, size)))[0]
    ref = gps_pair_distances(gps_embedding(evals, evecs), mass, n_pairs=5000, seed=1)
    for other in (flipped, rotated):
        got = gps_pair_distances(gps_embedding(evals, other), mass, n_pairs=5000, seed=1)
        np.testing.assert_allclose(got, ref, rtol=1e-9)


def test_sampling_follows_mass():
    emb = np.array([[0.0], [1.0], [3.0]])
    mass = np.array([0.5, 0.5, 1e-9])  # pairs are almost surely {0, 1}: distance 1
    d = gps_pair_distances(emb, mass, n_pairs=2000, seed=0)
    assert np.all(d > 0)  # self-pairs discarded
    assert np.mean(d == 1.0) > 0.999
    h = weighted_histogram(d, None, bins=4, range_=(0.0, 4.0))
    assert h[1] > 0.999 and h.sum() == pytest.approx(1.0)


def test_histogram_is_seeded(sphere_spectrum):
    evals, evecs, mass = sphere_spectrum
    emb = gps_embedding(evals, evecs)
    def hist(seed):
        return weighted_histogram(gps_pair_distances(emb, mass, n_pairs=3000, seed=seed), None, range_=(0.0, 0.5))

    a = hist(7)
    np.testing.assert_array_equal(a, hist(7))
    assert not np.array_equal(a, hist(8))
    assert a.shape == (10,) and a.sum() == pytest.approx(1.0)


def test_argument_checks():
    emb, mass = np.zeros((3, 2)), np.ones(3)
    with pytest.raises(ParameterError, match="mass"):
        gps_pair_distances(emb, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ParameterError, match="mass"):
        gps_pair_distances(emb, np.ones(4))
    with pytest.raises(ParameterError, match="n_pairs"):
        gps_pair_distances(emb, mass, n_pairs=0)
    with pytest.raises(ParameterError, match="n_components"):
        gps_embedding(np.array([0.0, 4.0, 9.0]), np.ones((4, 3)), n_components=0)
