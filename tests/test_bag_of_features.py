"""Bag of features: k-means words, soft histograms, and a vocabulary that never sees a test shape."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from owks_cli.config import load_config
from owks_cli.core.retrieval.bag_of_features import bof_features, learn_vocabulary
from owks_cli.errors import ParameterError
from owks_cli.io.artefacts import read_artefact, write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import make_key
from owks_cli.io.readers import read_described
from owks_cli.io.store import Store
from owks_cli.stages.vocabulary import (
    bag_features,
    learn_vocabularies,
    stored_vocabularies,
    training_shapes,
    vocabulary_key,
)


def clusters(rng, centres, per=200, spread=0.05):
    return np.concatenate([c + spread * rng.standard_normal((per, len(c))) for c in centres])


def test_words_land_on_well_separated_clusters_and_are_seeded():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    X = clusters(rng, centres)
    voc = learn_vocabulary(X, 3, seed=1)
    words = voc.words * voc.scale + voc.mean  # back to feature space
    for c in centres:
        assert np.min(np.linalg.norm(words - c, axis=1)) < 0.05
    again = learn_vocabulary(X, 3, seed=1)
    assert np.array_equal(voc.words, again.words) and voc.sigma == again.sigma


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_the_words_are_scipys_kmeans_plus_plus_bit_for_bit(seed):
    """The running-minimum k-means++ start against scipy's own (which recomputes every word's distances)."""
    from scipy.cluster.vq import kmeans2

    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.normal(c, 1.0, (300, 5)) for c in (-4.0, 0.0, 3.0, 9.0)])
    vocabulary = learn_vocabulary(X, 12, seed=seed, iterations=7)
    Z = (X - X.mean(axis=0)) / X.std(axis=0)
    words, _ = kmeans2(Z, 12, iter=7, minit="++", seed=seed)
    np.testing.assert_array_equal(vocabulary.words, words)


def test_histogram_is_area_weighted_and_sums_to_one():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0], [5.0, 5.0]])  # apart in every (standardised) coordinate
    voc = learn_vocabulary(clusters(rng, centres), 2, seed=0)
    # Two vertices, one at each word, the first with 3 times the area: the histogram is ~(0.75, 0.25).
    h = voc.histogram(centres, np.array([3.0, 1.0]))
    assert h.sum() == pytest.approx(1.0)
    first = int(np.argmin(np.linalg.norm(voc.words * voc.scale + voc.mean - centres[0], axis=1)))
    assert h[first] == pytest.approx(0.75, abs=1e-6)


def test_features_are_logs_of_evenly_spaced_columns():
    S = np.exp(np.arange(20.0).reshape(2, 10))
    np.testing.assert_allclose(bof_features(S, 4), np.log(S[:, [0, 3, 6, 9]]))
    with pytest.raises(ParameterError, match="columns"):
        bof_features(S, 11)


def test_vocabulary_needs_enough_samples():
    with pytest.raises(ParameterError, match="at least n_words"):
        learn_vocabulary(np.zeros((3, 2)), 4)


def fake_describe(store: Store, mesh_id: str, rng, scale: float = 1.0) -> None:
    """laplacian, eigen and describe artefacts of a random 'shape': the bags' signatures are computed from the
    eigenpairs (``scale`` multiplies the eigenvectors, so the WKS by scale**2 and the HKS, divided by its component's
    heat, by scale**-2). The first eigenvector is constant, as a connected shape's is."""
    n, k = 300, 30
    write_artefact(store.mesh(mesh_id, "laplacian"), "laplacian", make_key("laplacian", {"id": mesh_id}),
                   {"V": rng.random((n, 3)), "F": np.array([[0, 1, 2], [1, 3, 2]], dtype=np.int32),
                    "stiffness": sp.identity(n, format="csc"), "mass": np.full(n, 1.0 / n)},
                   info={"scale": 1.0, "source": f"{mesh_id}.off"})
    evals = np.concatenate([[0.0], np.sort(rng.uniform(1.0, 50.0, k - 1))])
    write_artefact(store.mesh(mesh_id, "eigen"), "eigen", make_key("eigen", {"id": mesh_id, "s": scale}),
                   {"evals": evals, "evecs": scale * np.c_[np.ones(n), rng.standard_normal((n, k - 1))]})
    data = {"evals": evals, "area": np.float64(2.0), "owks": rng.random(n), "keypoints": np.arange(3),
            "wks7": rng.random(n), "sihks": rng.random((n, 6)), "gps_distances": rng.random(50)}
    write_artefact(store.mesh(mesh_id, "describe"), "describe", make_key("describe", {"id": mesh_id, "s": scale}),
                   data, params={"n_energies": 100, "hks_times": 100})


def ensure_vocabularies(ds, root, cfg):
    """What retrieve does: the stored vocabularies when fresh, else learnt from the training shapes' features."""
    key = vocabulary_key(ds, root, cfg)
    stored = stored_vocabularies(root, key)
    if stored is not None:
        return stored
    features = [bag_features(read_described(root, ds.ids[i]).signatures, cfg.bof.samples, cfg.bof.columns)
                for i in training_shapes(ds)]
    return learn_vocabularies(ds, root, cfg, key, features, 0.0)


def test_a_test_only_outlier_leaves_the_vocabulary_unchanged(tmp_path):
    ids = [f"s{i}" for i in range(6)]
    ds = Dataset(ids, [tmp_path / f"{m}.off" for m in ids], ["a", "a", "b", "b", "c", "c"], "test",
                 np.array([0, 2, 4]), np.array([1, 3, 5]))
    cfg = load_config(overrides=["bof.words=8", "bof.samples=100"])
    store = Store(tmp_path / "w")
    for i, m in enumerate(ids):
        fake_describe(store, m, np.random.default_rng(i))
    key = vocabulary_key(ds, store.root, cfg)
    before, _ = ensure_vocabularies(ds, store.root, cfg)
    fake_describe(store, "s3", np.random.default_rng(3), scale=1e6)  # a test shape becomes an outlier
    store.vocabulary().unlink()  # learn again rather than reuse
    after, _ = ensure_vocabularies(ds, store.root, cfg)
    assert vocabulary_key(ds, store.root, cfg) == key
    for name in before:
        assert np.array_equal(before[name].words, after[name].words)
        assert before[name].sigma == after[name].sigma
    # The same outlier in a training shape does change the words: the check above can fail.
    fake_describe(store, "s2", np.random.default_rng(2), scale=1e6)
    moved, _ = ensure_vocabularies(ds, store.root, cfg)
    assert vocabulary_key(ds, store.root, cfg) != key
    assert not np.array_equal(moved["bof-wks"].words, before["bof-wks"].words)
    art = read_artefact(store.vocabulary(), "vocabulary")
    assert art.attrs["info"]["train"] == ["s0", "s2", "s4"]
