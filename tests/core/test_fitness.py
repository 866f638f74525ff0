import numpy as np
import pytest

from owks_cli.core.histogram import shared_range, weighted_histogram
from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.optimize.fitness import ClassFitness, DiscriminativeFitness
from owks_cli.core.signatures.owks_basis import OwksBasis
from owks_cli.core.signatures.wks import Spectrum, energy_grid, spectral_basis
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.errors import ParameterError

from conftest import icosphere


def basis(V, F, k=40):
    Vn, _, _ = normalize_unit_area(V, F)
    L, m = cotangent_laplacian(Vn, F)
    r = eigenpairs(L, m, k=k)
    return Spectrum.from_eigen(r.evals, r.evecs, m), r, m


@pytest.fixture(scope="module")
def shapes():
    V, F = icosphere(3)
    out = []
    for a, b in [(0.0, 0.0), (0.05, 0.0), (0.3, 0.2), (0.35, 0.2)]:
        W = V * (1 + a * V[:, [0]] ** 2 + b * V[:, [1]])
        out.append((basis(W, F), W, F))
    return out


def fitted(shapes, span=(1.0, 30.0)):
    """The shapes' OWKS bases as the optimizer fits them."""
    return [OwksBasis.from_spectrum(s[0][0], span) for s in shapes]


def test_basis_owks_matches_the_direct_formula(shapes):
    (b, r, _), _, _ = shapes[2]
    got = b.owks(np.array([3.0, 7.0]))
    log_E, phi2 = spectral_basis(r.evals, r.evecs)
    energies, delta = energy_grid(log_E, 100)
    for j, alpha in enumerate([3.0, 7.0]):
        g = np.exp(-((energies[0] - log_E) ** 2) / (2 * (alpha * delta) ** 2))
        np.testing.assert_allclose(got[:, j], phi2 @ g / g.sum(), rtol=1e-12)


def test_class_fitness_is_mean_pair_mse_over_pair_ranges(shapes):
    bases = fitted(shapes)
    f = ClassFitness(bases, reference=1, bins=10)
    alpha = 9.0
    vals = [s[0][0].owks(np.array([alpha]))[:, 0] for s in shapes]  # the exact float64 values
    expected = []
    for i in (0, 2, 3):  # the reference (1) against each other member, each pair over its own range
        rng = shared_range([vals[1], vals[i]])
        expected.append(np.mean((weighted_histogram(vals[1], bases[1].mass, 10, rng)
                                 - weighted_histogram(vals[i], bases[i].mass, 10, rng)) ** 2))
    assert f(np.array([[alpha]]))[0] == pytest.approx(np.mean(expected), rel=1e-12)


def test_identical_shapes_have_zero_fitness(shapes):
    b = fitted(shapes[:1])[0]
    f = ClassFitness([b, b, b])
    np.testing.assert_array_equal(f(np.array([[2.0], [7.0], [25.0]])), 0.0)


def test_discriminative_fitness_separates_classes(shapes):
    bases = fitted(shapes)
    f = DiscriminativeFitness(bases, ["a", "a", "b", "b"])
    v = f(np.array([[5.0], [15.0]]))
    assert np.all(np.isfinite(v)) and np.all(v >= 0)
    # Swapping labels so that each "class" mixes both shapes must not score better.
    g = DiscriminativeFitness(bases, ["a", "b", "a", "b"])
    assert np.all(g(np.array([[5.0], [15.0]])) > v)


def test_discriminative_fitness_is_the_within_between_ratio_over_the_pooled_range(shapes):
    # 70 particles: three blocks of rows (fitness.ROWS), against the definition on whole rows.
    bases = fitted(shapes)
    labels = ["a", "a", "b", "b"]
    alphas = np.linspace(1.0, 30.0, 70)
    got = DiscriminativeFitness(bases, labels)(alphas[:, None])
    rows = [b.owks_rows(alphas) for b in bases]  # the values the fitness bins: float32
    for s, alpha in enumerate(alphas):
        hi = np.quantile(np.concatenate([r[s] for r in rows]).astype(float), 0.99)
        H = [weighted_histogram(r[s], b.mass, 10, (0.0, hi)) for r, b in zip(rows, bases)]
        mse = {(i, j): np.mean((H[i] - H[j]) ** 2) for i in range(4) for j in range(i + 1, 4)}
        within = np.mean([v for (i, j), v in mse.items() if labels[i] == labels[j]])
        between = np.mean([v for (i, j), v in mse.items() if labels[i] != labels[j]])
        # All histograms equal (0 / 0): no discrimination, the fitness of a random descriptor.
        assert got[s] == pytest.approx(within / between if between > 0 else 1.0, rel=1e-12), alpha


def test_the_held_rows_budget_changes_the_blocks_not_the_fitness(shapes, monkeypatch):
    """Blocks of one particle (a budget below one row of every shape) give the default blocks' values bit for bit."""
    import owks_cli.core.optimize.fitness as fitness

    bases = fitted(shapes)
    labels = ["a", "a", "b", "b"]
    X = np.linspace(1.0, 30.0, 70)[:, None]
    whole = DiscriminativeFitness(bases, labels)(X)
    monkeypatch.setattr(fitness, "HELD_BYTES", 1)
    np.testing.assert_array_equal(DiscriminativeFitness(bases, labels)(X), whole)


def test_bad_inputs(shapes):
    b = fitted(shapes[:1])[0]
    with pytest.raises(ParameterError, match="at least 2"):
        ClassFitness([b])
    with pytest.raises(ParameterError, match="reference"):
        ClassFitness([b, b], reference=2)
    with pytest.raises(ParameterError, match="two classes"):
        DiscriminativeFitness([b, b], ["a", "a"])


def test_a_thread_pool_gives_the_builtin_maps_results_bit_for_bit(shapes):
    from concurrent.futures import ThreadPoolExecutor

    from owks_cli.core.optimize.fitness import MeanClassFitness

    bases = fitted(shapes)
    X = np.linspace(1.0, 30.0, 23)[:, None]
    labels = ["a", "a", "b", "b"]
    serial = [MeanClassFitness([ClassFitness(bases[:2]), ClassFitness(bases[2:])]),
              DiscriminativeFitness(bases, labels)]
    with ThreadPoolExecutor(2) as pool:
        threaded = [MeanClassFitness([ClassFitness(bases[:2]), ClassFitness(bases[2:])], pool.map),
                    DiscriminativeFitness(bases, labels, map_=pool.map)]
        for f, g in zip(serial, threaded):
            for _ in range(2):  # the second call with the tail lengths the first one learned
                np.testing.assert_array_equal(g(X), f(X))


@pytest.mark.parametrize("bins", [1, 3, 8, 10, 17, 128, 129, 300])
def test_pair_mse_is_numpys_mean_of_squared_differences_bit_for_bit(bins):
    """The compiled pairs (numpy's eight accumulators, up to 128 bins; beyond, numpy's expression itself) against
    numpy's expression row by row."""
    from owks_cli.core.optimize.pair_mse import pair_mse

    rng = np.random.default_rng(bins)
    H = rng.random((3, 13, bins))
    H /= H.sum(axis=-1, keepdims=True)
    expected = np.concatenate([np.mean((H[:, i, None, :] - H[:, i + 1:, :]) ** 2, axis=-1) for i in range(12)], axis=1)
    np.testing.assert_array_equal(pair_mse(H), expected)
