"""HKS and SI-HKS: Sun et al.'s time grid, the heat-trace identity, scale invariance of SI-HKS."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures.hks import hks, hks_times, sihks
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import NumericalError, ParameterError

from conftest import icosphere


def spectrum(V, F, k):
    L, mass = cotangent_laplacian(V, F)
    r = eigenpairs(L, mass, k)
    return r.evals, r.evecs, mass


@pytest.fixture(scope="module")
def bumpy():
    """A random star-shaped mesh (icosphere level 3, vertices pushed out by up to 15 %), unit area."""
    V, F = icosphere(3)
    V = V * (1 + 0.15 * np.random.default_rng(1).random((len(V), 1)))
    return normalize_unit_area(V, F)[0], F


def test_times_span_sun_et_al_interval():
    evals = np.array([1e-14, 2.0, 5.0, 10.0])
    t = hks_times(evals, n_times=5)
    np.testing.assert_allclose([t[0], t[-1]], [4 * np.log(10) / 10.0, 4 * np.log(10) / 2.0])
    ratios = t[1:] / t[:-1]
    np.testing.assert_allclose(ratios, ratios[0])  # log-spaced


def test_heat_trace_identity(bumpy):
    evals, evecs, mass = spectrum(*bumpy, 60)
    t = hks_times(evals)
    trace = np.exp(-np.outer(evals, t)).sum(axis=0)
    np.testing.assert_allclose(mass @ hks(evals, evecs, t, scaled=False), trace, rtol=1e-10)
    # Scaled by the trace, the area-weighted mean over the unit-area surface is 1.
    np.testing.assert_allclose(mass @ hks(evals, evecs, t), 1.0, rtol=1e-10)


def test_hks_formula_at_one_time():
    rng = np.random.default_rng(0)
    evals, evecs, t = np.array([0.0, 1.5, 4.0]), rng.standard_normal((5, 3)), 0.3
    w = np.exp(-evals * t)
    np.testing.assert_allclose(hks(evals, evecs, [t], scaled=False)[:, 0], (evecs**2) @ w, rtol=1e-12)
    np.testing.assert_allclose(hks(evals, evecs, [t])[:, 0], (evecs**2) @ w / w.sum(), rtol=1e-12)


@pytest.mark.parametrize("c", [0.5, 2.0, 3.0])
def test_sihks_is_scale_invariant(bumpy, c):
    V, F = bumpy
    evals, evecs, _ = spectrum(V, F, 60)
    evals_c, evecs_c, _ = spectrum(c * V, F, 60)
    np.testing.assert_allclose(evals_c[1:], evals[1:] / c**2, rtol=1e-8)
    ref, got = sihks(evals, evecs), sihks(evals_c, evecs_c)
    assert got.shape == (len(V), 6)
    assert np.abs(got - ref).max() < 1e-3 * np.abs(ref).max()
    # Not trivially constant: it varies over the surface far more than the error.
    assert np.ptp(ref[:, 1]) > 100 * np.abs(got - ref)[:, 1].max()
    # Plain HKS at a fixed time is not scale invariant, so the comparison above is a sensitive one.
    t = hks_times(evals)[:1]
    assert np.abs(hks(evals_c, evecs_c, t) - hks(evals, evecs, t)).max() > 0.1


def test_lambda0_is_required_and_a_vanishing_vertex_reported():
    rng = np.random.default_rng(0)
    evecs = rng.standard_normal((4, 3))
    with pytest.raises(ParameterError, match="lambda_0"):
        sihks(np.array([1e3, 2e3, 3e3]), evecs)
    evecs[2] = 0.0
    with pytest.raises(NumericalError, match="1 vertices"):
        sihks(np.array([0.0, 2e3, 3e3]), evecs)


def test_argument_checks():
    evals, evecs = np.array([0.0, 2.0, 3.0]), np.ones((4, 3))
    with pytest.raises(ParameterError, match="times"):
        hks(evals, evecs, [0.0, 1.0])
    with pytest.raises(ParameterError, match="evecs"):
        hks(evals, np.ones((4, 2)), [1.0])
    with pytest.raises(ParameterError, match="n_freqs"):
        sihks(evals, evecs, tau_range=(0.0, 1.0), tau_step=0.25, n_freqs=4)
    with pytest.raises(ParameterError, match="base"):
        sihks(evals, evecs, base=1.0)
    with pytest.raises(ParameterError, match="n_times"):
        hks_times(evals, n_times=0)


def test_sihks_is_the_fft_of_the_log_derivative(bumpy):
    """The folded transform against the definition written out: forward differences of log h, then numpy's FFT."""
    evals, evecs, _ = spectrum(*bumpy, 60)
    taus = np.arange(-24.0, 8.0 + 1 / 32, 1 / 16)
    d = np.diff(np.log(hks(evals, evecs, 2.0**taus, scaled=False)), axis=1) * 16
    want = np.abs(np.fft.fft(d, axis=1)[:, :6]) / 16
    np.testing.assert_allclose(sihks(evals, evecs), want, rtol=1e-9, atol=1e-12)


def test_specks_leave_the_body_its_hks_when_scaled_per_component():
    # a body and three tiny tetrahedra far from it (a scan's specks): the heat trace counts each speck's constant
    # mode, so at large t the body's HKS scaled by it is a quarter of its own; scaled by its component's heat per unit
    # area it is the body's alone
    V, F = icosphere(2)
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01
    tetra_faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    Vs, Fs = [V], [F]
    for j in range(3):
        Fs.append(tetra_faces + sum(len(v) for v in Vs))
        Vs.append(tetra + [10.0 * (j + 1), 0, 0])
    Vc, Fc = np.vstack(Vs), np.vstack(Fs)
    # the unit sphere's first 36 eigenvalues are its whole multiplets l <= 5; at t >= 0.5 the next (l = 6, 42)
    # carries less than exp(-21) of the heat, so the body's truncated spectrum is the same in both meshes
    t = np.geomspace(0.5, 10.0, 7)
    evals, evecs, mass = spectrum(V, F, 36)
    body = hks(evals, evecs, t, mass=mass)
    # alone, the body's heat per unit area is its trace over its area
    np.testing.assert_allclose(body, hks(evals, evecs, t) * mass.sum(), rtol=1e-9)
    evals, evecs, mass = spectrum(Vc, Fc, 39)
    assert np.sum(evals < 1e-8) == 4
    np.testing.assert_allclose(hks(evals, evecs, t, mass=mass)[:len(V)], body, rtol=1e-6)
    by_trace = hks(evals, evecs, t)[:len(V)] * mass[:len(V)].sum()
    assert np.median(by_trace[:, -1] / body[:, -1]) == pytest.approx(0.25, rel=1e-3)


def test_on_a_connected_unit_area_mesh_the_component_heat_is_the_trace(bumpy):
    evals, evecs, mass = spectrum(*bumpy, 60)
    t = hks_times(evals)
    np.testing.assert_allclose(hks(evals, evecs, t, mass=mass), hks(evals, evecs, t), rtol=1e-9)


def test_component_heat_refuses_what_it_cannot_scale():
    from owks_cli.core.signatures.hks import component_heat

    V, F = icosphere(1)
    evals, evecs, mass = spectrum(V, F, 10)
    H = hks(evals, evecs, np.array([1.0]), scaled=False)
    with pytest.raises(ParameterError, match="mass"):
        component_heat(evals, evecs, -mass, H)
    with pytest.raises(NumericalError, match="no component"):
        component_heat(evals, np.c_[np.zeros((len(V), 1)), evecs[:, 1:]], mass, H)
