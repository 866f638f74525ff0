"""The retrieve stage: every shape's global descriptors and their distance matrices.

``W/retrieval/distances.h5`` holds, per descriptor name, the descriptor matrix ``X/<name>`` (N, length) and
the dissimilarity matrix ``D/<name>`` (N, N), with ``ids``, ``labels``, ``train`` and ``test``.

Descriptors: the baselines ``wks`` (alpha = 7 at e_1), ``wks-multiscale``, ``hks``, ``hks-multiscale``,
``sihks``, ``gps``; ``owks`` at the alpha ``describe`` used; the protocols of docs/method.md §9 when their
optimization results exist: ``owks-paper`` (each shape with its own class's alpha), ``owks-global``,
``owks-global-discriminative`` and ``owks-multi-alpha`` (every class's alpha, concatenated); and those of
docs/method.md §13: ``shapedna`` (the spectrum), ``area`` (|log area ratio|: the shapes' sizes), ``bof-wks`` and
``bof-hks`` (bags of features), ``owks-fused``.

Nothing is learnt from a test shape: histogram bin ranges pool the training shapes' values, vocabularies and
fusion weights are learnt on them (every shape when the dataset has no split).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.config import Config, histogram_block
from owks_cli.core.histogram import shared_row_ranges
from owks_cli.core.retrieval.bag_of_features import Vocabulary
from owks_cli.core.retrieval.distances import cross_distances, pairwise_distances
from owks_cli.core.signatures.shapedna import shape_dna
from owks_cli.core.signatures.wks import STANDARD_ALPHA
from owks_cli.errors import OwksError
from owks_cli.io.artefacts import artefact_key, write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import make_key
from owks_cli.io.readers import read_described
from owks_cli.io.safe_names import RESERVED
from owks_cli.io.store import Store
from owks_cli.parallel import run_tasks
from owks_cli.stages.augment import augmented_rows, with_shapedna
from owks_cli.stages.fusion import components, fuse
from owks_cli.stages.rows import Shape, descriptor_rows, shape_inputs
from owks_cli.stages.selection import (
    LEARNT,
    NOT_INPUTS,
    choose_metrics,
    choose_shapedna,
    learn_metric,
    training_folds,
)
from owks_cli.stages.vocabulary import (
    BOF_SIGNATURES,
    bag_features,
    learn_vocabularies,
    stored_vocabularies,
    training_shapes,
    vocabulary_key,
)

#: Values per training shape and column pooled to find the shared bin range (a deterministic stride sample).
RANGE_SAMPLE = 4096


def protocol_alphas(ds: Dataset, alphas: dict[str, float]) -> tuple[dict[str, object], dict[str, str]]:
    """Per protocol, either one alpha for everyone, a per-shape list, or the list of every class's alpha; and,
    for each protocol left out, why.

    A class that could not be tuned (fewer than 2 training shapes) takes the ``global`` alpha.
    """
    out: dict[str, object] = {}
    skipped: dict[str, str] = {}
    per_class = {c: alphas.get(c, alphas.get("global")) for c in ds.classes}
    untuned = [c for c, a in per_class.items() if a is None]
    if not any(c in alphas for c in ds.classes) or untuned:
        why = (f"no optimize result for class{'es' if len(untuned) > 1 else ''} {', '.join(untuned[:5])}"
               f"{' ...' if len(untuned) > 5 else ''} (and no global alpha to stand in)" if untuned else
               "no class has an optimize result")
        for name in ("owks-paper", "owks-multi-alpha"):
            skipped[name] = f"{why}: run `owks optimize --all-classes --train-split`"
    else:
        out["owks-paper"] = [per_class[c] for c in ds.labels]
        out["owks-multi-alpha"] = sorted(set(per_class[c] for c in ds.classes))
    for g in RESERVED:  # the global targets
        if g in alphas:
            out[f"owks-{g}"] = alphas[g]
        else:
            skipped[f"owks-{g}"] = f"no {g} optimize result: run `owks optimize --global --train-split`"
    return out, skipped


def _aliases(describe_alpha: float, protocols: dict[str, object]) -> dict[str, str]:
    """Descriptors that would repeat another one bit for bit, each mapped to the one computed: a protocol whose
    alpha is the one ``describe`` used is ``owks``; ``owks`` at alpha 7 is ``wks``."""
    out = {name: "owks" for name, a in protocols.items()
           if not isinstance(a, list) and float(a) == describe_alpha}
    if describe_alpha == STANDARD_ALPHA:
        out = {name: "wks" for name in out} | {"owks": "wks"}
    return out


def _read_shape(ds: Dataset, workdir: Path, i: int, protocols: dict[str, object], aliases: dict[str, str],
                describe_alpha: float, vocabularies: dict[str, Vocabulary], cfg: Config) -> Shape:
    """Collection shape i's :func:`shape_inputs`, from its describe.h5."""
    paper = protocols.get("owks-paper")
    return shape_inputs(read_described(workdir, ds.ids[i]), ds.ids[i], protocols, aliases, describe_alpha,
                        vocabularies, cfg, paper_alpha=paper[i] if paper is not None else None)


def _samples_task(ds, workdir, protocols, aliases, describe_alpha, cfg, bof: bool, i: int) -> tuple[int, dict, tuple]:
    """Pass 1 of :func:`build_retrieval` for training shape i: each column's strided sample (``RANGE_SAMPLE`` values),
    as one row a column (:func:`shared_row_ranges`' layout), in the values' own precision (float32 for the multi-scale
    signatures, half the memory of 300 shapes' samples); with ``bof``, also its bag features for the vocabularies
    and the seconds they took (else None, 0)."""
    shape = _read_shape(ds, workdir, i, protocols, aliases, describe_alpha, {}, cfg)
    samples = {name: np.ascontiguousarray(vals[::max(1, len(vals) // RANGE_SAMPLE)].T)
               for name, (vals, _) in shape.columns.items()}
    if not bof:
        return i, samples, (None, 0.0)
    t0 = time.perf_counter()
    return i, samples, (bag_features(shape.signatures, cfg.bof.samples, cfg.bof.columns), time.perf_counter() - t0)


def _rows_task(ds, workdir, protocols, aliases, describe_alpha, vocabularies, cfg, ranges,
               i: int) -> tuple[int, tuple[dict, dict]]:
    """Pass 2 of :func:`build_retrieval` for shape i: its :func:`descriptor_rows`."""
    return i, descriptor_rows(_read_shape(ds, workdir, i, protocols, aliases, describe_alpha, vocabularies, cfg),
                              ranges, cfg)


def configured_metric(name: str, cfg: Config) -> str | None:
    """The metric a ``retrieval.metrics`` entry ``name=metric`` gives descriptor ``name``, else None."""
    return dict(item.split("=", 1) for item in cfg.retrieval.metrics).get(name)


def metric_of(name: str, cfg: Config) -> str:
    """The dissimilarity of descriptor ``name``: a ``retrieval.metrics`` entry ``name=metric``, else the
    spectrum's or the bags' own, else ``retrieval.metric``; ``area`` (a log) is always compared by l1, the learnt
    metric's projections by l2."""
    if name == "area":
        return "l1"
    if name == LEARNT:
        return "l2"
    configured = configured_metric(name, cfg)
    if configured:
        return configured
    if name == "shapedna":
        return cfg.spectrum.metric
    return cfg.bof.metric if name in BOF_SIGNATURES else cfg.retrieval.metric


def retrieval_key(ds: Dataset, workdir: Path, cfg: Config, alphas: dict[str, float], describe_alpha: float,
                  tuned_on: dict[str, str]) -> str:
    parents = [artefact_key(Store(workdir).mesh(mid, "describe"), "describe") or "missing" for mid in ds.ids]
    params = {"histogram": cfg.view("histogram"), "retrieval": cfg.view("retrieval"), "ids": ds.ids,
              "labels": ds.labels, "alphas": alphas, "tuned_on": tuned_on, "describe_alpha": describe_alpha,
              "split": cfg.view("split"), "gps_bins": cfg.baselines.gps_bins, "spectrum": cfg.view("spectrum"),
              "fusion": cfg.view("fusion"), "mpso": cfg.view("mpso"), "bof_columns": cfg.bof.columns,
              "bof_metric": cfg.bof.metric, "selection": cfg.view("selection"),
              # only when set: the keys of the artefacts written before the option existed stay valid; "copies"
              # names what the copies serve (0.4.0's served the learnt metric alone, under the same parameters)
              **({"robustness": cfg.view("robustness"), "copies": ["lda", "fusion"]} if cfg.robustness.augment
                 else {})}
    return make_key("retrieve", params, parents=parents + [vocabulary_key(ds, workdir, cfg)])


def build_retrieval(ds: Dataset, workdir: Path, cfg: Config, alphas: dict[str, float], describe_alpha: float,
                    progress: bool = True, tuned_on: dict[str, str] | None = None) -> Path:
    """Compute every descriptor and its distances; reuse ``distances.h5`` when its key matches.

    ``tuned_on`` names the subset (``train``, or ``all`` shapes) each of ``alphas`` was tuned on; by default the
    training split (what ``owks run`` tunes).
    ``describe_alpha`` is the alpha every mesh was described at (its ``owks``); a descriptor that would
    repeat another is not computed again but named in the info's ``aliases``. A descriptor that cannot be
    computed here (the fusion without a usable training split) is named in the info's ``skipped``, with why.
    """
    path = Store(workdir).retrieval()
    tuned_on = {t: (tuned_on or {}).get(t, "train") for t in alphas}
    key = retrieval_key(ds, workdir, cfg, alphas, describe_alpha, tuned_on)
    if artefact_key(path, "retrieve") == key:
        return path
    h = cfg.histogram
    protocols, skipped = protocol_alphas(ds, alphas)
    aliases = _aliases(float(describe_alpha), protocols)
    vocabulary = vocabulary_key(ds, workdir, cfg)
    stored = stored_vocabularies(workdir, vocabulary)
    train = training_shapes(ds)

    # Pass 1: pooled samples of the training shapes' columns, for the bin ranges, and their bag features when the
    # vocabularies are to be learnt; pass 2: every shape's descriptors over those ranges. Each pass reads the shapes
    # on the workers (a shape's multi-scale signatures are recomputed from its eigenpairs, ~0.1 s at 9.5k vertices),
    # so memory stays at a mesh's values per worker.
    shape_args = (ds, workdir, protocols, aliases, describe_alpha)
    run = dict(cfg.workers, progress=progress)
    samples: dict[str, list[np.ndarray]] = {}
    features: dict[int, tuple] = {}
    for i, part, bags in run_tasks(_samples_task, [(*shape_args, cfg, stored is None, i) for i in train],
                                   desc="ranges", **run):
        for name, values in part.items():
            samples.setdefault(name, []).append(values)
        features[i] = bags
    # On this process's threads (the workers are idle now): the tails' partitions release the GIL.
    with threadpool_limits(limits=1), ThreadPoolExecutor(max(1, cfg.jobs)) as pool:
        ranges = {name: shared_row_ranges(parts, h.quantile, pool.map)  # (lo, hi), (c,) each
                  for name, parts in samples.items()}
    del samples
    vocabularies, vocabulary_seconds = stored or learn_vocabularies(
        ds, workdir, cfg, vocabulary, [features[i][0] for i in train], sum(t for _, t in features.values()))
    del features
    per_shape = dict(run_tasks(_rows_task, [(*shape_args, vocabularies, cfg, ranges, i) for i in range(len(ds.ids))],
                               desc="descriptors", **run))
    rows: dict[str, list[np.ndarray]] = {}
    spent: dict[str, float] = {}  # seconds per descriptor, summed over the shapes: signatures and this stage
    for i in range(len(ds.ids)):
        shape_rows, shape_spent = per_shape.pop(i)
        for name, row in shape_rows.items():
            rows.setdefault(name, []).append(row)
        for name, t in shape_spent.items():
            spent[name] = spent.get(name, 0.0) + t
    # Only the training shapes' labels are read from here to the fusion: the choices of docs/method.md §16.
    cv = training_folds(ds, cfg)
    inputs = [n for n in components(cfg, rows, aliases)[0] if n not in NOT_INPUTS]
    augmented = copies = None
    if cfg.robustness.augment and cv is not None and inputs:
        augmented = augmented_rows(ds, workdir, cfg, cv, protocols, aliases, describe_alpha, vocabularies,
                                   ranges, inputs, progress)
    n_dna, dna_metric, spectrum_choice = choose_shapedna(
        rows["shapedna"], cv, cfg, configured_metric("shapedna", cfg),
        (augmented.spectra, augmented.source) if augmented is not None else None)
    rows["shapedna"] = [shape_dna(e, n_dna, cfg.spectrum.form) for e in rows["shapedna"]]
    if augmented is not None:
        augmented = with_shapedna(augmented, n_dna, cfg.spectrum.form)
    datasets = {"ids": np.array(ds.ids), "labels": np.array(ds.labels), "train": ds.train, "test": ds.test}
    datasets |= {f"X/{name}": np.stack(r) for name, r in rows.items()}
    chosen, metric_choices = choose_metrics({n: datasets[f"X/{n}"] for n in rows}, cv, cfg,
                                            {n: configured_metric(n, cfg) for n in rows},
                                            (augmented.rows, augmented.source) if augmented is not None else None)
    metrics = {name: dna_metric if name == "shapedna" else chosen.get(name) or metric_of(name, cfg) for name in rows}
    D = {}
    for name in rows:
        t0 = time.perf_counter()
        block = histogram_block(name, cfg) if name in ranges else None
        D[name] = pairwise_distances(datasets[f"X/{name}"], metrics[name], block=block)
        spent[name] += time.perf_counter() - t0
        if name in ranges:
            datasets[f"range/{name}"] = np.stack(ranges[name], axis=1)
    learnt, tuning = None, {"bof-wks": vocabulary_seconds, "bof-hks": vocabulary_seconds}
    if spectrum_choice:
        tuning["shapedna"] = spectrum_choice["seconds"]
    tuning |= {n: r["seconds"] for n, r in metric_choices.items() if n not in tuning}  # the bags': their vocabulary
    if augmented is not None:
        # each component's distances from the copies to the training shapes: the fusion's extra queries
        copies = None if augmented.source.size == 0 else {
            n: cross_distances(augmented.rows[n], datasets[f"X/{n}"][cv.train], metrics[n],
                               block=histogram_block(n, cfg) if n in ranges else None) for n in inputs}
    if cfg.selection.learned and (cv is None or not inputs):
        skipped[LEARNT] = ("the learnt metric is fitted on the training split, which has no class of 2 shapes"
                           if cv is None else "none of fusion.components was computed to learn from")
    elif cfg.selection.learned:
        learnt = learn_metric({n: datasets[f"X/{n}"] for n in inputs}, inputs, cv, cfg,
                              (augmented.rows, augmented.source) if copies is not None else None)
        if augmented is not None:
            learnt.record["augment"] = augmented.record
        D[LEARNT], metrics[LEARNT] = learnt.D, metric_of(LEARNT, cfg)
        datasets |= {f"X/{LEARNT}": learnt.X, "learnt/mean": learnt.standardize.mean,
                     "learnt/scale": learnt.standardize.scale, "learnt/bound": learnt.standardize.bound,
                     "learnt/center": learnt.project.center,
                     "learnt/P": learnt.project.P}
        spent[LEARNT] = sum(spent.get(n, 0.0) for n in inputs)
        tuning[LEARNT] = learnt.record["seconds"]
    try:
        D["owks-fused"], fusion = fuse(D, cv, workdir, cfg, aliases, key, learnt,
                                       (copies, augmented.source, augmented.record) if copies is not None else None)
        tuning["owks-fused"] = fusion["seconds"]
    except OwksError as exc:
        skipped["owks-fused"], fusion = str(exc), None
    datasets |= {f"D/{name}": d for name, d in D.items()}
    selection = {"folds": cfg.selection.folds, "seed": cfg.selection.seed,
                 "n_train": int(cv.train.size) if cv is not None else 0, "spectrum": spectrum_choice,
                 "metrics": metric_choices,
                 LEARNT: learnt.record if learnt is not None else None}
    info = {"descriptors": sorted(D), "alphas": alphas, "tuned_on": tuned_on, "label_rule": ds.rule,
            "protocols": sorted(protocols),
            "aliases": aliases, "describe_alpha": describe_alpha,
            "metrics": metrics, "shapedna_n": n_dna, "skipped": skipped, "fusion": fusion, "selection": selection,
            "ranges_from": "training split" if len(ds.train) else "all shapes",
            "seconds_per_mesh": {name: t / len(ds.ids) for name, t in spent.items()},
            "tuning_seconds": tuning}
    write_artefact(path, "retrieve", key, datasets,
                   params={"histogram": cfg.view("histogram"), "retrieval": cfg.view("retrieval")}, info=info)
    return path
