"""Bag-of-features vocabularies (docs/method.md §13), learnt from the training shapes' signatures only.

``W/retrieval/vocabulary.h5`` holds, per descriptor ``bof-wks`` (multi-scale WKS) and ``bof-hks`` (HKS), the
words, the feature standardisation and the assignment width. Its key names the training shapes' describe
keys and nothing of the test shapes, so a test shape cannot change a vocabulary.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from owks_cli.config import Config
from owks_cli.core.retrieval.bag_of_features import Vocabulary, bof_features, learn_vocabulary
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import artefact_key, read_artefact, write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import make_key
from owks_cli.io.store import Store
from owks_cli.parallel import run_tasks

#: Bag-of-features descriptors and the describe.h5 signature each quantises.
BOF_SIGNATURES = {"bof-wks": "wks_multiscale", "bof-hks": "hks"}


def training_shapes(ds: Dataset) -> np.ndarray:
    """Indices the vocabulary learns from: the training split, or every shape when there is no split."""
    return ds.train if len(ds.train) else np.arange(len(ds.ids))


def vocabulary_key(ds: Dataset, workdir: Path, cfg: Config) -> str:
    store = Store(workdir)
    train = training_shapes(ds)
    parents = [artefact_key(store.mesh(ds.ids[i], "describe"), "describe") or "missing" for i in train]
    return make_key("vocabulary", {"bof": cfg.view("bof"), "train": [ds.ids[i] for i in train]}, parents=parents)


def bag_features(signatures: dict, samples: int, columns: int) -> dict[str, np.ndarray]:
    """The bag features of ``samples`` stride-sampled vertices of one shape (its ``read_described`` signatures),
    per bag descriptor."""
    out = {}
    for name, sig in BOF_SIGNATURES.items():
        values = signatures[sig]
        step = max(1, len(values) // samples)
        out[name] = bof_features(values[::step][:samples], columns)
    return out


def stored_vocabularies(workdir: Path, key: str) -> tuple[dict[str, Vocabulary], float] | None:
    """The vocabularies of ``W/retrieval/vocabulary.h5`` and the seconds learning them took, when its key is ``key``
    (:func:`vocabulary_key`) and it reads back whole; else None (a corrupt one is learnt again)."""
    path = Store(workdir).vocabulary()
    if artefact_key(path, "vocabulary") != key:
        return None
    try:
        art = read_artefact(path, "vocabulary", key=key)
    except ArtefactError:
        return None
    words = {name: Vocabulary(art[name]["words"], art[name]["mean"], art[name]["scale"], float(art[name]["sigma"]))
             for name in BOF_SIGNATURES}
    return words, art.attrs["info"].get("seconds", 0.0)


def _learn_task(name: str, samples: np.ndarray, words: int, seed: int) -> tuple[str, Vocabulary]:
    return name, learn_vocabulary(samples, words, seed=seed)


def learn_vocabularies(ds: Dataset, workdir: Path, cfg: Config, key: str, features: list[dict],
                       feature_seconds: float) -> tuple[dict[str, Vocabulary], float]:
    """Learn the vocabularies from the training shapes' :func:`bag_features` (in :func:`training_shapes` order:
    k-means++ draws its seeds by index) and store them under ``key`` (:func:`vocabulary_key`); also the seconds
    spent (``feature_seconds`` for the features, plus the k-means).

    Each training shape gives ``cfg.bof.samples`` vertices (an even stride through its vertex order, deterministic)
    to the k-means; ``retrieve`` computes them in its pass over the training shapes for the bin ranges.
    """
    t0 = time.perf_counter()
    b = cfg.bof
    # One k-means per worker, each with its own seeded generator: in processes their temporaries stay out of this
    # one, which holds the retrieval's range samples (on two threads here, SHREC'11's peak would be 2.34 GB, not 1.92).
    tasks = [(name, np.concatenate([f[name] for f in features]), b.words, b.seed) for name in BOF_SIGNATURES]
    learnt = dict(run_tasks(_learn_task, tasks, desc="vocabulary", unit="k-means", **cfg.workers))
    vocabularies = {name: learnt[name] for name in BOF_SIGNATURES}
    datasets = {}
    for name, v in vocabularies.items():
        datasets |= {f"{name}/words": v.words, f"{name}/mean": v.mean, f"{name}/scale": v.scale,
                     f"{name}/sigma": np.float64(v.sigma)}
    seconds = round(feature_seconds + time.perf_counter() - t0, 3)
    write_artefact(Store(workdir).vocabulary(), "vocabulary", key, datasets,
                   params={"bof": cfg.view("bof")},
                   info={"train": [ds.ids[i] for i in training_shapes(ds)], "seconds": seconds})
    return vocabularies, seconds
