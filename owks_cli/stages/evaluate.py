"""The evaluate stage: SHREC metrics, PR curves, embeddings, scatter and MPSO tables, and ``report.md``.

Works from cached artefacts only (``distances.h5``, ``optimize/*``, ``describe.h5``): no eigenpair is
computed here. Every metric is reported on the test split (the shapes no optimizer saw) and on all shapes.
"""

from __future__ import annotations

import hashlib
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.core.retrieval.distances import pairwise_distances, ranked_list, scatter
from owks_cli.core.retrieval.embedding import classical_mds
from owks_cli.core.retrieval.metrics import E_DEPTH, pr_curve, retrieval_metrics
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact, read_optimize_result
from owks_cli.io.atomic import write_text
from owks_cli.io.markup import md
from owks_cli.io.safe_names import RESERVED
from owks_cli.io.store import Store
from owks_cli.io.readers import read_described
from owks_cli.stages.report import optimize_summary

METRICS = ("NN", "FT", "ST", "E", "DCG")

#: docs/method.md §11: the paper's SHREC'15 figures, printed beside ours and labelled as the paper's.
PAPER = {
    "WKS (plain)": (0.134, 0.074, 0.137, 0.083, 0.408),
    "FVF-HKS": (0.960, 0.725, 0.809, 0.644, 0.913),
    "OWKS (paper)": (0.969, 0.732, 0.810, 0.656, 0.936),
    "SV-LSF (best SHREC'15 run)": (1.000, 0.997, 1.000, 0.836, 1.000),
}

#: Published figures of other methods on a benchmark (``published`` in the config), all shapes scored; None
#: where the source gives no value. SHREC'11: the runs as tabulated by Pickup et al., Pattern Recognition 2015.
PUBLISHED = {
    "shrec11": ("SHREC'11 non-rigid, 600 shapes, as tabulated by Pickup et al. (Pattern Recognition, 2015)", {
        "ShapeDNA": (0.992, 0.915, None, None, None),
        "SD-GDM+meshSIFT (best run)": (1.000, 0.972, None, None, None)}),
    "shrec15": ("SHREC'15 non-rigid, 1200 shapes, as printed in the paper", PAPER),
}

#: What each descriptor learnt from (docs/method.md §9, §13). Histogram bin ranges and the fusion's scales
#: come from the training shapes for every descriptor (no labels: they fix units, not a decision).
FREE, TUNED, TUNED_ALL, LABEL = ("training-free", "tuned on the training split",
                                 "tuned on all shapes (saw the test split)", "uses the query's label")
_TUNED = {"bof-wks", "bof-hks"}


def _labelled(rows: dict[str, object], aliases: dict[str, str]) -> dict[str, object]:
    """Rows keyed ``name (= alias, ...)`` where other descriptors are the same one (computed once)."""
    same = {name: sorted(a for a, b in aliases.items() if b == name) for name in rows}
    return {(f"{n} (= {', '.join(same[n])})" if same[n] else n): m for n, m in rows.items()}


def _table(rows: dict[str, dict], title: str, extra: dict[str, tuple] | None = None,
           extra_heads: tuple = ()) -> str:
    """Markdown table of METRICS per row (None shown as -), with ``extra`` columns per row after the name."""
    out = [f"| {title} | " + "".join(f"{h} | " for h in extra_heads) + " | ".join(METRICS) + " |",
           "|---|" + "---|" * (len(extra_heads) + len(METRICS))]
    for name, m in rows.items():
        cells = list((extra or {}).get(name, ())) + ["-" if m.get(k) is None else f"{m[k]:.3f}" for k in METRICS]
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _leakage_free(protocol: str) -> bool:
    """Whether a descriptor of this protocol learnt nothing from the scored shapes' labels."""
    return protocol == TUNED or protocol.startswith(FREE)


def _tuning_targets(name: str, info: dict) -> list[str] | None:
    """The optimize targets an OWKS descriptor's alphas came from (None for the other descriptors)."""
    alphas = info.get("alphas", {})
    if name in ("owks-paper", "owks-multi-alpha"):
        return [t for t in alphas if t not in RESERVED]
    if name in ("owks-global", "owks-global-discriminative"):
        return [name.removeprefix("owks-")]
    if name == "owks":
        return [t for t in RESERVED if alphas.get(t) == info.get("describe_alpha")]
    return None


def protocol_of(name: str, info: dict) -> str:
    """The protocol of descriptor ``name`` from the retrieval info (its alphas, the subsets they were tuned on)."""
    if name == "owks-paper":
        return LABEL
    if name == "owks-fused":  # as leaky as its leakiest component
        parts = [protocol_of(c, info) for c in (info.get("fusion") or {}).get("components", [])]
        return TUNED_ALL if TUNED_ALL in parts else TUNED
    targets = _tuning_targets(name, info)
    if targets is None:
        return TUNED if name in _TUNED else FREE
    if not targets:
        return f"{FREE} (alpha {info.get('describe_alpha', 7.0):g} given)"
    return TUNED_ALL if any(info.get("tuned_on", {}).get(t) == "all" for t in targets) else TUNED


def _tuning(name: str, info: dict, workdir: Path) -> dict[str, float] | None:
    """What tuning a descriptor cost, by source (an optimize target, ``vocabulary``, ``fusion``): None when a
    source's time is unknown, {} for none."""
    if name == "owks-fused":
        out = {"fusion": (info.get("fusion") or {}).get("seconds", 0.0)}
        for c in (info.get("fusion") or {}).get("components", []):
            part = _tuning(c, info, workdir)
            if part is None:
                return None
            out |= part
        return out
    if name in info.get("tuning_seconds", {}):
        return {"vocabulary": info["tuning_seconds"][name]}  # one k-means run learns both bags' words
    found = {t: _optimize_seconds(workdir, t, info.get("tuned_on", {}).get(t, "train"))
             for t in _tuning_targets(name, info) or []}
    return None if None in found.values() else found


def _costs(name: str, info: dict, workdir: Path) -> tuple[str, str]:
    """Table cells: seconds per mesh (eigenpairs, signatures, histograms, distances) and tuning seconds per run
    (MPSO runs, vocabulary learning, counted once each) of a descriptor; '-' where it has none."""
    per_mesh = info.get("seconds_per_mesh", {})
    if name == "owks-fused":
        mesh = sum(per_mesh.get(c, 0.0) for c in (info.get("fusion") or {}).get("components", []))
    else:
        mesh = per_mesh.get(name)
    eigen = 0.0 if name == "area" else per_mesh.get("eigen", 0.0)
    tuning = _tuning(name, info, workdir)
    return (f"{eigen + mesh:.3f}" if mesh is not None else "-",
            "-" if tuning is None else f"{sum(tuning.values()):.1f}" if tuning else "0")


def _optimize_seconds(workdir: Path, target: str, subset: str) -> float | None:
    try:
        return float(read_optimize_result(Store(workdir).optimize(target, subset)[1])["seconds"])
    except ArtefactError:
        return None


def _standing(on: dict[str, dict], protocols: dict[str, str], scope: str) -> str:
    """One sentence: where the paper's OWKS stands against the baselines and owks' best leakage-free entry."""
    by_ft = sorted(on, key=lambda n: -on[n]["FT"])
    fair = [n for n in by_ft if _leakage_free(protocols[n])]
    free = [n for n in fair if protocols[n].startswith(FREE) and not n.startswith("owks")]
    paper = [n for n in ("owks-global", "owks", "owks-paper") if n in on]
    parts = []
    if paper:
        p = paper[0]
        parts.append(f"the paper's OWKS (`{p}`, {protocols[p]}) ranks {by_ft.index(p) + 1} of {len(by_ft)} by FT "
                     f"on {scope} (FT {on[p]['FT']:.3f}, NN {on[p]['NN']:.3f})")
    if free:
        parts.append(f"the best training-free baseline is `{free[0]}` (FT {on[free[0]]['FT']:.3f}, "
                     f"NN {on[free[0]]['NN']:.3f})")
    if fair:
        parts.append(f"owks' best leakage-free entry is `{fair[0]}` (FT {on[fair[0]]['FT']:.3f}, "
                     f"NN {on[fair[0]]['NN']:.3f})")
    return ("On this data " + "; ".join(parts) + ".") if parts else ""


@dataclass(frozen=True)
class Evaluation:
    """The report written, and its opening (what was scored and the metrics of the scored shapes)."""

    report: Path
    summary: str
    fresh: bool = False  #: nothing was redrawn: the report on disk was drawn from the same inputs


def evaluate(workdir: Path, published: str | None = None, **run) -> Evaluation:
    """Write ``W/evaluation/`` from the cached artefacts; ``published``: a key of :data:`PUBLISHED` whose
    figures are printed beside ours; ``run``: :func:`owks_cli.parallel.run_tasks`' ``jobs``, ``backend`` and
    ``scheduler``, for the MPSO figures."""
    workdir = Path(workdir)
    store = Store(workdir)
    _check_collection(workdir, read_artefact(store.retrieval(), "retrieve", only=("ids", "labels")))
    key = _inputs_key(store, published)
    fresh = _fresh(store, key)
    if fresh is not None:
        return fresh
    from owks_cli.io import figures  # matplotlib: imported only when drawing, to keep the command line quick

    art = read_artefact(store.retrieval(), "retrieve", require=("ids", "labels", "D", "test"))
    out = store.evaluation()
    names = sorted(art["D"], key=lambda n: (not n.startswith("owks"), n))
    info = art.attrs["info"]
    aliases = info.get("aliases", {})
    # The MPSO figures (the optimize summary) go to the workers while this process draws the others (a SHREC'11 work
    # folder, 5 runs each, interleaved: 14.1-17.2 s one after the other, 12.3-15.0 s side by side).
    background = ThreadPoolExecutor(1)
    optimize_md = background.submit(optimize_summary, workdir, out, sorted(info.get("alphas", {})), **run)
    try:
        # One BLAS thread here: the workers hold the other cores (two threads each fighting them for the cores made
        # the SHREC'11 evaluation take 19.0 s instead of 15.8-16.3 s).
        with threadpool_limits(limits=1):
            report = _report(store, art, names, info, aliases, published, figures)
    finally:
        background.shutdown(wait=True)
    path = write_text(store.evaluation("report.md"), "\n".join([*report.lines, optimize_md.result()]) + "\n")
    files = sorted(f.name for f in out.iterdir() if f.is_file() and f.name != FRESH)
    write_text(store.evaluation(FRESH), json.dumps({"key": key, "files": files, "summary": report.summary}) + "\n")
    return Evaluation(path, report.summary)


#: ``W/evaluation/<FRESH>``: the key of the inputs the evaluation was drawn from, its files and its opening; a
#: second evaluate on the same inputs redraws nothing (a SHREC'11 evaluation is ~16 s of figures).
FRESH = "inputs.json"


def _inputs_key(store: Store, published: str | None) -> str:
    """Key of everything the evaluation reads: the retrieval artefact (its key names every shape's describe key,
    the alphas and parameters), the optimize results it tabulates, the collection record, ``published`` and the
    owks version (which decides the report's layout)."""
    from owks_cli import __version__
    from owks_cli.io.artefacts import artefact_info, artefact_key, canonical_json
    from owks_cli.io.store import SUBSETS

    info = artefact_info(store.retrieval(), "retrieve") or {}
    results = {f"{subset}/{t}": artefact_key(store.optimize(t, subset)[0], "optimize")
               for t in sorted(info.get("alphas", {})) for subset in SUBSETS}
    collection = store.collection()
    payload = {"retrieve": artefact_key(store.retrieval(), "retrieve"), "optimize": results, "published": published,
               "owks": __version__,
               "collection": collection.read_text(encoding="utf-8") if collection.exists() else None}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def _fresh(store: Store, key: str) -> Evaluation | None:
    """The evaluation already in ``W/evaluation`` when it was drawn from inputs of ``key`` and every file it wrote
    is still there; else None."""
    try:
        record = json.loads(store.evaluation(FRESH).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("key") != key or not isinstance(record.get("files"), list):
        return None
    if not all(store.evaluation(str(name)).is_file() for name in record["files"]):
        return None
    return Evaluation(store.evaluation("report.md"), str(record.get("summary", "")), fresh=True)


def _check_collection(workdir: Path, art) -> None:
    """Refuse distances that are not of W's collection (io/collection.py): some of its ids (meshes that failed are
    left out), with their labels."""
    from owks_cli.io.collection import read_collection

    record = read_collection(workdir)
    if record is None:
        return
    theirs = {str(i): str(c) for i, c in zip(art["ids"], art["labels"])}
    ours = {mid: m["label"] for mid, m in record["meshes"].items()}
    if any(ours.get(mid) != label for mid, label in theirs.items()):
        raise ArtefactError(f"{Store(workdir).retrieval()}: of other shapes or labels than {workdir}'s collection "
                            f"({Store(workdir).collection()}): rerun `owks retrieve` to rebuild it")


@dataclass
class _Report:
    """The report's lines before the optimize summary, and its opening (what ``owks run`` prints)."""

    lines: list[str]
    summary: str


def _report(store: Store, art, names: list[str], info: dict, aliases: dict[str, str], published: str | None,
            figures) -> _Report:
    """Metrics, figures and the report's lines but the optimize summary's, from the retrieval artefact."""
    ids, labels = list(art["ids"]), np.asarray(art["labels"])
    test = np.asarray(art["test"], dtype=int)
    D = art["D"]
    protocols = {n: protocol_of(n, info) for n in names}
    _, counts = np.unique(labels[test], return_counts=True)
    # Queries need a class mate: with fewer than 2 test shapes in every class, score on all shapes instead.
    scored = test if test.size and counts.max(initial=0) >= 2 else np.arange(len(ids))
    scope = (f"the test split ({len(scored)} shapes)" if scored is test else
             f"all {len(ids)} shapes (the test split has no class with 2 shapes)")
    on_test, on_all, curves = {}, {}, {}
    for name in names:
        Dt = D[name][np.ix_(scored, scored)]
        on_test[name] = retrieval_metrics(Dt, labels[scored])
        on_all[name] = retrieval_metrics(D[name], labels)
        curves[name] = pr_curve(Dt, labels[scored])
    for name, rows in (("metrics.json", on_test), ("metrics_all.json", on_all)):
        write_text(store.evaluation(name), json.dumps({n: {k: rows[n][k] for k in METRICS} for n in names}, indent=2) + "\n")
    figures.pr_curves(_labelled(curves, aliases), store.evaluation("pr_curves.png"),
                      title=f"precision-recall on {scope}")

    # Fig. 8: shapes embedded by their dissimilarities, standard WKS against the OWKS protocols.
    panels = {n: classical_mds(D[n]) for n in names}
    figures.embedding_plot(_labelled(panels, aliases), labels, store.evaluation("mds_shapes.png"),
                           f"classical MDS of the shape dissimilarities, all {len(ids)} shapes")
    ranked = _ranked_pictures(store, D, ids, labels, scored, protocols, on_test, figures)

    # Table 4: extra- and intra-class scatter of every class.
    scatter_rows = ["| class | descriptor | extra-class | intra-class | ratio |", "|---|---|---|---|---|"]
    for c in sorted(set(labels.tolist())):
        if (labels == c).sum() < 2:
            continue
        for n in (n for n in names if n == "wks" or n.startswith("owks")):
            extra, intra = scatter(D[n], labels, c)
            ratio = extra / intra if intra else float("inf")
            scatter_rows.append(f"| {md(c)} | {n} | {extra:.4f} | {intra:.4f} | {ratio:.2f} |")

    kp_png = _keypoint_figures(store, ids, labels)
    costs = {n: _costs(n, info, store.root) for n in names}
    extra = _labelled({n: (protocols[n], *costs[n]) for n in names}, aliases)
    heads = ("protocol", "s/mesh", "tuning s")
    leak = any(p == TUNED_ALL for p in protocols.values())
    summary = [
        "# owks evaluation report", "",
        f"{len(ids)} shapes, {len(set(labels.tolist()))} classes; metrics on {scope} unless stated. "
        + ("Nothing was tuned on the scored shapes except where a row says 'tuned on all shapes'. " if leak else
           "Nothing was learnt from the scored shapes: every tuned entry learnt on the training split only. "
           if scored is test else "")
        + "`owks-paper` describes each shape with the alpha tuned for its own class: it uses the query's label "
        "(leakage), as the paper does.", "",
        "## Retrieval (scored shapes)", "",
        _table(_labelled(on_test, aliases), "descriptor", extra, heads), "",
        _standing(on_test, protocols, scope), "", *_not_computed(info), _e_ceiling(labels[scored]), ""]
    ref_md = []
    if published in PUBLISHED:
        what, table = PUBLISHED[published]
        ref_md = [f"## Published figures ({what}; their numbers, not ours)", "",
                  _table({k: dict(zip(METRICS, v)) for k, v in table.items()}, "method (published)"), "",
                  "Compare them with the all-shapes table above: they score every shape.", ""]
    report = [
        *summary,
        "Costs: s/mesh is the mean time per mesh of the eigenpairs "
        f"({info.get('seconds_per_mesh', {}).get('eigen', 0):.3g} s, "
        "shared by every spectral descriptor), the signatures, the histograms and the distances; tuning s is the "
        "time of the MPSO runs (or of learning a vocabulary) for the whole collection. Histogram bin ranges are "
        f"pooled from the {info.get('ranges_from', 'training split')} for every descriptor; 'training-free' "
        "entries learn nothing else.", "",
        *_fusion_md(info, store, figures),
        "## Retrieval (all shapes)", "",
        "Every shape is a query here, the training shapes too: entries tuned on the training split have seen "
        "their labels, so compare the scored-shapes table for them.", "",
        _table(_labelled(on_all, aliases), "descriptor", extra, heads), "",
        _standing(on_all, protocols, f"all {len(ids)} shapes"), "",
        *ref_md,
        "## The paper's figures (SHREC'15, 1200 shapes; the paper's numbers, not ours)", "",
        _table({k: dict(zip(METRICS, v)) for k, v in PAPER.items()}, "method (paper)"), "",
        "![precision-recall](pr_curves.png)", "",
        "## Ranked lists (like the paper's Tables 5 and 6)", "",
        *[f"![{name}]({png.name})" for name, png in ranked], "",
        "## Embeddings", "", "![MDS of shapes](mds_shapes.png)", "",
        *([f"![keypoints by multi-scale WKS]({kp_png.name})", "", "![OWKS and keypoints](keypoints.png)", ""]
          if kp_png else []),
        "## Intra- and extra-class scatter (like the paper's Table 4)", "", "\n".join(scatter_rows), "",
    ]
    return _Report(report, "\n".join(summary))


def _not_computed(info: dict) -> list[str]:
    """The descriptors left out of the tables, each with why (retrieve's ``skipped``)."""
    skipped = info.get("skipped", {})
    if not skipped:
        return []
    return ["Not computed:", *[f"- `{n}`: {md(why)}" for n, why in sorted(skipped.items())], ""]


def _e_ceiling(labels: np.ndarray) -> str:
    """Why E is the same in most rows: its largest value for these class sizes (docs/method.md §10)."""
    _, codes, counts = np.unique(labels, return_inverse=True, return_counts=True)
    C = counts[codes.reshape(-1)] - 1
    C = C[C > 0]
    ceiling = float(np.mean(2 * C / (E_DEPTH + C))) if C.size else float("nan")
    return (f"E looks at the top {E_DEPTH} results and divides by 32 whatever the class size, so with these "
            f"classes (2 to {C.max() + 1 if C.size else 0} scored shapes) no ranking can score more than "
            f"{ceiling:.3f}: a row at that value retrieves every class mate within the top {E_DEPTH}.")


def _fusion_md(info: dict, store: Store, figures) -> list[str]:
    """The fusion's section: weights, training scores, the trace figure; or why it was not computed."""
    fusion = info.get("fusion")
    if not fusion:
        reason = info.get("skipped", {}).get("owks-fused")
        return ["## owks-fused", "", f"Not computed: {reason}", ""] if reason else []
    try:
        art = read_artefact(store.fusion(), "fusion")
    except ArtefactError as exc:
        return ["## owks-fused", "", f"Trace not shown: {exc}", ""]
    png = figures.fusion_picture(art["gbest_fitness"], fusion["weights"], "owks-fused",
                                 store.evaluation("mpso_fusion.png"))
    rows = ["| component | weight | training score alone |", "|---|---|---|"]
    rows += [f"| {n} | {w:.3f} | {fusion['train_scores'].get(f'{n} alone', float('nan')):.3f} |"
             for n, w in fusion["weights"].items()]
    missing = f" Not computed, so left out: {', '.join(fusion['missing'])}." if fusion["missing"] else ""
    if fusion.get("flat_runs"):
        missing += (f" In {fusion['flat_runs']} of {len(art['seeds'])} runs every weight vector tried scored the "
                    "same on the training queries: there the weights are the swarm's first best, not a preference "
                    "the training data expressed.")
    return ["## owks-fused: MPSO-tuned fusion (docs/method.md §13)", "",
            f"Weights tuned by {len(art['seeds'])} MPSO runs on the {fusion['n_train']} training shapes, for "
            f"1 - {fusion['objective'].upper()} of their queries; kept: {fusion['chosen']} "
            f"(training score {fusion['train_scores'][fusion['chosen']]:.3f}).{missing}", "",
            "\n".join(rows), "", f"![fusion MPSO]({png.name})", ""]


#: Queries shown in the ranked-list pictures, and results per query (the paper's Tables 5 and 6 show 6).
RANKED_QUERIES, RANKED_TOP = 4, 6


def _ranked_pictures(store: Store, D: dict, ids: list[str], labels: np.ndarray, scored: np.ndarray,
                     protocols: dict[str, str], on: dict[str, dict], figures) -> list[tuple[str, Path]]:
    """Top results of a few queries (the first scored shape of evenly spaced classes) among the scored shapes,
    for the paper's OWKS and for the best leakage-free entry."""
    fair = [n for n in sorted(on, key=lambda n: -on[n]["FT"]) if _leakage_free(protocols[n])]
    shown = [n for n in dict.fromkeys(["owks", *fair[:1]]) if n in D]
    classes = sorted(set(labels[scored].tolist()))
    picks = [classes[int(j)] for j in np.unique(np.linspace(0, len(classes) - 1, RANKED_QUERIES).round())]
    queries = [int(scored[np.flatnonzero(labels[scored] == c)[0]]) for c in picks]
    meshes: dict[int, tuple] = {}

    def mesh(i: int) -> tuple:
        if i not in meshes:
            lap = read_artefact(store.mesh(ids[i], "laplacian"), "laplacian")
            meshes[i] = (lap["V"], lap["F"])
        return meshes[i]

    out = []
    for name in shown:
        rows = []
        for q in queries:
            idx, dist = ranked_list(D[name][np.ix_(scored, scored)], int(np.flatnonzero(scored == q)[0]), RANKED_TOP)
            rows.append({"query": (*mesh(q), labels[q], ids[q]),
                         "results": [(*mesh(int(scored[j])), labels[scored[j]], ids[scored[j]], float(d))
                                     for j, d in zip(idx, dist)]})
        png = figures.ranked_lists_picture(rows, store.evaluation(f"ranked_{name}.png"),
                                           f"{name}: top {RANKED_TOP} among the scored shapes")
        out.append((name, png))
    return out


def _keypoint_figures(store: Store, ids: list[str], labels: np.ndarray) -> Path | None:
    """Fig. 7c/d: MDS of the keypoints of one class's shapes by their multi-scale WKS; Fig. 7 top."""
    from owks_cli.io import figures

    cls = sorted(set(labels.tolist()))[0]
    members = [ids[i] for i in range(len(ids)) if labels[i] == cls]
    vectors, owner = [], []
    for mid in members:
        try:
            described = read_described(store.root, mid)
        except ArtefactError:
            continue
        kp = np.asarray(described.art["keypoints"], dtype=int)
        vectors.append(described.signatures["wks_multiscale"][kp])
        owner += [mid] * len(kp)
    if sum(len(v) for v in vectors) < 3:
        return None
    X = np.concatenate(vectors)
    Y = classical_mds(pairwise_distances(X, "l1"))
    path = figures.embedding_plot({f"{cls}: keypoints by multi-scale WKS": Y}, owner,
                                  store.evaluation("mds_keypoints.png"), legend_title="shape")
    lap = read_artefact(store.mesh(members[0], "laplacian"), "laplacian")
    art = read_artefact(store.mesh(members[0], "describe"), "describe")
    figures.keypoint_picture(lap["V"], lap["F"], art["owks"], np.asarray(art["keypoints"], int),
                             store.evaluation("keypoints.png"),
                             f"{members[0]}: OWKS(s, e1), {len(art['keypoints'])} keypoints")
    return path
