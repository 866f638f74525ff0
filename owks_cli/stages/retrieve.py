"""The retrieve stage: descriptors of every shape over shared bin ranges, and their distance matrices.

``W/retrieval/distances.h5`` holds, per descriptor name, the histogram matrix ``X/<name>`` (N, b * c) and
the dissimilarity matrix ``D/<name>`` (N, N), with ``ids``, ``labels``, ``train`` and ``test``.

Descriptors: the baselines ``wks`` (alpha = 7 at e_1), ``wks-multiscale``, ``hks``, ``hks-multiscale``,
``sihks``, ``gps``; ``owks`` at the alpha ``describe`` used; and the protocols of docs/method.md §9 when their
optimisation results exist: ``owks-paper`` (each shape with its own class's alpha), ``owks-global``,
``owks-global-discriminative`` and ``owks-multi-alpha`` (every class's alpha, concatenated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from owks_cli.config import Config
from owks_cli.core.histogram import shared_ranges, weighted_histograms
from owks_cli.core.retrieval.distances import pairwise_distances
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import artefact_key, make_key, read_artefact, write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.store import Store
from owks_cli.stages.common import load_eigen

#: Values per shape and column pooled to find the shared bin range (a deterministic stride sample).
RANGE_SAMPLE = 4096
#: Per-vertex columns of the whole collection kept in memory between the two loops of build_retrieval.
KEEP_BYTES = 2 << 30


def _protocol_alphas(ds: Dataset, alphas: dict[str, float]) -> dict[str, object]:
    """Per protocol, either one alpha for everyone, a per-shape list, or the list of every class's alpha.

    A class that could not be tuned (fewer than 2 training shapes) takes the ``global`` alpha.
    """
    out: dict[str, object] = {}
    per_class = {c: alphas.get(c, alphas.get("global")) for c in ds.classes}
    if any(c in alphas for c in ds.classes) and None not in per_class.values():
        out["owks-paper"] = [per_class[c] for c in ds.labels]
        out["owks-multi-alpha"] = sorted(set(per_class[c] for c in ds.classes))
    for g in ("global", "global-discriminative"):
        if g in alphas:
            out[f"owks-{g}"] = alphas[g]
    return out


def _aliases(describe_alpha: float, protocols: dict[str, object]) -> dict[str, str]:
    """Descriptors that would repeat another one bit for bit, each mapped to the one computed: a protocol whose
    alpha is the one ``describe`` used is ``owks``; ``owks`` at alpha 7 is ``wks``."""
    out = {name: "owks" for name, a in protocols.items()
           if not isinstance(a, list) and float(a) == describe_alpha}
    if describe_alpha == STANDARD_ALPHA:
        out = {name: "wks" for name in out} | {"owks": "wks"}
    return out


def _columns(ds: Dataset, workdir: Path, i: int, protocols: dict[str, object], aliases: dict[str, str],
             describe_alpha: float) -> tuple[np.ndarray, list]:
    """Vertex areas (n,) and the (descriptor, values (n, c) or (p, 1), per-vertex?) triples of shape i; no
    column for the ``aliases``."""
    art = read_artefact(Store(workdir).mesh(ds.ids[i], "describe"), "describe")
    if art.attrs["params"]["alpha"] != describe_alpha:
        raise ArtefactError(f"{ds.ids[i]}: described at alpha {art.attrs['params']['alpha']}, the others at "
                            f"{describe_alpha}")
    cols = [("owks", art["owks"][:, None], True),
            ("wks", art["wks7"][:, None], True),
            ("wks-multiscale", art["wks_multiscale"], True),
            ("hks", art["hks"][:, :1], True),
            ("hks-multiscale", art["hks"], True),
            ("sihks", art["sihks"], True),
            ("gps", art["gps_distances"][:, None], False)]
    cols = [c for c in cols if c[0] not in aliases]
    protocols = {name: a for name, a in protocols.items() if name not in aliases}
    if protocols:
        eig = load_eigen(workdir, ds.ids[i])
        basis = Spectrum.from_eigen(eig["evals"], eig["evecs"], eig["mass"], art.attrs["params"]["n_energies"])
        for name, a in protocols.items():
            alpha = a[i] if name == "owks-paper" else a
            cols.append((name, basis.owks(np.atleast_1d(np.asarray(alpha, float))), True))
    return art["mass"], cols


def retrieval_key(ds: Dataset, workdir: Path, cfg: Config, alphas: dict[str, float], describe_alpha: float) -> str:
    parents = [artefact_key(Store(workdir).mesh(mid, "describe"), "describe") or "missing" for mid in ds.ids]
    params = {"histogram": cfg.view("histogram"), "metric": cfg.retrieval.metric, "ids": ds.ids,
              "labels": ds.labels, "alphas": alphas, "describe_alpha": describe_alpha, "split": cfg.view("split"), "gps_bins": cfg.baselines.gps_bins}
    return make_key("retrieve", params, parents=parents)


def build_retrieval(ds: Dataset, workdir: Path, cfg: Config, alphas: dict[str, float], describe_alpha: float,
                    progress: bool = True) -> Path:
    """Compute every descriptor's histograms and distances; reuse ``distances.h5`` when its key matches.

    ``describe_alpha`` is the alpha every mesh was described at (its ``owks``); a descriptor that would
    repeat another is not computed again but named in the info's ``aliases``.
    """
    path = Store(workdir).retrieval()
    key = retrieval_key(ds, workdir, cfg, alphas, describe_alpha)
    if artefact_key(path, "retrieve") == key:
        return path
    h = cfg.histogram
    protocols = _protocol_alphas(ds, alphas)
    aliases = _aliases(float(describe_alpha), protocols)
    # Pass 1: pooled samples of every column, for the bin ranges shared by the collection. The columns are kept
    # for pass 2 while they fit KEEP_BYTES (TOSCA's 81 meshes: ~0.4 GB); beyond, pass 2 reads them again
    # (SHREC'11 at ~9.5k vertices would need ~10 GB), so memory stays at one mesh's values.
    samples: dict[str, list[np.ndarray]] = {}
    kept: list | None = []
    for i in tqdm(range(len(ds.ids)), desc="ranges", unit="mesh", disable=not progress):
        mass, cols = _columns(ds, workdir, i, protocols, aliases, describe_alpha)
        for name, vals, _ in cols:
            step = max(1, len(vals) // RANGE_SAMPLE)
            samples.setdefault(name, []).append(np.asarray(vals[::step], float))
        if kept is not None and sum(v.nbytes for _, v, _ in cols) * len(ds.ids) <= KEEP_BYTES:
            kept.append((mass, cols))
        else:
            kept = None
    ranges = {name: shared_ranges(parts, h.quantile) for name, parts in samples.items()}  # (lo, hi), (c,) each
    # Pass 2: histograms over those ranges.
    again = (_columns(ds, workdir, i, protocols, aliases, describe_alpha) for i in range(len(ds.ids)))
    rows: dict[str, list[np.ndarray]] = {name: [] for name in ranges}
    for mass, cols in tqdm(kept if kept is not None else again, total=len(ds.ids), desc="histograms",
                           unit="mesh", disable=not progress):
        for name, vals, per_vertex in cols:
            bins = h.bins if per_vertex else cfg.baselines.gps_bins
            w = mass if (per_vertex and h.weighted) else None
            rows[name].append(weighted_histograms(np.asarray(vals, float), w, bins, *ranges[name]).ravel())
    datasets = {"ids": np.array(ds.ids), "labels": np.array(ds.labels), "train": ds.train, "test": ds.test}
    for name, r in rows.items():
        X = np.stack(r)
        datasets[f"X/{name}"] = X
        datasets[f"D/{name}"] = pairwise_distances(X, cfg.retrieval.metric)
        datasets[f"range/{name}"] = np.stack(ranges[name], axis=1)
    info = {"descriptors": sorted(rows), "alphas": alphas, "label_rule": ds.rule, "protocols": sorted(protocols),
            "aliases": aliases, "describe_alpha": describe_alpha, "passes": 1 if kept is not None else 2}
    write_artefact(path, "retrieve", key, datasets,
                   params={"histogram": cfg.view("histogram"), "metric": cfg.retrieval.metric}, info=info)
    return path
