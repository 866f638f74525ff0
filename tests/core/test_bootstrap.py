"""Bootstrap intervals of a mean over queries: hand-checked resampling distributions, coverage by simulation."""

import numpy as np
import pytest

from owks_cli.core.retrieval.bootstrap import bootstrap_interval
from owks_cli.errors import ParameterError


def test_constant_scores_have_a_point_interval_and_one_query_its_own_value():
    lo, hi = bootstrap_interval(np.full(7, 0.25))
    assert lo == hi == 0.25 and np.shape(lo) == ()
    lo, hi = bootstrap_interval([0.6])
    assert lo == hi == 0.6


def test_a_hand_computed_resampling_distribution():
    """Scores (0, 0, 0, 1): a resample's mean is B/4 with B ~ Binomial(4, 1/4), so P(mean = 0) = (3/4)^4 = 0.316
    and P(mean <= 1/2) = 0.949, P(mean <= 3/4) = 0.996: the 2.5 % quantile is 0 and the 97.5 % quantile 3/4 (each
    more than 3 standard errors of 1000 resamples away from flipping)."""
    lo, hi = bootstrap_interval(np.array([0.0, 0.0, 0.0, 1.0]), 0.95, resamples=1000, seed=3)
    assert lo == 0.0 and hi == 0.75
    # Two queries (0, 1): means 0, 1/2, 1 with P = 1/4, 1/2, 1/4, so any level above 1/2 spans [0, 1].
    lo, hi = bootstrap_interval(np.array([0.0, 1.0]), 0.6, resamples=2000, seed=0)
    assert (lo, hi) == (0.0, 1.0)


def test_columns_are_resampled_with_the_same_queries():
    rng = np.random.default_rng(5)
    a = rng.random(30)
    values = np.column_stack([a, a + 2.0, 3.0 * a])  # shifts and scales of one column: the intervals follow
    lo, hi = bootstrap_interval(values, seed=11)
    assert lo.shape == hi.shape == (3,)
    np.testing.assert_allclose(lo[1:], [lo[0] + 2.0, 3.0 * lo[0]], rtol=1e-12)
    np.testing.assert_allclose(hi[1:], [hi[0] + 2.0, 3.0 * hi[0]], rtol=1e-12)
    assert np.all(lo < values.mean(axis=0)) and np.all(values.mean(axis=0) < hi)
    again = bootstrap_interval(values, seed=11)  # seeded: the same report twice
    assert np.array_equal(again[0], lo) and np.array_equal(again[1], hi)


def test_95_percent_intervals_cover_the_true_mean_about_95_percent_of_the_time():
    """200 simulated test splits of 80 queries whose NN is Bernoulli(0.7): the interval holds 0.7 in 90-99 %."""
    rng = np.random.default_rng(2024)
    p, q, n = 0.7, 80, 200
    covered = 0
    for _ in range(n):
        lo, hi = bootstrap_interval(rng.random(q) < p, 0.95, resamples=1000, seed=int(rng.integers(2**31)))
        covered += bool(lo <= p <= hi)
    assert 0.90 <= covered / n <= 0.99, covered


@pytest.mark.parametrize("bad", [
    dict(values=np.zeros(0)), dict(values=np.zeros((2, 2, 2))), dict(values=[0.5, np.nan]),
    dict(values=[0.5], level=1.0), dict(values=[0.5], level=0.0), dict(values=[0.5], level=True),
    dict(values=[0.5], resamples=0), dict(values=[0.5], seed=-1), dict(values=[0.5], seed=1.5),
])
def test_refusals(bad):
    with pytest.raises(ParameterError):
        bootstrap_interval(**bad)
