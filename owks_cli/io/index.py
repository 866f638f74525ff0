"""The collection's frozen index, ``W/index.h5``: everything that places a new shape among the collection's.

Written by the retrieve stage beside ``distances.h5`` (same key) and read by ``owks query`` and ``owks add``:

- the parameters every per-shape step used (the whole config but the run's own settings: paths and workers),
  so a query is described exactly as the collection's shapes were;
- per descriptor, the database matrix ``X/<name>`` (N, length) in float32, its metric, its histograms' block
  length and shared bin ranges ``range/<name>`` (c, 2);
- the bag-of-features vocabularies, the fusion's components, weights and robust scales, the ShapeDNA length,
  the alphas of the OWKS protocols and the descriptors that repeat another (aliases);
- the learnt metric's standardisation ``learnt/mean``, ``learnt/scale``, ``learnt/bound`` (d,) and projection
  ``learnt/center``
  (d,), ``learnt/P`` (d, q), with its input descriptors in ``info["learnt"]``;
- ``ids``, ``labels`` ("" for a shape added without one), ``sha256`` of each mesh file and ``added`` (1 for
  the shapes ``owks add`` appended, which no tuning saw).

Plain HDF5: every dataset has a ``description``; ``params`` and ``info`` are JSON attributes. It is read without
any per-mesh artefact. ``owks-paper`` is not in it: it describes each shape with its own class's alpha, which a
query does not have.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from owks_cli.config import Config, config_from_plain, histogram_block, result_settings
from owks_cli.core.retrieval.bag_of_features import Vocabulary
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import artefact_key, leaves, read_artefact, write_artefact
from owks_cli.io.store import Store

#: The learnt metric's arrays (:mod:`owks_cli.core.retrieval.discriminant`).
LEARNT_PARTS = ("mean", "scale", "bound", "center", "P")
#: What a query cannot be given, and why.
NOT_FOR_QUERIES = {"owks-paper": "it describes each shape with its own class's alpha, which a query does not have"}


@dataclass
class Index:
    """A loaded ``index.h5`` (see the module docstring)."""

    path: Path
    key: str
    cfg: Config  #: the frozen parameters (workdir, jobs and paths are the defaults: the caller sets them)
    ids: list[str]
    labels: list[str]
    sha256: list[str]
    added: np.ndarray  #: (N,) bool
    X: dict[str, np.ndarray]
    ranges: dict[str, tuple[np.ndarray, np.ndarray]]
    vocabularies: dict[str, Vocabulary]
    info: dict = field(default_factory=dict)

    @functools.cached_property
    def label_array(self) -> np.ndarray:
        """:attr:`labels` as a numpy array (ranking against a large collection compares them at once)."""
        return np.array(self.labels)

    @functools.cached_property
    def labelled(self) -> np.ndarray:
        """(N,) bool: the shapes with a class (``owks add`` may append some without)."""
        return self.label_array != ""

    @property
    def descriptors(self) -> list[str]:
        """Every name a query can be ranked by: the computed descriptors, their aliases and ``owks-fused``."""
        names = set(self.X) | set(self.info["aliases"]) | ({"owks-fused"} if self.info.get("fusion") else set())
        return sorted(names - set(NOT_FOR_QUERIES), key=lambda n: (not n.startswith("owks"), n))

    def resolve(self, name: str) -> str:
        """The descriptor computed for ``name`` (an alias names the one it repeats)."""
        return self.info["aliases"].get(name, name)


def write_index(workdir: Path, key: str, retrieval: dict, info: dict, protocols: dict[str, object],
                sha256: list[str], vocabularies: dict[str, Vocabulary], cfg: Config) -> Path:
    """Write ``W/index.h5`` under the retrieval ``key`` from the retrieve stage's datasets (``retrieval``: ids,
    labels, ``X/*``, ``range/*``) and info, the OWKS ``protocols``' alphas, the collection files' ``sha256`` and
    the vocabularies (:func:`append_rows` adds shapes to it)."""
    store = Store(workdir)
    n = len(retrieval["ids"])
    datasets = {"ids": np.array([str(i) for i in retrieval["ids"]]),
                "labels": np.array([str(c) for c in retrieval["labels"]]),
                "sha256": np.array(sha256), "added": np.zeros(n, np.uint8)}
    X, ranges = retrieval["X"], retrieval.get("range", {})
    # owks-fused has no matrix of its own; owks-paper is not for queries
    x_names = [name for name in info["descriptors"] if name in X and name not in NOT_FOR_QUERIES]
    # float32: half the memory and bandwidth of a large collection's ranking; a query's distances then equal the
    # collection's own to float32 rounding
    datasets |= {f"X/{name}": np.asarray(X[name], np.float32) for name in x_names}
    datasets |= {f"range/{name}": ranges[name] for name in x_names if name in ranges}
    for bag, voc in vocabularies.items():
        datasets |= {f"vocabulary/{bag}/words": voc.words, f"vocabulary/{bag}/mean": voc.mean,
                     f"vocabulary/{bag}/scale": voc.scale, f"vocabulary/{bag}/sigma": np.float64(voc.sigma)}
    learnt = retrieval.get("learnt")
    if learnt is not None:
        datasets |= {f"learnt/{part}": learnt[part] for part in LEARNT_PARTS}
    fusion = info.get("fusion")
    if fusion:
        tuned = read_artefact(store.fusion(), "fusion", key=key)
        datasets |= {"fusion/weights": tuned["weights"], "fusion/scales": tuned["scales"]}
    blocks = {name: histogram_block(name, cfg) if name in ranges else None for name in x_names}
    index_info = {
        "descriptors": x_names, "metrics": {name: info["metrics"][name] for name in x_names}, "blocks": blocks,
        "aliases": {a: b for a, b in info["aliases"].items() if a not in NOT_FOR_QUERIES},
        "describe_alpha": info["describe_alpha"], "shapedna_n": info["shapedna_n"],
        "protocols": {p: a for p, a in protocols.items() if p not in NOT_FOR_QUERIES},
        "fusion": {"components": fusion["components"], "weights": fusion["weights"]} if fusion else None,
        "learnt": {"inputs": info["selection"]["lda"]["inputs"]} if learnt is not None else None,
        "label_rule": info["label_rule"], "n_collection": n, "added": [],
        "not_for_queries": NOT_FOR_QUERIES, "retrieval_key": key,
    }
    return write_artefact(store.index(), "index", key, datasets, params={"config": result_settings(cfg)},
                          info=index_info)


def append_rows(index: Index, entries: list[dict], rows: list[dict[str, np.ndarray]]) -> Path:
    """Rewrite ``index.h5`` with shapes appended after its rows: ``entries`` (``id``, ``label``, ``sha256``, ``key``,
    ``source``: what ``info["added"]`` lists) and their descriptor ``rows``; nothing else changes."""
    art = read_artefact(index.path, "index", key=index.key)
    flat = dict(leaves(art))
    flat["ids"] = np.array([*index.ids, *(e["id"] for e in entries)])
    flat["labels"] = np.array([*index.labels, *(e["label"] for e in entries)])
    flat["sha256"] = np.array([*index.sha256, *(e["sha256"] for e in entries)])
    flat["added"] = np.r_[index.added.astype(np.uint8), np.ones(len(entries), np.uint8)]
    for name in index.X:
        flat[f"X/{name}"] = np.concatenate([index.X[name], *(r[name][None] for r in rows)]).astype(np.float32)
    info = dict(art.attrs["info"], added=[*art.attrs["info"]["added"], *entries])
    return write_artefact(index.path, "index", index.key, flat, params=art.attrs["params"], info=info)


def index_key(workdir: Path) -> str | None:
    """The key of a readable ``W/index.h5`` (the retrieval key it was built for), else None."""
    return artefact_key(Store(workdir).index(), "index")


def read_index(workdir: Path) -> Index:
    """The verified ``W/index.h5`` of a work folder.

    Raises
    ------
    ArtefactError
        No index (the message says how to build one), or a corrupt one, or rows that do not match the ids.
    """
    path = Store(workdir).index()
    if not path.exists():
        hint = ("it was built by an older owks: rerun `owks retrieve` or `owks run` to write it"
                if Store(workdir).retrieval().exists() else "run `owks run CONFIG` or `owks retrieve DATASET` first")
        raise ArtefactError(f"{path}: no index of a collection here ({hint})")
    art = read_artefact(path, "index")
    info = art.attrs["info"]
    n = len(art["ids"])
    X = {name: np.ascontiguousarray(rows, np.float32) for name, rows in art.get("X", {}).items()}
    for name, rows in X.items():
        if rows.ndim != 2 or rows.shape[0] != n:
            raise ArtefactError(f"{path}: X/{name} has shape {rows.shape}, expected ({n}, length)")
    missing = sorted(set(info["descriptors"]) - set(X))
    if missing:
        raise ArtefactError(f"{path}: missing descriptor matrices {', '.join(missing)}")
    ranges = {name: (r[:, 0], r[:, 1]) for name, r in art.get("range", {}).items()}
    vocabularies = {bag: Vocabulary(v["words"], v["mean"], v["scale"], float(v["sigma"]))
                    for bag, v in art.get("vocabulary", {}).items()}
    if info.get("learnt"):
        info["learnt"] |= {part: np.asarray(art["learnt"][part], float) for part in LEARNT_PARTS}
    if info.get("fusion"):
        info["fusion"] |= {"weights_array": np.asarray(art["fusion"]["weights"], float),
                           "scales_array": np.asarray(art["fusion"]["scales"], float)}
    cfg = config_from_plain(art.attrs["params"]["config"], str(path))
    return Index(path, art.attrs["key"], cfg, [str(i) for i in art["ids"]], [str(c) for c in art["labels"]],
                 [str(s) for s in art["sha256"]], np.asarray(art["added"], bool), X, ranges, vocabularies, info)
