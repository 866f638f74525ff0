"""Bag-of-features vocabularies (docs/method.md §13), learnt from the training shapes' signatures only.

``W/retrieval/vocabulary.h5`` holds, per descriptor ``bof-wks`` (multi-scale WKS) and ``bof-hks`` (HKS), the
words, the feature standardisation and the assignment width. Its key names the training shapes' describe
keys and nothing of the test shapes, so a test shape cannot change a vocabulary.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.config import Config
from owks_cli.core.retrieval.bag_of_features import Vocabulary, bof_features, learn_vocabulary
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import artefact_key, make_key, read_artefact, write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.store import Store
from owks_cli.parallel import run_tasks
from owks_cli.stages.describe import read_described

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


def _features_task(workdir: Path, mesh_id: str, samples: int, columns: int, j: int) -> tuple[int, dict]:
    """The bag features of ``samples`` stride-sampled vertices of one training shape, per bag descriptor."""
    derived = read_described(workdir, mesh_id).signatures
    out = {}
    for name, sig in BOF_SIGNATURES.items():
        values = derived[sig]
        step = max(1, len(values) // samples)
        out[name] = bof_features(values[::step][:samples], columns)
    return j, out


def ensure_vocabularies(ds: Dataset, workdir: Path, cfg: Config) -> tuple[dict[str, Vocabulary], float]:
    """The vocabularies of :data:`BOF_SIGNATURES` and the seconds learning them took (when they were learnt, for
    a reused artefact too): reused when the key matches, else learnt.

    Each training shape gives ``cfg.bof.samples`` vertices (an even stride through its vertex order,
    deterministic) to the k-means.
    """
    store = Store(workdir)
    path = store.vocabulary()
    key = vocabulary_key(ds, workdir, cfg)
    if artefact_key(path, "vocabulary") == key:
        try:
            art = read_artefact(path, "vocabulary", key=key)
            words = {name: Vocabulary(art[name]["words"], art[name]["mean"], art[name]["scale"],
                                      float(art[name]["sigma"])) for name in BOF_SIGNATURES}
            return words, art.attrs["info"].get("seconds", 0.0)
        except ArtefactError:
            pass  # a corrupt vocabulary is learnt again below
    t0 = time.perf_counter()
    b = cfg.bof
    train = training_shapes(ds)
    parts = dict(run_tasks(_features_task, [(workdir, ds.ids[i], b.samples, b.columns, j) for j, i in enumerate(train)],
                           jobs=cfg.jobs, backend=cfg.backend, scheduler=cfg.scheduler, desc="vocabulary"))
    # In the training order whatever order the workers finished in: k-means++ draws its seeds by index.
    samples = {name: [parts[j][name] for j in range(len(train))] for name in BOF_SIGNATURES}
    # One k-means per thread, each with its own seeded generator (SHREC'11's two: 21.6 s one after the other, 15.2 s).
    with threadpool_limits(limits=1), ThreadPoolExecutor(max(1, min(cfg.jobs, len(samples)))) as pool:
        learnt = pool.map(lambda parts: learn_vocabulary(np.concatenate(parts), b.words, seed=b.seed), samples.values())
        vocabularies = dict(zip(samples, learnt))
    datasets = {}
    for name, v in vocabularies.items():
        datasets |= {f"{name}/words": v.words, f"{name}/mean": v.mean, f"{name}/scale": v.scale,
                     f"{name}/sigma": np.float64(v.sigma)}
    seconds = round(time.perf_counter() - t0, 3)
    write_artefact(path, "vocabulary", key, datasets, params={"bof": cfg.view("bof")},
                   info={"train": [ds.ids[i] for i in training_shapes(ds)], "seconds": seconds})
    return vocabularies, seconds
