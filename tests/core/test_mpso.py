"""MPSO: reproducibility, bounds, convergence against grid search, inertia, flags and errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from owks_cli.core.optimize.mpso import MPSOParams, inertia_schedule, mpso, mpso_runs, summarize_runs
from owks_cli.errors import NumericalError, ParameterError


def sphere(c):
    c = np.asarray(c, dtype=float)
    return lambda X: np.sum((np.asarray(X) - c) ** 2, axis=-1)


def rastrigin(c):
    c = np.asarray(c, dtype=float)

    def f(X):
        Z = np.asarray(X) - c
        return 10.0 * Z.shape[-1] + np.sum(Z**2 - 10.0 * np.cos(2 * np.pi * Z), axis=-1)

    return f


def grid_argmin(f, bounds, dim, n):
    """Independent truth: the best point of a dense n**dim grid over the box."""
    axis = np.linspace(*bounds, n)
    G = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    vals = f(G)
    return G[np.argmin(vals)], float(vals.min()), axis[1] - axis[0]


def assert_results_identical(a, b):
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        assert np.array_equal(x, y), field.name


def test_same_seed_is_bit_identical_and_generator_equals_int_seed():
    p = MPSOParams(swarm_size=6, iterations=12)
    f = rastrigin([12.3])
    a = mpso(f, p, seed=7)
    b = mpso(f, p, seed=7)
    c = mpso(f, p, seed=np.random.default_rng(7))
    assert_results_identical(a, b)
    assert_results_identical(a, c)
    assert not np.array_equal(a.positions, mpso(f, p, seed=8).positions)


def test_vectorized_matches_scalar_calls():
    p = MPSOParams(swarm_size=5, iterations=9)
    f = rastrigin([3.0, 20.0])
    scalar = mpso(lambda x: float(f(x)), p, dim=2, seed=3)
    vector = mpso(f, p, dim=2, seed=3, vectorized=True)
    assert_results_identical(scalar, vector)


def test_history_shapes_and_consistency():
    p = MPSOParams(swarm_size=4, iterations=7)
    f = sphere([10.0, 2.0, 25.0])
    r = mpso(f, p, dim=3, seed=1, vectorized=True)
    T, S, d = 7, 4, 3
    assert r.positions.shape == (T + 1, S, d)
    assert r.fitness.shape == (T + 1, S)
    assert r.gbest_history.shape == (T + 1, d)
    assert r.best_fitness_history.shape == (T + 1,)
    assert r.n_evaluations == S * (T + 1)
    # Recorded fitness is the fitness of the recorded positions.
    np.testing.assert_array_equal(r.fitness, f(r.positions))
    # The global best is the best position seen so far, and never gets worse.
    seen_min = np.minimum.accumulate(r.fitness.min(axis=1))
    np.testing.assert_array_equal(r.best_fitness_history, seen_min)
    np.testing.assert_array_equal(f(r.gbest_history), r.best_fitness_history)
    np.testing.assert_array_equal(r.best_position, r.gbest_history[-1])
    assert r.best_fitness == r.best_fitness_history[-1]


@settings(max_examples=60, deadline=None)
@given(
    lo=st.floats(-1e3, 1e3),
    width=st.floats(1e-3, 1e3),
    seed=st.integers(0, 2**32 - 1),
    swarm=st.integers(1, 5),
    iters=st.integers(1, 6),
    dim=st.integers(1, 3),
    clamp=st.floats(0.01, 5.0),
    push=st.sampled_from([-1.0, 1.0]),
)
def test_never_leaves_bounds(lo, width, seed, swarm, iters, dim, clamp, push):
    hi = lo + width
    p = MPSOParams(swarm_size=swarm, iterations=iters, bounds=(lo, hi), velocity_clamp=clamp)
    # A linear fitness drives the swarm hard against one bound.
    r = mpso(lambda X: push * X.sum(axis=1), p, dim=dim, seed=seed, vectorized=True)
    assert np.all(r.positions >= lo) and np.all(r.positions <= hi)
    assert np.all(r.gbest_history >= lo) and np.all(r.gbest_history <= hi)
    # Consecutive positions never move faster than the clamp allows (up to rounding of x + v).
    slack = 8 * np.finfo(float).eps * max(abs(lo), abs(hi))
    assert np.all(np.abs(np.diff(r.positions, axis=0)) <= clamp * (hi - lo) + slack)


@pytest.mark.parametrize("c", [7.3, 1.9, 28.4])
def test_converges_on_1d_sphere(c):
    f = sphere([c])
    x_grid, f_grid, h = grid_argmin(f, (1.0, 30.0), 1, 29001)
    for seed in range(5):
        r = mpso(f, MPSOParams(), seed=seed, vectorized=True)
        assert abs(r.best_position[0] - x_grid[0]) <= h + 1e-3
        assert r.best_fitness <= f_grid + 1e-5


def test_converges_on_2d_sphere():
    f = sphere([4.2, 17.7])
    x_grid, f_grid, h = grid_argmin(f, (1.0, 30.0), 2, 2001)
    for seed in range(5):
        r = mpso(f, MPSOParams(), dim=2, seed=seed, vectorized=True)
        np.testing.assert_allclose(r.best_position, x_grid, atol=h + 0.03)
        assert r.best_fitness <= f_grid + 1e-3


def test_converges_on_1d_rastrigin_default_params():
    f = rastrigin([12.3])
    x_grid, f_grid, h = grid_argmin(f, (1.0, 30.0), 1, 29001)
    for seed in range(5):
        r = mpso(f, MPSOParams(), seed=seed, vectorized=True)
        assert abs(r.best_position[0] - x_grid[0]) <= h + 1e-2
        assert r.best_fitness <= f_grid + 1e-2


def test_converges_on_2d_rastrigin():
    f = rastrigin([0.7, -1.3])
    bounds = (-5.12, 5.12)
    x_grid, f_grid, h = grid_argmin(f, bounds, 2, 2049)
    p = MPSOParams(swarm_size=30, iterations=100, bounds=bounds)
    for seed in range(3):
        r = mpso(f, p, dim=2, seed=seed, vectorized=True)
        np.testing.assert_allclose(r.best_position, x_grid, atol=h + 1e-2)
        assert r.best_fitness <= f_grid + 1e-2


def test_inertia_schedule_values():
    np.testing.assert_allclose(
        inertia_schedule(MPSOParams(iterations=5)), [0.9, 0.8, 0.7, 0.6, 0.5], rtol=0, atol=1e-15
    )
    w = inertia_schedule(MPSOParams(iterations=50, w_max=1.0, w_min=0.5))
    assert w[0] == 1.0 and w[25] == 0.75 and abs(w[-1] - 0.51) < 1e-15


def test_velocity_decays_by_the_inertia_schedule():
    # With c1 = c2 = 0 a particle away from the bounds moves by v_t = w_{t-1} v_{t-1}.
    p = MPSOParams(swarm_size=20, iterations=5, c1=0.0, c2=0.0, velocity_clamp=0.01, bounds=(0.0, 1.0))
    r = mpso(lambda X: X[:, 0], p, seed=4, vectorized=True)
    X = r.positions[:, :, 0]
    inside = np.all((X > 0.0) & (X < 1.0), axis=0)
    assert inside.sum() >= 10
    steps = np.diff(X[:, inside], axis=0)
    expected = np.broadcast_to(np.array([0.8, 0.7, 0.6, 0.5])[:, None], steps[1:].shape)
    np.testing.assert_allclose(steps[1:] / steps[:-1], expected, rtol=1e-9)


def test_constant_fitness_sets_all_equal():
    r = mpso(lambda x: 3.5, MPSOParams(swarm_size=4, iterations=6), seed=2)
    assert r.all_equal
    assert r.best_fitness == 3.5
    assert np.all(np.isfinite(r.best_position))
    np.testing.assert_array_equal(r.best_position, r.positions[0, 0])
    assert not mpso(sphere([5.0]), MPSOParams(swarm_size=4, iterations=6), seed=2, vectorized=True).all_equal


def test_optimum_on_a_bound_sets_on_bound():
    at_lo = mpso(lambda x: float(x[0]), MPSOParams(), seed=0)
    assert at_lo.on_bound and at_lo.best_position[0] == 1.0
    at_hi = mpso(lambda X: -X[:, 1], MPSOParams(), dim=2, seed=0, vectorized=True)
    assert at_hi.on_bound and at_hi.best_position[1] == 30.0
    assert not mpso(sphere([9.0]), MPSOParams(), seed=0, vectorized=True).on_bound


@pytest.mark.parametrize("vectorized", [False, True])
def test_nan_fitness_raises_numerical_error(vectorized):
    def f(X):
        X = np.asarray(X)
        return np.where(X[..., 0] > 15.0, np.nan, X[..., 0])

    with pytest.raises(NumericalError, match="position"):
        mpso(f, MPSOParams(), seed=0, vectorized=vectorized)
    with pytest.raises(NumericalError, match="inf"):
        mpso(lambda x: np.inf, MPSOParams(), seed=0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"swarm_size": 0},
        {"swarm_size": 2.5},
        {"swarm_size": True},
        {"iterations": 0},
        {"bounds": (5.0, 5.0)},
        {"bounds": (6.0, 5.0)},
        {"bounds": (1.0, np.inf)},
        {"bounds": (np.nan, 2.0)},
        {"bounds": (1.0,)},
        {"velocity_clamp": 0.0},
        {"velocity_clamp": -0.1},
        {"velocity_clamp": np.nan},
        {"w_max": np.inf},
        {"c1": -1.0},
    ],
)
def test_invalid_params_raise(kwargs):
    with pytest.raises(ParameterError):
        MPSOParams(**kwargs)


def test_invalid_call_arguments_raise():
    with pytest.raises(ParameterError, match="dim"):
        mpso(sphere([2.0]), MPSOParams(), dim=0)
    with pytest.raises(ParameterError, match="fitness"):
        mpso(lambda X: np.zeros(3), MPSOParams(swarm_size=4), vectorized=True)
    with pytest.raises(ParameterError, match="fitness"):
        mpso(lambda x: np.zeros(2), MPSOParams())
    with pytest.raises(ParameterError, match="seeds"):
        mpso_runs(sphere([2.0]), MPSOParams(), seeds=[])


def test_runs_and_summary():
    p = MPSOParams(swarm_size=5, iterations=10)
    f = sphere([6.0])
    runs = mpso_runs(f, p, seeds=[0, 1, 2], vectorized=True)
    assert len(runs) == 3
    assert_results_identical(runs[1], mpso(f, p, seed=1, vectorized=True))
    s = summarize_runs(runs)
    per_run = [r.best_position[0] for r in runs]
    assert s["n_runs"] == 3
    np.testing.assert_allclose(s["best_positions"][:, 0], per_run)
    np.testing.assert_allclose(s["mean_position"], [sum(per_run) / 3])
    m = sum(per_run) / 3
    np.testing.assert_allclose(s["std_position"], [(sum((x - m) ** 2 for x in per_run) / 3) ** 0.5])
    np.testing.assert_allclose(s["mean_fitness"], sum(r.best_fitness for r in runs) / 3)
    assert s["on_bound"].tolist() == [False] * 3 and s["all_equal"].tolist() == [False] * 3


REFERENCE = Path(__file__).parents[1] / "data" / "mpso_1d_reference.npz"


@pytest.mark.parametrize("seed", [0, 3, 11])
@pytest.mark.parametrize("bounds", [(1.0, 30.0), ((1.0,), (30.0,))])
def test_one_dimensional_traces_are_those_of_the_original_1d_swarm(seed, bounds):
    # The reference was written by the 1-D implementation before it grew per-dimension bounds (commit 3ebf8a9).
    ref = np.load(REFERENCE)
    f = lambda X: np.sin(X[:, 0]) + 0.05 * (X[:, 0] - 12.0) ** 2
    r = mpso(f, MPSOParams(bounds=bounds), dim=1, seed=seed, vectorized=True)
    assert np.array_equal(r.positions, ref[f"positions_{seed}"])
    assert np.array_equal(r.gbest_history, ref[f"gbest_{seed}"])
    assert np.array_equal(r.fitness, ref[f"fitness_{seed}"])


def test_shifted_quadratic_in_3d_is_minimised():
    centre = np.array([0.3, -1.2, 2.5])
    f = lambda X: np.sum((X - centre) ** 2, axis=1)
    r = mpso(f, MPSOParams(swarm_size=20, iterations=100, bounds=(-4.0, 4.0)), dim=3, seed=0, vectorized=True)
    assert np.allclose(r.best_position, centre, atol=1e-3)
    assert r.best_fitness < 1e-6 and not r.on_bound


def test_minimiser_on_a_bound_with_per_dimension_boxes():
    # Linear in x0 (minimum at its upper bound 5) and a quadratic in x1 centred inside its own, different box.
    f = lambda X: -X[:, 0] + (X[:, 1] - 0.25) ** 2
    p = MPSOParams(swarm_size=10, iterations=60, bounds=((0.0, 0.0), (5.0, 1.0)))
    r = mpso(f, p, dim=2, seed=2, vectorized=True)
    assert r.best_position[0] == 5.0 and abs(r.best_position[1] - 0.25) < 1e-3
    assert r.on_bound
    assert np.all(r.positions[..., 1] <= 1.0) and np.all(r.positions[..., 1] >= 0.0)


@pytest.mark.parametrize("bounds", [((0.0, 1.0), (1.0,)), ((0.0,), 1.0), ((0.0, 2.0), (1.0, 1.0)), ((), ())])
def test_bad_per_dimension_bounds_are_refused(bounds):
    with pytest.raises(ParameterError, match="bounds"):
        MPSOParams(bounds=bounds)


def test_per_dimension_bounds_must_match_the_dimension():
    with pytest.raises(ParameterError, match="3 sides"):
        mpso(lambda X: X.sum(axis=1), MPSOParams(bounds=((0.0, 0.0), (1.0, 1.0))), dim=3, vectorized=True)


def test_lockstep_runs_reproduce_the_per_run_traces_of_the_original_swarm():
    # Three runs advancing together, one fitness call per step for all 30 particles, against the traces the
    # 1-D code wrote one run at a time (before the lockstep existed).
    ref = np.load(REFERENCE)
    calls = []

    def f(X):
        calls.append(len(X))
        return np.sin(X[:, 0]) + 0.05 * (X[:, 0] - 12.0) ** 2

    steps = []
    runs = mpso_runs(f, MPSOParams(), seeds=[0, 3, 11], vectorized=True, on_step=steps.append)
    for seed, r in zip([0, 3, 11], runs):
        assert np.array_equal(r.positions, ref[f"positions_{seed}"])
        assert np.array_equal(r.gbest_history, ref[f"gbest_{seed}"])
        assert np.array_equal(r.fitness, ref[f"fitness_{seed}"])
    assert calls == [30] * 51 and steps == list(range(51))


def test_lockstep_scalar_fitness_sees_every_particle_of_every_run():
    p = MPSOParams(swarm_size=3, iterations=4)
    seen = []
    runs = mpso_runs(lambda x: seen.append(x.copy()) or float(x[0]), p, seeds=[5, 6])
    assert len(seen) == 2 * 3 * 5
    assert_results_identical(runs[1], mpso(lambda x: float(x[0]), p, seed=6))


@pytest.mark.parametrize("vectorized", [False, True])
def test_equal_positions_are_evaluated_once_and_every_particle_gets_its_own_fitness(vectorized):
    # Minimised at the lower bound: particles pile up there, on the same float.
    seen = []

    def f(X):
        X = np.atleast_2d(X)
        seen.append(X.copy())
        out = X[:, 0] ** 2 + np.sin(3 * X[:, 0])
        return out if vectorized else float(out[0])

    p = MPSOParams(swarm_size=8, iterations=30)
    runs = mpso_runs(f, p, seeds=[1, 2, 3], vectorized=vectorized)
    rows = np.concatenate(seen)
    assert len(rows) < 3 * 8 * 31  # the pile-up was evaluated once a step
    for r in runs:
        x = r.positions[..., 0]
        assert np.array_equal(r.fitness, x ** 2 + np.sin(3 * x))
        assert np.count_nonzero(x == 1.0) > 8
    if vectorized:
        assert len(seen) == 31
        assert all(len(np.unique(X, axis=0)) == len(X) for X in seen)


def test_repeats_are_found_bit_for_bit_and_keep_their_order():
    from owks_cli.core.optimize.mpso import _evaluate

    seen = []

    def sign(X):
        seen.append(X.copy())
        return np.copysign(1.0, X[:, 0]) * (1 + X[:, 1])

    X = np.array([[0.0, 2.0], [-0.0, 2.0], [0.0, 2.0], [3.0, 1.0], [-0.0, 2.0]])
    assert _evaluate(sign, X, vectorized=True).tolist() == [3.0, -3.0, 3.0, 2.0, -3.0]
    assert len(seen) == 1 and seen[0].tolist() == [[0.0, 2.0], [-0.0, 2.0], [3.0, 1.0]]
    assert np.signbit(seen[0][1, 0]) and not np.signbit(seen[0][0, 0])
