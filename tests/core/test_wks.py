"""WKS / OWKS: the unit-mean identity, analytic sigma limits, basis invariance, the paper's energy grid."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.wks import Spectrum, energy_grid, nonzero_spectrum, spectral_basis, wks
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import ParameterError

from conftest import icosphere


def owks(evals, evecs, alpha, n_energies=100):
    return Spectrum.from_eigen(evals, evecs, n_energies=n_energies).owks(alpha)[:, 0]


def unit_spectrum(V, F, k):
    Vn, _, _ = normalize_unit_area(V, F)
    L, mass = cotangent_laplacian(Vn, F)
    r = eigenpairs(L, mass, k)
    return r.evals, r.evecs, mass


def bumpy_sphere(seed=1, level=3):
    """A random star-shaped mesh: the icosphere with every vertex pushed out by up to 15 %."""
    V, F = icosphere(level)
    return V * (1 + 0.15 * np.random.default_rng(seed).random((len(V), 1))), F


@pytest.fixture(scope="module")
def spectra(sphere3):
    # k = 49: the sphere's l <= 6 multiplets exactly, so no eigenspace is cut by the truncation.
    return {"sphere": unit_spectrum(*sphere3, 49), "bumpy": unit_spectrum(*bumpy_sphere(), 80)}


@pytest.mark.parametrize("name", ["sphere", "bumpy"])
@pytest.mark.parametrize("alpha", [0.5, 7.0, 30.0])
def test_area_weighted_mean_is_one_at_every_energy(spectra, name, alpha):
    evals, evecs, mass = spectra[name]
    assert mass.sum() == pytest.approx(1.0, abs=1e-12)
    log_E, phi2 = spectral_basis(evals, evecs)
    energies, delta = energy_grid(log_E)
    W = wks(phi2, log_E, energies, alpha * delta)
    assert W.shape == (len(mass), 100)
    np.testing.assert_allclose(mass @ W, 1.0, atol=1e-9)


def test_one_energy_is_column_zero_and_owks(spectra):
    evals, evecs, _ = spectra["bumpy"]
    log_E, phi2 = spectral_basis(evals, evecs)
    energies, delta = energy_grid(log_E)
    W = wks(phi2, log_E, energies, 7 * delta)
    np.testing.assert_allclose(wks(phi2, log_E, energies[0], 7 * delta)[:, 0], W[:, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(owks(evals, evecs, alpha=7.0), W[:, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(Spectrum.from_eigen(evals, evecs).multiscale(7.0), W, rtol=1e-12, atol=0)


def test_batch_columns_are_single_sigma_calls(spectra):
    evals, evecs, _ = spectra["bumpy"]
    log_E, phi2 = spectral_basis(evals, evecs)
    energies, delta = energy_grid(log_E)
    e1 = energies[0]
    sigmas = np.array([1e-7, 1.0, 7.0, 30.0]) * delta
    batch = wks(phi2, log_E, e1, sigmas)
    assert batch.shape == (len(phi2), 4) and np.all(np.isfinite(batch))
    for j, s in enumerate(sigmas):
        np.testing.assert_allclose(batch[:, j], wks(phi2, log_E, e1, s)[:, 0], rtol=1e-12)


def test_owks_matches_the_formula_written_out(spectra):
    evals, evecs, _ = spectra["bumpy"]
    E = evals[1:]
    e1 = np.log(E[0])
    sigma = 3.0 * (np.log(E[-1]) / 1.02 - e1) / 50
    expected = np.zeros(len(evecs))
    total = 0.0
    for k, lam in enumerate(E):
        g = np.exp(-((e1 - np.log(lam)) ** 2) / (2 * sigma**2))
        expected += evecs[:, k + 1] ** 2 * g
        total += g
    np.testing.assert_allclose(owks(evals, evecs, alpha=3.0, n_energies=50), expected / total, rtol=1e-12)


def test_tiny_sigma_selects_the_nearest_eigenvector_without_nan():
    rng = np.random.default_rng(0)
    log_E = np.log([3.0, 5.0, 11.0, 40.0])
    phi2 = rng.random((7, 4))
    # exp(-(0.5)^2 / (2 * 1e-6^2)) underflows to 0 for every k: only the shifted form survives.
    out = wks(phi2, log_E, np.log(11.0) + 1e-7, 1e-6)[:, 0]
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, phi2[:, 2], rtol=1e-12)
    # Halfway between two log-eigenvalues both weigh the same.
    mid = 0.5 * (np.log(3.0) + np.log(5.0))
    np.testing.assert_allclose(wks(phi2, log_E, mid, 1e-6)[:, 0], 0.5 * (phi2[:, 0] + phi2[:, 1]), rtol=1e-12)


def test_huge_sigma_is_the_plain_average():
    rng = np.random.default_rng(0)
    log_E = np.log([3.0, 5.0, 11.0, 40.0])
    phi2 = rng.random((7, 4))
    np.testing.assert_allclose(wks(phi2, log_E, 1.0, 1e6)[:, 0], phi2.mean(axis=1), rtol=1e-9)


def test_invariant_to_the_basis_of_a_repeated_eigenspace(spectra):
    evals, evecs, _ = spectra["sphere"]
    # l = 1 (columns 1..3) and l = 2 (columns 4..8) are exactly degenerate on the icosphere.
    for block in (slice(1, 4), slice(4, 9)):
        assert np.ptp(evals[block]) < 1e-9 * evals[block].mean()
    rng = np.random.default_rng(3)
    rotated = evecs.copy()
    for block in (slice(1, 4), slice(4, 9)):
        q, _ = np.linalg.qr(rng.standard_normal((block.stop - block.start,) * 2))
        rotated[:, block] = evecs[:, block] @ q
    assert np.abs(rotated[:, 1:9] - evecs[:, 1:9]).max() > 0.1
    log_E, phi2 = spectral_basis(evals, evecs)
    log_E_r, phi2_r = spectral_basis(evals, rotated)
    energies, delta = energy_grid(log_E)
    np.testing.assert_allclose(wks(phi2_r, log_E_r, energies, 7 * delta), wks(phi2, log_E, energies, 7 * delta),
                               atol=1e-8)


def test_energy_grid_by_hand():
    energies, delta = energy_grid(np.array([0.5, 1.0, 2.04]), n_energies=3)
    np.testing.assert_allclose(energies, [0.5, 1.25, 2.0])
    assert delta == pytest.approx(0.5)  # (2.0 - 0.5) / 3, the paper's /M


def test_energy_grid_rejects_a_collapsed_range():
    with pytest.raises(ParameterError, match="unit area"):
        energy_grid(np.array([1.0, 1.01]))


def test_spectral_basis_drops_near_zero_modes():
    evals = np.array([-1e-13, 2e-12, 2.0, 3.0, 7.0])  # two components: two near-zero modes
    evecs = np.arange(15.0).reshape(3, 5)
    log_E, phi2 = spectral_basis(evals, evecs)
    np.testing.assert_allclose(log_E, np.log([2.0, 3.0, 7.0]))
    np.testing.assert_array_equal(phi2, evecs[:, 2:] ** 2)
    assert phi2.flags.c_contiguous and phi2.dtype == np.float64
    np.testing.assert_array_equal(nonzero_spectrum(evals), [False, False, True, True, True])


@pytest.mark.parametrize("evals", [np.array([0.0, 2.0, 3.0, 5.0]), np.array([0.0, 1e-12, 3.0, 5.0])],
                         ids=["one-component", "two-components"])
def test_spectral_basis_in_float32_is_the_float64_square_rounded(evals):
    rng = np.random.default_rng(0)
    evecs = rng.standard_normal((50, 4)).astype(np.float32)
    keep = nonzero_spectrum(evals)
    _, phi2 = spectral_basis(evals, evecs, dtype=np.float32)
    assert phi2.dtype == np.float32 and phi2.flags.c_contiguous
    np.testing.assert_array_equal(phi2, (evecs.astype(np.float64)[:, keep] ** 2).astype(np.float32))
    _, phi2_64 = spectral_basis(evals, evecs)
    np.testing.assert_array_equal(phi2_64, evecs.astype(np.float64)[:, keep] ** 2)
    wide = rng.standard_normal((50, 4))  # float64 eigenvectors: squared in float64, then rounded once
    np.testing.assert_array_equal(spectral_basis(evals, wide, dtype=np.float32)[1],
                                  (wide[:, keep] ** 2).astype(np.float32))


@pytest.mark.parametrize(
    "evals",
    [np.array([0.0, 1e-12, 5.0]), np.array([0.5, 2.0, 3.0]), np.array([-1.0, 2.0, 3.0]), np.array([0.0, 3.0, 2.0])],
    ids=["one-left", "no-lambda0", "negative", "unsorted"],
)
def test_spectral_basis_rejects(evals):
    with pytest.raises(ParameterError):
        spectral_basis(evals, np.ones((4, 3)))


def test_argument_checks():
    log_E, phi2 = np.log([2.0, 3.0]), np.ones((4, 2))
    with pytest.raises(ParameterError, match="sigma"):
        wks(phi2, log_E, 1.0, 0.0)
    with pytest.raises(ParameterError, match="phi2"):
        wks(np.ones((4, 3)), log_E, 1.0, 0.1)
    with pytest.raises(ParameterError, match="evecs"):
        spectral_basis(np.array([0.0, 2.0, 3.0]), np.ones((4, 2)))
    with pytest.raises(ParameterError, match="sigmas"):
        wks(phi2, log_E, 1.0, np.array([0.1, -0.1]))
    with pytest.raises(ParameterError, match="energies"):
        wks(phi2, log_E, np.nan, 0.1)
    with pytest.raises(ParameterError, match="energies, sigmas"):
        wks(phi2, log_E, [1.0, 2.0], [0.1, 0.2, 0.3])
    with pytest.raises(ParameterError, match="alpha"):
        owks(np.array([0.0, 2.0, 3.0]), np.ones((4, 3)), alpha=-1.0)
    with pytest.raises(ParameterError, match="alpha"):
        Spectrum.from_eigen(np.array([0.0, 2.0, 3.0]), np.ones((4, 3))).sigma(np.nan)


def _random_basis(rng, n=400, K=60, dtype=np.float64):
    from owks_cli.core.signatures.wks import Spectrum

    evals = np.concatenate([[0.0], np.sort(rng.uniform(1.0, 400.0, K))])
    evecs = rng.standard_normal((n, K + 1))
    mass = rng.uniform(0.5, 1.5, n) / n
    return Spectrum.from_eigen(evals, evecs, mass, 100, dtype)


def test_float32_owks_flushes_subnormal_weights_without_changing_values():
    rng = np.random.default_rng(1)
    b64 = _random_basis(rng)
    from owks_cli.core.signatures.wks import Spectrum

    b32 = Spectrum(b64.phi2.astype(np.float32), b64.log_E, b64.energies, b64.delta, b64.mass)
    alphas = np.linspace(1, 30, 20)
    got = b32.owks(alphas)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, b64.owks(alphas), rtol=1e-5, atol=1e-7)
