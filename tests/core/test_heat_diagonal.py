"""The heat kernel diagonal from a low-rank factor of the heat weights: its bound against the full product."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.signatures import heat_diagonal as hd
from owks_cli.core.spectral.eigen import eigenpairs

from conftest import icosphere

SIHKS_TIMES = 2.0 ** np.arange(-24.0, 8.0 + 1 / 32, 1 / 16)


@pytest.fixture(scope="module")
def pairs():
    """80 eigenpairs of a bumpy unit-area icosphere (level 3), eigenvectors in float32 as eigen.h5 stores them."""
    V, F = icosphere(3)
    V = V * (1 + 0.15 * np.random.default_rng(1).random((len(V), 1)))
    V = normalize_unit_area(V, F)[0]
    r = eigenpairs(*cotangent_laplacian(V, F), 80)
    return r.evals, r.evecs.astype(np.float32)


def full(evals, evecs, times):
    """The definition: sum_k exp(-lambda_k t) phi_k(s)^2, phi^2 in the eigenvectors' precision."""
    return (evecs**2).astype(float) @ np.exp(-np.outer(evals, times))


def blocks(evals, evecs, times, rows=hd.ROWS):
    out = np.full((evecs.shape[0], len(times)), np.nan)
    for block, H in hd.heat_diagonal_blocks(evals, evecs, times, rows):
        out[block] = H
    return out


def factor_of(evals, evecs, times):
    return hd._factor(np.exp(-np.outer(evals, times)), (np.abs(evecs).max(axis=0) ** 2).astype(float),
                      float(np.min(evecs[:, 0] ** 2)))


@pytest.mark.parametrize("times", [SIHKS_TIMES, np.geomspace(1e-3, 2.0, 100)], ids=["sihks", "hks"])
def test_the_factor_is_used_and_within_its_bound_of_the_full_sum(pairs, times):
    evals, evecs = pairs
    factor = factor_of(evals, evecs, times)
    assert factor is not None and factor[0].shape[1] < len(evals)  # the low-rank path, not the full product
    want = full(evals, evecs, times)
    got = blocks(evals, evecs, times)
    assert np.all(np.abs(got - want) <= hd.HEAT_BOUND * want)


def test_the_bound_holds_on_random_bases():
    """Any phi^2 within its columns' maxima: every value within the bound of the full product (vs the exact l1 bound
    the factor was accepted with, not a property of eigenvectors)."""
    rng = np.random.default_rng(3)
    for trial in range(5):
        K, n = 120, 500
        evals = np.concatenate([[0.0], np.sort(rng.uniform(1.0, 4e3, K - 1))])
        evecs = rng.standard_normal((n, K)).astype(np.float32)
        evecs[:, 0] = rng.uniform(0.5, 1.5, n)  # a nonvanishing first column, as phi_0 of a connected mesh
        assert factor_of(evals, evecs, SIHKS_TIMES) is not None
        want = full(evals, evecs, SIHKS_TIMES)
        assert np.all(np.abs(blocks(evals, evecs, SIHKS_TIMES) - want) <= hd.HEAT_BOUND * want)


def test_a_vanishing_first_mode_takes_the_full_product(pairs):
    evals, evecs = pairs
    evecs = evecs.copy()
    evecs[5, 0] = 0.0  # no positive lower bound on h: the relative bound cannot be certified
    assert factor_of(evals, evecs, SIHKS_TIMES) is None
    # The full product, less the weights below the smallest normal float64 (flushed to 0: see in_precision).
    np.testing.assert_allclose(blocks(evals, evecs, SIHKS_TIMES), full(evals, evecs, SIHKS_TIMES), rtol=1e-14,
                               atol=len(evals) * np.finfo(float).tiny)


def test_blocks_cover_every_vertex_whatever_their_size(pairs):
    evals, evecs = pairs
    whole = blocks(evals, evecs, SIHKS_TIMES, rows=len(evecs))
    np.testing.assert_allclose(blocks(evals, evecs, SIHKS_TIMES, rows=7), whole, rtol=1e-13)
