"""The training split's choices read no test label (docs/method.md §16)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from owks_cli.core.retrieval.distances import pairwise_distances


def test_no_choice_reads_a_test_label(tmp_path: Path):
    """The stage's chain (folds, ShapeDNA, lda, fusion) on a collection and on the same one with its test labels
    shuffled: every choice and weight the same."""
    from owks_cli.config import load_config
    from owks_cli.io.dataset import Dataset
    from owks_cli.stages.fusion import fuse
    from owks_cli.stages.selection import choose_metrics, choose_shapedna, learn_metric, training_folds

    rng = np.random.default_rng(5)
    labels = [f"c{c}" for c in np.repeat(np.arange(4), 6)]
    train, test = np.arange(0, 24, 2), np.arange(1, 24, 2)
    X = {n: rng.standard_normal((24, 4)) + np.repeat(np.arange(4), 6)[:, None] * s
         for n, s in (("shapedna", 1.0), ("sihks", 0.5), ("gps", 0.0), ("bof-hks", 0.3))}
    weyl = np.r_[0.0, 4 * np.pi * np.arange(1, 300)]
    spectra = list(np.sort(weyl * (1 + 0.01 * rng.standard_normal((24, 300))), axis=1))
    cfg = load_config(overrides=["fusion.components=[shapedna, sihks, gps]", "mpso.runs=2", "mpso.iterations=4",
                                 "mpso.swarm_size=4", "selection.folds=3"])

    def choices(lab, folder):
        ds = Dataset([f"s{i}" for i in range(24)], [Path(f"s{i}.off") for i in range(24)], lab, "test", train, test)
        cv = training_folds(ds, cfg)
        n, metric, _ = choose_shapedna(spectra, cv, cfg, None)
        metrics, _ = choose_metrics({k: np.abs(x) for k, x in X.items()}, cv, cfg, {})
        learnt = learn_metric(X, list(X), cv, cfg)
        D = {n: pairwise_distances(x, "l1") for n, x in X.items()}
        folder.mkdir()
        _, summary = fuse(D, cv, folder, cfg, {}, "k", learnt)
        return cv, (n, metric, metrics, learnt.record["rank"], learnt.record["shrinkage"], summary["weights"],
                    summary["chosen"])

    shuffled = list(labels)
    for i, j in zip(test, rng.permutation(test)):
        shuffled[i] = labels[j]
    assert shuffled != labels
    cv, first = choices(labels, tmp_path / "a")
    assert set(cv.train.tolist()) == set(train.tolist()) and not set(cv.train.tolist()) & set(test.tolist())
    assert first[2].keys() == {"bof-hks"}  # a descriptor whose metric the folds chose
    assert first == choices(shuffled, tmp_path / "b")[1]


def test_augmented_copies_are_of_training_shapes_only_seeded_and_reused(tmp_path):
    from owks_cli.demo.generator import generate_dataset
    from owks_cli.io.artefacts import read_artefact

    from conftest import run_owks

    generate_dataset(tmp_path / "data", classes=["biped", "star"], poses=4, resolution=24)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: work\njobs: 2\neigen: {k: 30}\nkeypoints: {pictures: false}\n"
                   "mpso: {swarm_size: 4, iterations: 4, runs: 1}\nbaselines: {gps_pairs: 1000}\n"
                   "robustness: {augment: ['noise:1', 'holes:1']}\n")
    r = run_owks("run", cfg)
    assert r.returncode == 0, r.stderr
    w = tmp_path / "work"
    art = read_artefact(w / "retrieval" / "distances.h5", "retrieve", only=("ids", "train"))
    train = {int(i) for i in art["train"]}
    made = sorted((w / "augment" / "shapes").glob("*.ply"))
    assert len(made) == 2 * len(train)
    assert {int(p.stem.rsplit("-", 1)[1]) for p in made} == train  # no test shape is copied
    record = art.attrs["info"]["selection"]["lda"]["augment"]
    assert record["copies"] == 2 * len(train) and record["entries"] == ["noise:1", "holes:1"]
    # the same copies are the fusion's extra queries, scored held out
    fused = art.attrs["info"]["fusion"]["copies"]
    assert fused["copies"] == 2 * len(train) and 0.0 <= fused["cv_ft"] <= 1.0
    # and of ShapeDNA's and the descriptors' metric choices
    chosen = art.attrs["info"]["selection"]
    assert chosen["spectrum"]["copies"] == 2 * len(train)
    assert {r["copies"] for r in chosen["metrics"].values()} == {2 * len(train)}
    before = {p.name: p.read_bytes() for p in made}
    key = art.attrs["key"]
    (w / "retrieval" / "distances.h5").unlink()  # rebuilt: the copies come out the same, bit for bit
    assert run_owks("run", cfg).returncode == 0
    assert {p.name: p.read_bytes() for p in sorted((w / "augment" / "shapes").glob("*.ply"))} == before
    assert read_artefact(w / "retrieval" / "distances.h5", "retrieve", only=()).attrs["key"] == key
