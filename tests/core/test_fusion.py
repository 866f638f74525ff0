"""Fused distances: robust scales by hand, one weight gives one descriptor, the fitness is a training score."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.retrieval.distances import pairwise_distances
from owks_cli.core.retrieval.fusion import FusionFitness, fused_distance, robust_scales
from owks_cli.core.retrieval.metrics import retrieval_metrics
from owks_cli.errors import ParameterError


@pytest.fixture
def stack():
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(4), 5)
    Ds = []
    for noise in (0.3, 1.0, 3.0):  # three descriptors of decreasing quality
        X = labels[:, None] + noise * rng.standard_normal((20, 4))
        Ds.append(pairwise_distances(X, "l1"))
    return np.stack(Ds), labels


def test_robust_scale_is_the_median_over_distinct_training_pairs():
    D = np.array([[0, 1, 2, 9], [1, 0, 3, 9], [2, 3, 0, 9], [9, 9, 9, 0]], float)
    # Training shapes 0, 1, 2: pairs (0,1)=1, (0,2)=2, (1,2)=3 -> median 2; shape 3's distances are not used.
    assert robust_scales(D[None], np.array([0, 1, 2]))[0] == 2.0
    with pytest.raises(ParameterError, match="median training distance of 0"):
        robust_scales(np.zeros((1, 4, 4)), np.array([0, 1]))


def test_one_nonzero_weight_gives_that_descriptors_distance(stack):
    Ds, labels = stack
    scales = robust_scales(Ds, np.arange(20))
    for j in range(3):
        w = np.zeros(3)
        w[j] = 0.7
        D = fused_distance(Ds, scales, w)
        np.testing.assert_allclose(D * scales[j] / 0.7, Ds[j], rtol=1e-12)
        assert retrieval_metrics(D, labels) == retrieval_metrics(Ds[j], labels)


def test_fitness_is_one_minus_the_training_score(stack):
    Ds, labels = stack
    scales = robust_scales(Ds, np.arange(20))
    fit = FusionFitness(Ds, labels, scales, "ft+dcg")
    X = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.0], [0.5, 0.5, 0.5]])
    f = fit(X)
    for j in range(2):
        m = retrieval_metrics(Ds[j], labels)
        assert f[j] == pytest.approx(1 - (m["FT"] + m["DCG"]) / 2)
    assert f[2] == 1.0  # all weights 0: ranks nothing
    m = retrieval_metrics(Ds[0] / scales[0] + Ds[1] / scales[1] + Ds[2] / scales[2], labels)
    assert f[3] == pytest.approx(1 - (m["FT"] + m["DCG"]) / 2)
    assert f[0] < f[1]  # the less noisy descriptor scores better


def test_a_thread_pool_scores_the_particles_as_the_builtin_map(stack):
    from concurrent.futures import ThreadPoolExecutor

    Ds, labels = stack
    scales = robust_scales(Ds, np.arange(20))
    X = np.random.default_rng(1).uniform(0, 2, (40, 3))
    X[3] = 0.0
    with ThreadPoolExecutor(2) as pool:
        np.testing.assert_array_equal(FusionFitness(Ds, labels, scales, map_=pool.map)(X),
                                      FusionFitness(Ds, labels, scales)(X))


def test_fusion_errors(stack):
    Ds, labels = stack
    with pytest.raises(ParameterError, match="objective"):
        FusionFitness(Ds, labels, np.ones(3), "nn")
    with pytest.raises(ParameterError, match="weights"):
        fused_distance(Ds, np.ones(3), np.array([0.0, -1.0, 2.0]))
