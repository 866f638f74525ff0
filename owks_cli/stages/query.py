"""Queries: a new shape placed in a collection's descriptor space with the index's frozen parameters, and ranked.

A query is a mesh file (any format, any vertex count) or arrays ``(V, F)``. Its laplacian, eigenpairs and
describe artefacts are computed with the parameters the index froze and cached under ``W/queries/meshes/<key>/``,
``<key>`` the first 16 hex digits of the sha256 of its bytes: a query is known by its content, never by its file
name. Its rows are computed by the same functions as the collection's (:func:`~owks_cli.stages.rows.shape_inputs`,
:func:`~owks_cli.stages.rows.descriptor_rows`), so a byte copy of a collection mesh gets that mesh's row of every
distance matrix. Nothing outside ``W/queries/`` is written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from owks_cli.core.retrieval.discriminant import Discriminant, Standardizer
from owks_cli.core.retrieval.distances import cross_checked
from owks_cli.core.retrieval.fusion import fused_distance
from owks_cli.core.signatures.shapedna import shape_dna
from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import ArtefactError, ConfigError, ParameterError
from owks_cli.io.artefacts import artefact_info, artefact_key, read_artefact
from owks_cli.io.atomic import replacing, write_text
from owks_cli.io.index import NOT_FOR_QUERIES, Index, append_rows, index_key, read_index, write_index
from owks_cli.io.keys import KEY_DIGITS, content_key
from owks_cli.io.mesh_io import read_regular
from owks_cli.io.readers import described
from owks_cli.io.safe_names import check_mesh_id
from owks_cli.io.store import Store
from owks_cli.stages.common import Outcome
from owks_cli.stages.describe import ensure_describe
from owks_cli.stages.retrieve import protocol_alphas
from owks_cli.stages.rows import descriptor_rows, shape_inputs
from owks_cli.stages.selection import LEARNT, learnt_row
from owks_cli.stages.spectral import ensure_spectral
from owks_cli.stages.vocabulary import stored_vocabularies, vocabulary_key


@dataclasses.dataclass
class Placed:
    """A query described with an index's parameters: its rows and its distances to every indexed shape."""

    source: str  #: the query's file
    sha256: str  #: of the file's bytes
    rows: dict[str, np.ndarray]  #: descriptor name -> its row (as the index's ``X/<name>``)
    distances: dict[str, np.ndarray]  #: the names asked (by default every one of :attr:`Index.descriptors`) -> (N,)


def default_descriptor(index: Index) -> str:
    """What a query is ranked by unless told: ``owks-fused``, else (a collection whose fusion was not tuned) the
    paper's ``owks``."""
    return "owks-fused" if "owks-fused" in index.descriptors else "owks"


def check_descriptor(index: Index, name: str) -> str:
    """``name`` when a query can be ranked by it in ``index``; else a ConfigError naming what can."""
    if name in index.descriptors:
        return name
    if name in NOT_FOR_QUERIES:
        raise ConfigError(f"--descriptor {name}: not offered for queries: {NOT_FOR_QUERIES[name]}")
    raise ConfigError(f"--descriptor {name!r}: not in the index {index.path} (it has {', '.join(index.descriptors)})")


def place(index: Index, mesh_path: Path, workdir: Path, outcomes: list[Outcome],
          names: list[str] | None = None) -> Placed:
    """Describe the mesh at ``mesh_path`` with the index's parameters (cached under ``W/queries``) and compute its
    distances to every indexed shape by the descriptors ``names`` (None: every one; ranking a large collection by
    one descriptor then reads only its matrices); the per-mesh stages' outcomes are appended to ``outcomes``.

    Raises
    ------
    MeshError, NumericalError, ParameterError
        An unreadable or degenerate mesh, or one whose spectrum is shorter than the index's ShapeDNA.
    """
    digest, key = content_key(read_regular(mesh_path))
    folder = Store(workdir).queries()
    rows = describe_query(index, key, mesh_path, folder, outcomes)
    os.utime(Store(folder).mesh_folder(key))  # last used now: ``owks prune`` removes the least recently used first
    return Placed(str(mesh_path), digest, rows, distances(index, rows, names))


def describe_query(index: Index, key: str, mesh_path: Path, folder: Path, outcomes: list[Outcome]) -> dict:
    """The descriptor rows of one mesh, its per-mesh artefacts in the work folder ``folder`` under id ``key``."""
    cfg = dataclasses.replace(index.cfg, workdir=str(folder), jobs=1)
    info = index.info
    eig = ensure_spectral(key, Path(mesh_path), folder, cfg, outcomes)
    art = ensure_describe(key, eig, folder, cfg, info["describe_alpha"], outcomes)
    shape = shape_inputs(described(art, eig), str(mesh_path), info["protocols"], info["aliases"],
                         info["describe_alpha"], index.vocabularies, cfg)
    rows, _ = descriptor_rows(shape, index.ranges, cfg)
    n_dna, evals = info["shapedna_n"], rows["shapedna"]
    found = int(nonzero_spectrum(evals).sum())
    if found < n_dna:
        raise ParameterError(f"{mesh_path}: {found} non-zero eigenvalues, fewer than the {n_dna} the index's "
                             "ShapeDNA compares (a mesh this small, or this many components, cannot be placed)")
    rows["shapedna"] = shape_dna(evals, n_dna, cfg.spectrum.form)
    learnt = info.get("learnt")
    if learnt:
        rows[LEARNT] = learnt_row(rows, learnt["inputs"], Standardizer(learnt["mean"], learnt["scale"],
                                                                       learnt["bound"]),
                                  Discriminant(learnt["center"], learnt["P"]))
    bad = [name for name in info["descriptors"] if not np.all(np.isfinite(rows[name]))]
    if bad:  # ranked, it would sit anywhere in the list
        raise ParameterError(f"{mesh_path}: descriptors {', '.join(bad)} are not finite (a degenerate mesh): not "
                             "ranked")
    return {name: rows[name] for name in info["descriptors"]}


def distances(index: Index, rows: dict[str, np.ndarray], names: list[str] | None = None) -> dict[str, np.ndarray]:
    """(N,) distances from a query's ``rows`` to the indexed shapes, per queryable name (aliases included); ``names``:
    only these (and what they are computed from), else every one."""
    info = index.info
    fusion = info.get("fusion")
    wanted = set(index.descriptors if names is None else names)
    real = {index.resolve(n) for n in wanted - {"owks-fused"}}
    if "owks-fused" in wanted:
        real |= set(fusion["components"])
    out = {name: cross_checked(np.asarray(rows[name], float)[None], index.X[name], info["metrics"][name],
                               info["blocks"][name])[0]
           for name in info["descriptors"] if name in real}
    if "owks-fused" in wanted:
        stack = np.stack([out[c] for c in fusion["components"]])
        out["owks-fused"] = fused_distance(stack, fusion["scales_array"], fusion["weights_array"])
    for alias, name in info["aliases"].items():
        if alias in wanted:
            out[alias] = out[name]
    return out


def ranked(index: Index, d: np.ndarray, top: int) -> tuple[list[dict], str, list[str]]:
    """The ``top`` nearest indexed shapes by ``d`` (ties by index order), the predicted class (that of the nearest
    labelled shape) and warnings (a tie at the nearest distance between classes)."""
    results = [{"rank": r + 1, "id": index.ids[j], "class": index.labels[j], "distance": float(d[j])}
               for r, j in enumerate(nearest(d, top))]
    labels, labelled = index.label_array, index.labelled
    if not labelled.any():
        return results, "", ["no labelled shape in the index: no class predicted"]
    at = labelled & (d == d[labelled].min())
    first = int(np.flatnonzero(at)[0])  # the lowest index among equals: what a stable sort puts first
    tied = sorted(set(labels[at].tolist()))
    warnings = [f"nearest neighbour tied at distance {d[first]:.6g} between classes {', '.join(tied)}: predicted "
                f"{index.labels[first]} (the first in index order)"] if len(tied) > 1 else []
    return results, index.labels[first], warnings


def nearest(d: np.ndarray, top: int) -> np.ndarray:
    """Indices of the ``top`` smallest of ``d`` (N,), ascending, equal values by lower index: the first ``top`` of
    ``argsort(d, kind="stable")``, without sorting all N."""
    if top >= d.size:
        return np.argsort(d, kind="stable")
    threshold = d[np.argpartition(d, top - 1)[:top]].max()
    candidates = np.flatnonzero(d <= threshold)  # every value tied with the top-th is a candidate
    return candidates[np.lexsort((candidates, d[candidates]))][:top]


def save_result(workdir: Path, placed: Placed, descriptor: str, results: list[dict]) -> Path:
    """``W/queries/<key>.json``: the query's ranked list by ``descriptor``, as ``owks query --format json`` prints
    it."""
    path = Store(workdir).query_result(placed.sha256[:KEY_DIGITS], ".json")
    write_text(path, json.dumps(result_object(placed.source, descriptor, results)) + "\n")
    return path


def result_object(source: str, descriptor: str, results: list[dict]) -> dict:
    """The JSON object of one query (``owks query --format json``)."""
    return {"query": source, "descriptor": descriptor, "results": results}


def ensure_index(ds, workdir: Path, cfg) -> tuple[Path, list[str]]:
    """Bring ``W/index.h5`` up to date with ``W/retrieval/distances.h5`` (built for ``ds``); returns its path and
    notes. Shapes an earlier index had from ``owks add`` are placed again with the new parameters, from the copies
    ``add`` kept, so a re-tuned collection keeps them."""
    store = Store(workdir)
    key = artefact_key(store.retrieval(), "retrieve")
    if key is not None and index_key(workdir) == key:
        return store.index(), []
    try:
        earlier = read_index(workdir).info["added"] if store.index().exists() else []
    except ArtefactError:
        earlier = []
    # not the (N, N) matrices, the largest part of the file
    retrieval = read_artefact(store.retrieval(), "retrieve", key=key, only=("ids", "labels", "X", "range", "learnt"))
    protocols, _ = protocol_alphas(ds, retrieval.attrs["info"]["alphas"])
    sha = []
    for mid in ds.ids:
        lap = artefact_info(store.mesh(mid, "laplacian"), "laplacian")
        if lap is None:
            raise ArtefactError(f"{store.mesh(mid, 'laplacian')}: missing or unreadable (the index needs its "
                                "mesh's sha256): rerun `owks retrieve`")
        sha.append(lap["source_sha256"])
    stored = stored_vocabularies(workdir, vocabulary_key(ds, workdir, cfg))
    if stored is None:
        raise ArtefactError(f"{store.vocabulary()}: missing or stale: rerun `owks retrieve`")
    path = write_index(workdir, key, retrieval, retrieval.attrs["info"], protocols, sha, stored[0], cfg)
    if not earlier:
        return path, []
    index = read_index(workdir)
    outcomes: list[Outcome] = []
    rows = [describe_query(index, e["key"], store.added_mesh(e["key"], Path(e["source"]).suffix.lower()),
                           store.queries(), outcomes) for e in earlier]
    append_rows(index, earlier, rows)
    return path, [f"index: {len(earlier)} shapes added by `owks add` placed again with the collection's new "
                  "parameters"]


def add_shapes(workdir: Path, paths: list[Path], labels: dict[str, str], outcomes: list[Outcome]) -> list[dict]:
    """Describe meshes with the index's frozen parameters and append them to ``W/index.h5`` (nothing is re-tuned);
    ``labels``: mesh id (the file's stem) -> class, "" where absent. A copy of each file is kept under
    ``W/queries/added/`` so that a re-tuned collection can place it again. Returns the entries appended.

    Raises
    ------
    ConfigError
        A mesh whose id is in the index already (under another content) or given twice.
    """
    store = Store(workdir)
    index = read_index(workdir)
    entries, rows, seen = [], [], {}
    for p in paths:
        raw = read_regular(p)
        digest, key = content_key(raw)
        mid = p.stem
        check_mesh_id(mid, str(p))
        if digest in index.sha256:
            same = index.ids[index.sha256.index(digest)]
            outcomes.append(Outcome(mid, "add", "reused", 0.0,
                                    notes=[f"{p}: already in the index as {same} (same content): not added again"]))
            continue
        if mid in index.ids or mid in seen:
            other = seen.get(mid) or f"the index's {mid}"
            raise ConfigError(f"{p}: mesh id {mid!r} is taken by {other} (other content): rename the file")
        seen[mid] = str(p)
        copy = store.added_mesh(key, p.suffix.lower())
        with replacing(copy) as tmp:
            tmp.write_bytes(raw)
        rows.append(describe_query(index, key, copy, store.queries(), outcomes))
        entries.append({"id": mid, "label": labels.get(mid, ""), "sha256": digest, "key": key, "source": str(p)})
    if entries:
        append_rows(index, entries, rows)
    return entries


def query_picture(workdir: Path, index: Index, placed: Placed, results: list[dict], descriptor: str,
                  predicted: str) -> Path | None:
    """``W/queries/<key>.png``: the query (captioned with its ``predicted`` class) and its results as pictures, like
    the report's ranked lists, results of another class than the predicted one framed in red; None when a mesh to
    draw has no laplacian artefact left in the work folder (nothing is drawn then)."""
    from owks_cli.io import figures  # matplotlib: imported only when drawing

    store = Store(workdir)
    folder = {e["id"]: e["key"] for e in index.info["added"]}

    def mesh(key: str | None, mesh_id: str) -> tuple | None:
        path = store.mesh(mesh_id, "laplacian") if key is None else Store(store.queries()).mesh(key, "laplacian")
        if not path.exists():
            return None
        lap = read_artefact(path, "laplacian", only=("V", "F"))
        return lap["V"], lap["F"]

    key = placed.sha256[:KEY_DIGITS]
    shown = [mesh(key, key)] + [mesh(folder.get(r["id"]), r["id"]) for r in results]
    if any(m is None for m in shown):
        return None
    row = {"query": (*shown[0], predicted, Path(placed.source).name),
           "results": [(*m, r["class"], r["id"], r["distance"]) for m, r in zip(shown[1:], results)]}
    title = f"{descriptor}: top {len(results)} (the query captioned with its predicted class)"
    return figures.ranked_lists_picture([row], store.query_result(key, ".png"), title, frame_correct=False,
                                        other="other class than the predicted one")


def score_queries(index: Index, placed: list[Placed], query_labels: list[str]) -> tuple[dict, dict]:
    """SHREC metrics of queries from outside the collection (none joins it), per descriptor: the means over the
    queries whose class the collection has (``n_queries``; ``n_skipped`` the others) and the mean PR curve.

    Returns ``(metrics, pr)``: name -> {NN, FT, ST, E, DCG, n_queries, n_skipped}, name -> (recall, precision).
    """
    from owks_cli.core.retrieval.metrics import METRIC_NAMES, external_query_metrics

    labels = np.array(index.labels)
    metrics, curves = {}, {}
    for name in index.descriptors:
        D = np.stack([p.distances[name] for p in placed])
        per, curves[name] = external_query_metrics(D, np.array(query_labels), labels)
        valid = ~np.isnan(per["NN"])
        metrics[name] = {k: float(per[k][valid].mean()) for k in METRIC_NAMES}
        metrics[name] |= {"n_queries": int(valid.sum()), "n_skipped": int((~valid).sum())}
    return metrics, curves


def write_query_evaluation(workdir: Path, source: str, index: Index, placed: list[Placed], query_labels: list[str],
                           metrics: dict, curves: dict) -> Path:
    """``W/queries/evaluation/<name>-<key>/``: metrics.json, report.md and pr.png of :func:`score_queries`;
    ``<key>`` from the queries' contents and labels, so another set of queries never replaces these."""
    from owks_cli.io import figures

    tag = hashlib.sha256(json.dumps(sorted(zip([p.sha256 for p in placed], query_labels))).encode()).hexdigest()
    folder = Store(workdir).queries() / "evaluation" / f"{Path(source).name or 'queries'}-{tag[:12]}"
    write_text(folder / "metrics.json", json.dumps({"queries": source, "metrics": metrics,
                                                    "files": [p.source for p in placed]}, indent=1) + "\n")
    order = sorted(metrics, key=lambda n: -metrics[n]["FT"])
    lines = [f"# Queries from {source} against the collection of {workdir}", "",
             f"{len(placed)} queries, none of them in the collection; each ranks all {len(index.ids)} "
             "indexed shapes, its relevant shapes being the collection's members of its class.", "",
             "| descriptor | NN | FT | ST | E | DCG | queries | skipped (class not in the collection) |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {n} | " + " | ".join(f"{metrics[n][k]:.3f}" for k in ("NN", "FT", "ST", "E", "DCG")) +
              f" | {metrics[n]['n_queries']} | {metrics[n]['n_skipped']} |" for n in order]
    write_text(folder / "report.md", "\n".join(lines) + "\n")
    figures.pr_curves({n: curves[n] for n in order}, folder / "pr.png", f"queries from {Path(source).name}")
    return folder

