"""Choices on held-out folds (docs/method.md §16): folds by hand, planted descriptors, Fisher's direction."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.retrieval.discriminant import choose_discriminant, fit_discriminant, standardizer
from owks_cli.core.retrieval.distances import pairwise_distances
from owks_cli.core.retrieval.folds import fold_means, setting_name, stratified_folds
from owks_cli.core.retrieval.fusion import cross_validated_fusion, robust_scales
from owks_cli.core.retrieval.metrics import retrieval_metrics
from owks_cli.core.signatures.shapedna import choose_spectrum
from owks_cli.errors import ParameterError


def test_folds_spread_every_class_evenly_and_are_seeded():
    labels = np.repeat(["a", "b", "c"], [10, 7, 3])
    folds = stratified_folds(labels, 5, seed=1)
    assert folds.shape == (20,) and set(folds) <= set(range(5))
    for c, size in (("a", 10), ("b", 7), ("c", 3)):
        counts = np.bincount(folds[labels == c], minlength=5)
        assert counts.max() - counts.min() <= 1 and counts.sum() == size
    # a class of at most k shapes: each in a fold of its own (leave-one-out within the class)
    assert len(set(folds[labels == "c"])) == 3
    np.testing.assert_array_equal(folds, stratified_folds(labels, 5, seed=1))
    assert not np.array_equal(folds, stratified_folds(labels, 5, seed=2))


def test_fold_means_by_hand():
    values = np.array([1.0, 0.0, np.nan, 0.5, 1.0])
    folds = np.array([0, 0, 1, 1, 2])
    assert fold_means(values, folds) == [0.5, 0.5, 1.0]


@pytest.mark.parametrize("call, match", [
    (lambda: stratified_folds(np.array(["a"]), 5), "at least 2 labels"),
    (lambda: stratified_folds(np.array(["a", "b"]), 1), "k"),
])
def test_fold_refusals(call, match):
    with pytest.raises(ParameterError, match=match):
        call()


def _weyl(n_shapes: int, k: int = 300) -> np.ndarray:
    """Spectra of unit-area shapes by Weyl's law, lambda_i = 4 pi i, lambda_0 = 0: (n_shapes, k)."""
    return np.tile(np.r_[0.0, 4 * np.pi * np.arange(1, k)], (n_shapes, 1))


def test_the_spectrum_length_is_short_when_the_tail_is_noise_and_long_when_it_carries_the_classes():
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(6), 8)
    folds = stratified_folds(labels, 4, seed=0)
    codes = labels[:, None] / 6.0
    head = _weyl(48)
    head[:, 1:11] *= 1 + 0.05 * codes  # the classes in the first 10 eigenvalues
    head[:, 11:] *= 1 + 0.05 * rng.standard_normal((48, 289))  # the rest noise
    short = choose_spectrum(list(np.sort(head, axis=1)), labels, folds)
    assert short.setting[0] <= 20
    tail = _weyl(48)
    tail[:, 1:150] *= 1 + 0.05 * rng.standard_normal((48, 149))  # noise first
    tail[:, 150:] *= 1 + 0.05 * codes  # the classes in the tail only
    long = choose_spectrum(list(np.sort(tail, axis=1)), labels, folds)
    assert long.setting[0] >= 200
    assert long.estimates[setting_name(long.setting)] == max(long.estimates.values())


def _planted(n_per_class: int = 6, classes: int = 5, seed: int = 0):
    """Two informative descriptors of different quality and one of pure noise: (3, N, N) distances, labels."""
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(classes), n_per_class)
    centres = rng.standard_normal((classes, 6))
    good = centres[labels] + 0.4 * rng.standard_normal((labels.size, 6))
    fair = centres[labels][:, ::-1] + 0.8 * rng.standard_normal((labels.size, 6))
    noise = rng.standard_normal((labels.size, 6))
    return np.stack([pairwise_distances(X, "l1") for X in (good, fair, noise)]), labels


def _equal_fit(Ds, labels, scales, copies=None):
    return np.ones(len(scales)), None


def test_a_noise_descriptor_gets_weight_zero():
    Ds, labels = _planted()
    folds = stratified_folds(labels, 3, seed=0)
    scales = robust_scales(Ds, np.arange(labels.size))
    choice = cross_validated_fusion(Ds, ["good", "fair", "noise"], labels, scales, folds, _equal_fit)
    assert choice.weights[2] == 0.0 and "noise" in choice.left_out
    assert choice.weights.sum() > 0 and set(choice.kept) <= {"good", "fair"}


def test_the_fusion_is_refitted_on_every_training_shape_and_a_blend_needs_the_folds():
    # two complementary descriptors (each tells apart half of the classes), so that both are kept
    rng = np.random.default_rng(2)
    labels = np.repeat(np.arange(6), 6)
    onehot = np.eye(6)[labels]
    halves = [onehot * np.r_[np.ones(3), np.zeros(3)], onehot * np.r_[np.zeros(3), np.ones(3)]]
    Ds = np.stack([pairwise_distances(h + 0.15 * rng.standard_normal(h.shape), "l1") for h in halves] +
                  [pairwise_distances(rng.standard_normal((36, 6)), "l1")])
    folds = stratified_folds(labels, 3, seed=0)
    scales = robust_scales(Ds, np.arange(labels.size))
    seen = []

    def fit(Ds_fit, labels_fit, sc, copies):
        assert copies is None
        seen.append(labels_fit.size)
        return np.ones(len(sc)), "fitted"

    # a "learnt" metric that is the noise descriptor: the folds must give it no share
    calls = []

    def learnt(mask):
        calls.append(int(mask.sum()))
        return Ds[2]

    choice = cross_validated_fusion(Ds[:2], ["left", "right"], labels, scales[:2], folds, fit, learnt=learnt)
    assert choice.kept == ["left", "right"] and choice.chosen == "fusion"
    # one fit per fold on the other folds' shapes, then one on every training shape
    assert seen == [int((folds != f).sum()) for f in range(3)] + [labels.size]
    assert calls == [int((folds != f).sum()) for f in range(3)] + [labels.size]
    assert choice.fit == "fitted" and choice.blend == 0.0 and choice.weights[-1] == 0.0


def test_fisher_direction_for_two_classes():
    rng = np.random.default_rng(3)
    cov = np.array([[2.0, 0.6, 0.0], [0.6, 1.0, 0.3], [0.0, 0.3, 0.5]])
    A = rng.multivariate_normal([0, 0, 0], cov, 40)
    B = rng.multivariate_normal([1.0, -0.5, 0.8], cov, 40)
    Z, labels = np.vstack([A, B]), np.repeat([0, 1], 40)
    proj = fit_discriminant(Z, labels, rank=3, shrinkage=0.0)
    within = np.cov(A.T, bias=True) + np.cov(B.T, bias=True)
    fisher = np.linalg.solve(within, B.mean(0) - A.mean(0))
    p = proj.P[:, 0]
    assert proj.P.shape == (3, 1)
    assert abs(p @ fisher) / (np.linalg.norm(p) * np.linalg.norm(fisher)) == pytest.approx(1.0, abs=1e-10)


def test_standardised_blocks_weigh_the_same_whatever_their_width():
    rng = np.random.default_rng(0)
    wide, narrow = 100 * rng.standard_normal((30, 50)), rng.standard_normal((30, 2))
    std = standardizer([wide, narrow], np.arange(30))
    Z = std(np.hstack([wide, narrow]))
    assert np.sum(Z[:, :50].var(axis=0)) == pytest.approx(1.0) and np.sum(Z[:, 50:].var(axis=0)) == pytest.approx(1.0)


def test_the_discriminant_finds_classes_hidden_under_larger_nuisance_variance():
    rng = np.random.default_rng(1)
    labels = np.repeat(np.arange(5), 8)
    signal = np.eye(5)[labels] + 0.2 * rng.standard_normal((40, 5))
    nuisance = 5 * rng.standard_normal((40, 20))
    Z = standardizer([np.hstack([signal, nuisance])], np.arange(40))(np.hstack([signal, nuisance]))
    folds = stratified_folds(labels, 4, seed=0)
    choice = choose_discriminant(Z, labels, folds)
    assert choice.ft[setting_name(choice.setting)] > retrieval_metrics(pairwise_distances(Z, "l2"),
                                                                       labels)["FT"] + 0.2


def test_a_component_whose_absence_only_ties_stays_and_a_tie_with_one_alone_keeps_that_one():
    from owks_cli.core.retrieval.folds import pooled_mean, query_scores
    from owks_cli.core.retrieval.fusion import _eliminate
    from owks_cli.core.retrieval.metrics import Queries

    # every subset retrieves the training shapes perfectly: the elimination leaves nothing out on such a split...
    rng = np.random.default_rng(4)
    labels = np.repeat(np.arange(4), 5)
    Ds = np.stack([pairwise_distances(np.eye(4)[labels] + 0.01 * rng.standard_normal((20, 4)), "l1")
                   for _ in range(3)])
    scales = robust_scales(Ds, np.arange(20))
    scaled, queries = Ds / scales[:, None, None], Queries(labels)
    kept, steps = _eliminate(lambda subset: pooled_mean(query_scores(scaled[subset].mean(axis=0), queries,
                                                                     "ft+dcg")[0]), ["a", "b", "c"])
    assert kept == [0, 1, 2] and steps == []
    # ...and the fusion, which scores no better than its first component alone, gives way to it
    choice = cross_validated_fusion(Ds, ["a", "b", "c"], labels, scales, stratified_folds(labels, 3, seed=0),
                                    _equal_fit)
    assert choice.chosen == "a alone" and choice.weights.tolist() == [1.0, 0.0, 0.0]


def test_the_metric_is_chosen_by_the_training_queries():
    from owks_cli.core.retrieval.folds import choose_metric

    rng = np.random.default_rng(6)
    labels = np.repeat(np.arange(5), 6)
    # one strong coordinate carries the classes, fifty weak ones are noise: l2 weighs the strong one, l1 the many
    X = np.c_[3.0 * labels, 0.3 * rng.standard_normal((30, 50))]
    folds = stratified_folds(labels, 3, seed=0)
    choice = choose_metric(X, labels, folds, ("l1", "l2"))
    assert choice.setting == ("l2",) and choice.estimates["l2"] > choice.estimates["l1"]
    # equal estimates: the first candidate
    assert choose_metric(np.eye(5)[labels], labels, folds, ("l2", "l1")).setting == ("l2",)


def test_copies_turn_the_metric_towards_the_one_that_survives_them():
    from owks_cli.core.retrieval.folds import choose_metric

    rng = np.random.default_rng(8)
    labels = np.repeat(np.arange(5), 6)
    X = 3.0 * np.eye(5)[labels] + 0.05 * rng.standard_normal((30, 5))
    folds = stratified_folds(labels, 3, seed=0)
    clean = choose_metric(X, labels, folds, ("l2", "l1"))
    assert clean.estimates["l2"] == clean.estimates["l1"] == 1.0 and clean.setting == ("l2",)
    # each copy has the next class's value spiked by 4.5: in l2 the copy is then nearer that class than its own
    # (3.35 against 4.5), in l1 as near to both (4.5), so l1 keeps about half of the copies' class mates first
    source = np.arange(30)
    spiked = X.copy()
    spiked[source, (labels + 1) % 5] += 4.5
    robust = choose_metric(X, labels, folds, ("l2", "l1"), copies=(spiked, source))
    assert robust.setting == ("l1",) and robust.estimates["l1"] > robust.estimates["l2"]
    # the FT reported is the training queries' alone; the fold scores weigh the copies in
    assert robust.ft == clean.ft and len(robust.fold_scores) == 3


def test_a_value_far_outside_the_training_range_is_clipped_at_six_deviations():
    from owks_cli.core.retrieval.discriminant import CLIP

    rng = np.random.default_rng(7)
    train = rng.standard_normal((40, 4))
    std = standardizer([train], np.arange(40))
    outlier = train.mean(axis=0) + 200 * train.std(axis=0) * np.array([1.0, -1.0, 0.0, 0.0])
    z = std(outlier[None])[0] * np.sqrt(4)  # back in training deviations
    np.testing.assert_allclose(z[:2], [CLIP, -CLIP])
    np.testing.assert_allclose(std(train) * 2, (train - train.mean(0)) / train.std(0))  # inside: unchanged


def test_copies_with_a_nuisance_teach_the_discriminant_to_ignore_it():
    from owks_cli.core.retrieval.metrics import external_query_metrics

    rng = np.random.default_rng(8)
    labels = np.repeat(np.arange(4), 6)
    Z = np.c_[np.eye(4)[labels] + 0.1 * rng.standard_normal((24, 4)), 0.05 * rng.standard_normal((24, 2))]
    Z[:, 4] += 0.3 * labels  # the nuisance direction happens to follow the classes on the clean shapes
    shift = np.zeros(6)
    shift[4] = 3.0  # a scanner moves queries along it
    queries = Z + shift + 0.05 * rng.standard_normal(Z.shape)
    copies = Z + shift * rng.choice([-1.0, 1.0], (24, 1))  # each training shape once, perturbed
    folds = stratified_folds(labels, 3, seed=0)
    plain = choose_discriminant(Z, labels, folds)
    taught = choose_discriminant(Z, labels, folds, extra=(copies, labels, folds))

    def ft(choice, extra):
        rows, lab = (np.vstack([Z, extra]), np.r_[labels, labels]) if extra is not None else (Z, labels)
        proj = fit_discriminant(rows, lab, *choice.setting)
        D = np.linalg.norm(proj(queries)[:, None] - proj(Z)[None], axis=2)
        return np.nanmean(external_query_metrics(D, labels, labels)[0]["FT"])

    assert ft(taught, copies) > ft(plain, None) + 0.2


def _fragile_and_robust(seed: int = 7):
    """A sharp component that a perturbation scrambles and a blunter one that survives it: distances among 30
    training shapes (2, 30, 30), one perturbed copy of each shape (2, 30, 30: copy to shape), labels."""
    from owks_cli.core.retrieval.distances import cross_distances

    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(5), 6)
    sharp = rng.standard_normal((5, 8))[labels] + 0.3 * rng.standard_normal((30, 8))
    blunt = rng.standard_normal((5, 8))[labels] + 0.7 * rng.standard_normal((30, 8))
    copies = [sharp + 3.0 * rng.standard_normal(sharp.shape), blunt + 0.2 * rng.standard_normal(blunt.shape)]
    Ds = np.stack([pairwise_distances(X, "l1") for X in (sharp, blunt)])
    Dc = np.stack([cross_distances(C, X, "l1") for C, X in zip(copies, (sharp, blunt))])
    return Ds, Dc, labels


def test_copies_turn_the_fusion_towards_what_survives_them():
    from owks_cli.core.retrieval.fusion import Copies, fused_distance
    from owks_cli.core.retrieval.metrics import external_query_metrics

    Ds, Dc, labels = _fragile_and_robust()
    folds = stratified_folds(labels, 3, seed=0)
    scales = robust_scales(Ds, np.arange(30))
    source = np.arange(30)

    def copies_ft(choice):
        D = fused_distance(Dc, scales, choice.weights)
        return float(np.nanmean(external_query_metrics(D, labels[source], labels)[0]["FT"]))

    clean = cross_validated_fusion(Ds, ["sharp", "blunt"], labels, scales, folds, _equal_fit)
    robust = cross_validated_fusion(Ds, ["sharp", "blunt"], labels, scales, folds, _equal_fit,
                                    copies=Copies(Dc, source))
    # on clean queries the sharp component wins alone; with the copies counted, the blunt one, which survives them,
    # enters with at least the sharp one's weight
    assert clean.chosen == "sharp alone" and robust.weights[1] >= robust.weights[0] > 0
    assert copies_ft(robust) > copies_ft(clean) + 0.2
    # equal weights in every fold: the held-out copies' FT is that of the refitted weights
    assert np.isnan(clean.copies_ft) and robust.copies_ft == pytest.approx(copies_ft(robust))


def test_a_held_out_folds_copies_are_never_fitted_on():
    from owks_cli.core.retrieval.fusion import Copies

    Ds, Dc, labels = _fragile_and_robust(seed=8)
    folds = stratified_folds(labels, 3, seed=1)
    scales = robust_scales(Ds, np.arange(30))
    seen, learnt_masks = [], []

    def fit(Ds_fit, labels_fit, sc, copies):
        seen.append((Ds_fit.shape, copies.D.shape, copies.source.copy(), labels_fit.copy()))
        return np.ones(len(sc)), None

    def learnt(mask):
        learnt_masks.append(mask.copy())
        return np.vstack([Ds[1], Dc[1]])  # (t + a, t): the training shapes, then the copies

    cross_validated_fusion(Ds, ["sharp", "blunt"], labels, scales, folds, fit, learnt=learnt,
                           copies=Copies(Dc, np.arange(30)))
    assert len(seen) == 4  # one fit per fold, then one on every training shape
    for (shape, copy_shape, source, labels_fit), f in zip(seen, [0, 1, 2, None]):
        t_fit = int((folds != f).sum()) if f is not None else 30
        # the copies of the fitted shapes only (one each here), their sources renumbered among those shapes
        assert shape == (2, t_fit, t_fit) and copy_shape == (2, t_fit, t_fit)
        assert sorted(source.tolist()) == list(range(t_fit)) and labels_fit.size == t_fit
    assert [int(m.sum()) for m in learnt_masks][:3] == [int((folds != f).sum()) for f in range(3)]


def test_equal_estimates_go_to_the_setting_of_the_wider_margin():
    # two complementary components, each telling apart half of the classes: neither alone retrieves every class
    # mate first, their fusion does, and so does every blend with a learnt metric that separates the classes more
    # widely; the estimates all saturate at 1 and only the margin still tells the blends apart
    rng = np.random.default_rng(5)
    labels = np.repeat(np.arange(6), 6)
    onehot = np.eye(6)[labels]
    halves = [onehot * np.r_[np.ones(3), np.zeros(3)], onehot * np.r_[np.zeros(3), np.ones(3)]]
    Ds = np.stack([pairwise_distances(h + 0.02 * rng.standard_normal(h.shape), "l1") for h in halves])
    wide = pairwise_distances(3 * onehot + 0.02 * rng.standard_normal(onehot.shape), "l1")
    folds = stratified_folds(labels, 3, seed=0)
    scales = robust_scales(Ds, np.arange(labels.size))
    choice = cross_validated_fusion(Ds, ["left", "right"], labels, scales, folds, _equal_fit, learnt=lambda m: wide)
    blends = choice.estimates["blend"]
    assert set(blends.values()) == {1.0} and max(choice.estimates["alone"].values()) < 1.0
    margins = choice.estimates["blend margin"]
    assert margins[1.0] > margins[0.0] > 0
    assert choice.blend == max(margins, key=margins.get) and choice.blend > 0


def test_copies_whose_first_eigenvalues_move_lengthen_the_spectrum():
    # the classes are in the first 150 eigenvalues; the clean training shapes are told apart by the first 10 already,
    # the copies' first 10 are shifted (as a cut shifts a spectrum's start): with the copies the folds compare more
    rng = np.random.default_rng(1)
    labels = np.repeat(np.arange(6), 8)
    folds = stratified_folds(labels, 4, seed=0)
    spectra = _weyl(48)
    spectra[:, 1:150] *= 1 + 0.05 * labels[:, None] / 6.0
    spectra = np.sort(spectra, axis=1)
    clean = choose_spectrum(list(spectra), labels, folds)
    assert clean.setting == (10, "l1")
    source = np.arange(48)
    copies = spectra.copy()
    copies[:, 1:11] *= 1 + 0.1 * rng.standard_normal((48, 10))
    copies = np.sort(copies, axis=1)
    robust = choose_spectrum(list(spectra), labels, folds, copies=(list(copies), source))
    assert robust.setting[0] > 10 and robust.estimates[setting_name(robust.setting)] > robust.estimates["10/l1"]
    # a copy's spectrum shorter than the training shapes' bounds the lengths tried
    short = choose_spectrum(list(spectra), labels, folds, copies=(list(copies[:, :100]), source))
    assert max(int(k.split("/")[0]) for k in short.estimates) == 99


def test_copies_get_shapedna_rows_at_the_chosen_length_or_are_left_out():
    from owks_cli.stages.augment import Augmented, with_shapedna

    spectra = [_weyl(1, 60)[0], _weyl(1, 30)[0], _weyl(1, 60)[0]]
    aug = Augmented({"sihks": np.arange(6.0).reshape(3, 2)}, np.array([4, 7, 9]),
                    {"copies": 3, "failed": ["copy x: unreadable"]}, spectra)
    done = with_shapedna(aug, 40, "scaled")
    assert done.source.tolist() == [4, 9] and done.rows["sihks"].tolist() == [[0, 1], [4, 5]]
    assert done.rows["shapedna"].shape == (2, 40) and done.record["copies"] == 2
    assert done.record["failed"] == ["copy x: unreadable",
                                     "copy 1 of training shape 7: fewer than 40 nonzero eigenvalues"]
