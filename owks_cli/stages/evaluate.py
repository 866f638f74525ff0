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

from owks_cli.core.retrieval.bootstrap import RESAMPLES, SEED, bootstrap_interval
from owks_cli.core.retrieval.distances import check_distance_matrix, pairwise_distances, ranked_list, scatter
from owks_cli.core.retrieval.embedding import classical_mds
from owks_cli.core.retrieval.fusion import SCORES
from owks_cli.core.retrieval.metrics import E_DEPTH, Queries, pr_curve
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact
from owks_cli.io.atomic import write_text
from owks_cli.io.optimize_result import read_optimize_result
from owks_cli.io.readers import read_described
from owks_cli.io.report import (
    BEST,
    TIED,
    Block,
    Bullets,
    Heading,
    Image,
    Name,
    Para,
    Table,
    Value,
    render_html,
    render_md,
)
from owks_cli.io.safe_names import RESERVED
from owks_cli.io.store import Store
from owks_cli.stages.report import PAPER_BENCHMARK, optimize_section

METRICS = ("NN", "FT", "ST", "E", "DCG")
#: The scores shown with a bootstrap interval over the scored queries, and its level (docs/method.md §11).
INTERVALS, LEVEL = ("NN", "FT", "DCG"), 0.95
#: Descriptors drawn bold and coloured on the PR plot (the best by test FT); the others thin and grey.
PR_HIGHLIGHT = 4

#: docs/method.md §11: the paper's SHREC'15 figures, printed beside ours (``published: shrec15``) as the paper's.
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
    PAPER_BENCHMARK: ("SHREC'15 non-rigid, 1200 shapes, as printed in the paper", PAPER),
}

#: What each descriptor learnt from (docs/method.md §9, §13). Histogram bin ranges and the fusion's scales
#: come from the training shapes for every descriptor (no labels: they fix units, not a decision).
FREE, TUNED, TUNED_ALL, LABEL = ("training-free", "tuned on the training split",
                                 "tuned on all shapes (saw the test split)", "uses the query's label")
_TUNED = {"bof-wks", "bof-hks"}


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
    if _inputs(name, info):  # owks-fused, lda: as leaky as their leakiest input
        parts = [protocol_of(c, info) for c in _inputs(name, info)]
        return TUNED_ALL if TUNED_ALL in parts else TUNED
    selection = info.get("selection") or {}
    if (name == "shapedna" and selection.get("spectrum")) or name in (selection.get("metrics") or {}):
        return TUNED  # its length or metric chosen on the training split's labels (docs/method.md §16)
    targets = _tuning_targets(name, info)
    if targets is None:
        return TUNED if name in _TUNED else FREE
    if not targets:
        return f"{FREE} (alpha {info.get('describe_alpha', 7.0):g} given)"
    return TUNED_ALL if any(info.get("tuned_on", {}).get(t) == "all" for t in targets) else TUNED


def _inputs(name: str, info: dict) -> list[str]:
    """The descriptors an entry is computed from: the fusion's components, the learnt metric's inputs; [] for the
    others."""
    if name == "owks-fused":
        return (info.get("fusion") or {}).get("components", [])
    if name == "lda":
        return ((info.get("selection") or {}).get("lda") or {}).get("inputs", [])
    return []


def _base(name: str, info: dict) -> set[str]:
    """The descriptors computed per mesh that an entry is made of, each once (itself when it is one)."""
    parts = _inputs(name, info)
    return set().union(*(_base(p, info) for p in parts)) if parts else {name}


def _tuning(name: str, info: dict, workdir: Path) -> dict[str, float] | None:
    """What tuning a descriptor cost, by source (an optimize target, ``vocabulary``, ``fusion``, ``lda``): None
    when a source's time is unknown, {} for none."""
    if _inputs(name, info):
        out = {"fusion" if name == "owks-fused" else name: info.get("tuning_seconds", {}).get(name, 0.0)}
        for c in _inputs(name, info):
            part = _tuning(c, info, workdir)
            if part is None:
                return None
            out |= part
        return out
    if name in info.get("tuning_seconds", {}):
        # one k-means run learns both bags' words: counted once in an entry made of both
        return {"vocabulary" if name in _TUNED else name: info["tuning_seconds"][name]}
    found = {t: _optimize_seconds(workdir, t, info.get("tuned_on", {}).get(t, "train"))
             for t in _tuning_targets(name, info) or []}
    return None if None in found.values() else found


def _costs(name: str, info: dict, workdir: Path) -> tuple[str, str]:
    """Table cells: seconds per mesh (eigenpairs, signatures, histograms, distances) and tuning seconds per run
    (MPSO runs, vocabulary learning, counted once each) of a descriptor; '-' where it has none."""
    per_mesh = info.get("seconds_per_mesh", {})
    mesh = sum(per_mesh.get(c, 0.0) for c in _base(name, info)) if _inputs(name, info) else per_mesh.get(name)
    eigen = 0.0 if name == "area" else per_mesh.get("eigen", 0.0)
    tuning = _tuning(name, info, workdir)
    return (f"{eigen + mesh:.3f}" if mesh is not None else "-",
            "-" if tuning is None else f"{sum(tuning.values()):.1f}" if tuning else "0")


def _optimize_seconds(workdir: Path, target: str, subset: str) -> float | None:
    try:
        return float(read_optimize_result(Store(workdir).optimize(target, subset)[1])["seconds"])
    except ArtefactError:
        return None


def _standing(on: dict[str, dict], protocols: dict[str, str], marks: dict[str, str], scope: str) -> str:
    """One sentence: where the paper's OWKS stands against the baselines and owks' best leakage-free entry; its rank
    by FT said with its standing in its protocol (:func:`_marks`), which a rank alone overstates."""
    by_ft = sorted(on, key=lambda n: -on[n]["FT"])
    fair = [n for n in by_ft if _leakage_free(protocols[n])]
    free = [n for n in fair if protocols[n].startswith(FREE) and not n.startswith("owks")]
    paper = [n for n in ("owks-global", "owks", "owks-paper") if n in on]
    parts = []
    if paper:
        p = paper[0]
        standing = {BEST: ", the best of its protocol", TIED: ", tied with the best of its protocol"}.get(marks[p], "")
        parts.append(f"the paper's OWKS (`{p}`, {protocols[p]}) ranks {by_ft.index(p) + 1} of {len(by_ft)} by FT "
                     f"on {scope} (FT {on[p]['FT']:.3f}, NN {on[p]['NN']:.3f}{standing})")
    if free:
        parts.append(f"the best training-free baseline is `{free[0]}` (FT {on[free[0]]['FT']:.3f}, "
                     f"NN {on[free[0]]['NN']:.3f})")
    if fair:
        parts.append(f"owks' best leakage-free entry is `{fair[0]}` (FT {on[fair[0]]['FT']:.3f}, "
                     f"NN {on[fair[0]]['NN']:.3f})")
    return ("On this data " + "; ".join(parts) + ".") if parts else ""


@dataclass(frozen=True)
class Evaluation:
    """The report written (``report.md``; ``report.html`` beside it), and its opening (what was scored and the
    metrics of the scored shapes)."""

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
    optimize = background.submit(optimize_section, workdir, out, sorted(info.get("alphas", {})), published, **run)
    try:
        # One BLAS thread here: the workers hold the other cores (two threads each fighting them for the cores made
        # the SHREC'11 evaluation take 19.0 s instead of 15.8-16.3 s).
        with threadpool_limits(limits=1):
            report = _report(store, art, names, info, aliases, published, figures)
    finally:
        background.shutdown(wait=True)
    blocks = [*report.blocks, *optimize.result()]
    path = write_text(store.evaluation("report.md"), render_md(blocks))
    write_text(store.evaluation(HTML), render_html(blocks, out, "owks evaluation report"))
    files = sorted(f.name for f in out.iterdir() if f.is_file() and f.name != FRESH)
    write_text(store.evaluation(FRESH), json.dumps({"key": key, "files": files, "summary": report.summary}) + "\n")
    return Evaluation(path, report.summary)


#: ``W/evaluation/<FRESH>``: the key of the inputs the evaluation was drawn from, its files and its opening; a
#: second evaluate on the same inputs redraws nothing (a SHREC'11 evaluation is ~16 s of figures).
FRESH = "inputs.json"
#: The page beside report.md, the same report with its pictures inside.
HTML = "report.html"
#: The report's layout, part of the inputs' key: a folder drawn by a layout without report.html is drawn again.
LAYOUT = 4


def _inputs_key(store: Store, published: str | None) -> str:
    """Key of everything the evaluation reads: the retrieval artefact (its key names every shape's describe key,
    the alphas and parameters), the optimize results it tabulates, the collection record, ``published``, the
    report's layout and the owks version."""
    from owks_cli import __version__
    from owks_cli.io.artefacts import artefact_info, artefact_key
    from owks_cli.io.keys import canonical_json
    from owks_cli.io.store import SUBSETS

    info = artefact_info(store.retrieval(), "retrieve") or {}
    results = {f"{subset}/{t}": artefact_key(store.optimize(t, subset)[0], "optimize")
               for t in sorted(info.get("alphas", {})) for subset in SUBSETS}
    collection = store.collection()
    payload = {"retrieve": artefact_key(store.retrieval(), "retrieve"), "optimize": results, "published": published,
               "owks": __version__, "layout": LAYOUT,
               "collection": collection.read_text(encoding="utf-8") if collection.exists() else None}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def _fresh(store: Store, key: str) -> Evaluation | None:
    """The evaluation already in ``W/evaluation`` when it was drawn from inputs of ``key`` and every file it wrote
    (both reports among them) is still there; else None."""
    try:
        record = json.loads(store.evaluation(FRESH).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("key") != key or not isinstance(record.get("files"), list):
        return None
    if not all(store.evaluation(str(name)).is_file() for name in [*record["files"], "report.md", HTML]):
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
    """The report's blocks before the optimize section, and its opening as Markdown (what ``owks run`` prints)."""

    blocks: list[Block]
    summary: str


@dataclass(frozen=True)
class _Scores:
    """Every descriptor's mean scores over the queries of one scope, and the bootstrap intervals of
    :data:`INTERVALS` (name -> score -> (lo, hi))."""

    means: dict[str, dict[str, float]]
    intervals: dict[str, dict[str, tuple[float, float]]]


def _scores(D: dict[str, np.ndarray], names: list[str], labels: np.ndarray) -> _Scores:
    """Scores of every descriptor of ``D`` (N, N) over the queries of ``labels`` (N,) that have a class mate, the
    intervals from one resampling of those queries shared by every descriptor (paired)."""
    queries = Queries(labels)
    per = {n: queries.per_query(check_distance_matrix(D[n])[0]) for n in names}
    means = {}
    for n in names:
        average = queries.average(per[n])
        means[n] = {k: average[k] for k in METRICS}
    columns = [(n, k) for n in names for k in INTERVALS]
    lo, hi = bootstrap_interval(np.column_stack([per[n][k][queries.valid] for n, k in columns]), LEVEL)
    intervals: dict[str, dict[str, tuple[float, float]]] = {n: {} for n in names}
    for (n, k), a, b in zip(columns, lo, hi):
        intervals[n][k] = (float(a), float(b))
    return _Scores(means, intervals)


def _group(protocol: str) -> str:
    """The protocol an entry is ranked within: the training-free ones together, whatever alpha they were given."""
    return FREE if protocol.startswith(FREE) else protocol


def _marks(order: list[str], scores: _Scores, protocols: dict[str, str]) -> dict[str, str]:
    """Each entry's standing within its protocol: the highest FT is the best; an entry whose FT interval overlaps
    the best's is tied with it (these queries do not tell the two apart); the others nothing."""
    best: dict[str, str] = {}
    for n in sorted(order, key=lambda n: -scores.means[n]["FT"]):
        best.setdefault(_group(protocols[n]), n)
    marks = {}
    for n in order:
        top = best[_group(protocols[n])]
        lo_top = scores.intervals[top]["FT"][0]
        marks[n] = BEST if n == top else TIED if scores.intervals[n]["FT"][1] >= lo_top else ""
    return marks


def _retrieval_table(order: list[str], scores: _Scores, marks: dict[str, str], label: dict[str, str],
                     extra: dict[str, tuple]) -> Table:
    """The retrieval table of one scope, rows in ``order``: name, ``extra`` cells (protocol, costs, the training
    split's estimate), the scores with their intervals, the standing (``marks``)."""
    rows = tuple((label[n], *extra[n], *(Value(scores.means[n][k], *scores.intervals[n].get(k, (None, None)))
                                         for k in METRICS)) for n in order)
    return Table(("descriptor", "protocol", "s/mesh", "tuning s", "training FT", *METRICS), rows, kind="retrieval",
                 marks=tuple(marks[n] for n in order), mark_head="standing in its protocol")


def _training_ft(D: dict[str, np.ndarray], names: list[str], labels: np.ndarray, train: np.ndarray,
                 info: dict) -> dict[str, str]:
    """Each entry's FT as the training split alone estimates it (docs/method.md §16), as table cells: of the
    held-out folds for what was fitted there (``lda``, ``owks-fused``), of the training queries among the training
    shapes for the others; '-' everywhere without a training class of 2 shapes."""
    if train.size < 2 or np.unique(labels[train], return_counts=True)[1].max(initial=0) < 2:
        return {n: "-" for n in names}
    queries = Queries(labels[train])
    out = {n: queries.mean(D[n][np.ix_(train, train)], ("FT",))["FT"] for n in names}
    fitted = {"owks-fused": info.get("fusion"), "lda": (info.get("selection") or {}).get("lda")}
    out |= {n: record["cv_ft"] for n, record in fitted.items() if record and n in out}
    return {n: f"{v:.3f}" for n, v in out.items()}


def _choice_table(head: str, record: dict) -> Table:
    """The candidates of one choice with their held-out estimates (the objective, FT), the chosen one marked, in
    the order they were tried (the artefact's JSON sorts them as text)."""
    def order(name: str) -> tuple:
        return tuple(float(p) if p.replace(".", "", 1).isdigit() else p for p in name.split("/"))

    rows = tuple((k, f"{record['estimates'][k]:.4f}", f"{record['ft'][k]:.3f}",
                  "chosen" if k == record["chosen"] else "") for k in sorted(record["estimates"], key=order))
    return Table((head, "estimate", "FT", ""), rows, kind="choice")


def _choices_blocks(info: dict, objective: str) -> list[Block]:
    """What the folds of the training split chose (docs/method.md §16), with the scores that chose it."""
    sel = info.get("selection") or {}
    spectrum, lda, fusion = sel.get("spectrum"), sel.get("lda"), info.get("fusion")
    if not (spectrum or lda or fusion or sel.get("metrics")):
        return []
    blocks: list[Block] = [
        Heading("Choices made on the training split (docs/method.md §16)"),
        Para((f"{sel.get('folds')} stratified folds of the {sel.get('n_train')} training shapes (seed "
              f"{sel.get('seed')}); nothing here read a test label. Estimate: the mean over the held-out training "
              f"queries of {_objective(objective)[4:]}, each query ranking every other training shape; what the folds "
              "fit (the learnt metric, the fusion's weights) is fitted without the query's fold.",))]
    if spectrum:
        blocks += [Para((f"ShapeDNA: {spectrum['n']} eigenvalues compared by {spectrum['metric']} (fold scores "
                         f"{_folds(spectrum['fold_scores'])}). {spectrum.get('note', '')}",)),
                   _choice_table("length/metric", spectrum)]
    chosen = sel.get("metrics") or {}
    if chosen:
        candidates = sorted({k for record in chosen.values() for k in record["estimates"]})
        rows = tuple((n, *(f"{r['estimates'][k]:.4f}" if k in r["estimates"] else "-" for k in candidates),
                      r["metric"]) for n, r in chosen.items())
        blocks += [Para(("Metrics of the descriptors beyond the paper (the paper's baselines keep l1): the estimate "
                         "of each candidate.",)),
                   Table(("descriptor", *candidates, "chosen"), rows, kind="choice")]
    if lda:
        blocks += [Para((f"lda: shrunk linear discriminant of {', '.join(lda['inputs'])}; rank {lda['rank']}, "
                         f"shrinkage {lda['shrinkage']:g}, {lda['dimensions']} dimensions (fold scores "
                         f"{_folds(lda['fold_scores'])}).",)),
                   _choice_table("rank/shrinkage", lda)]
    return blocks


def _folds(scores: list[float]) -> str:
    return ", ".join(f"{v:.3f}" for v in scores)


def _published_table(table: dict[str, tuple], title: str) -> Table:
    return Table((title, *METRICS), tuple((k, *map(Value, v)) for k, v in table.items()), kind="published")


def _labels(names: list[str], aliases: dict[str, str]) -> dict[str, str]:
    """Each descriptor's name in the report: ``name (= alias, ...)`` where other descriptors are the same one."""
    same = {name: sorted(a for a, b in aliases.items() if b == name) for name in names}
    return {n: f"{n} (= {', '.join(same[n])})" if same[n] else n for n in names}


def _report(store: Store, art, names: list[str], info: dict, aliases: dict[str, str], published: str | None,
            figures) -> _Report:
    """Metrics, figures and the report's blocks but the optimize section's, from the retrieval artefact."""
    ids, labels = list(art["ids"]), np.asarray(art["labels"])
    test = np.asarray(art["test"], dtype=int)
    D = art["D"]
    protocols = {n: protocol_of(n, info) for n in names}
    _, counts = np.unique(labels[test], return_counts=True)
    # Queries need a class mate: with fewer than 2 test shapes in every class, score on all shapes instead.
    scored = test if test.size and counts.max(initial=0) >= 2 else np.arange(len(ids))
    scope = (f"the test split ({len(scored)} shapes)" if scored is test else
             f"all {len(ids)} shapes (the test split has no class with 2 shapes)")
    Dt = {n: D[n][np.ix_(scored, scored)] for n in names}
    on_test, on_all = _scores(Dt, names, labels[scored]), _scores(D, names, labels)
    for name, rows in (("metrics.json", on_test), ("metrics_all.json", on_all)):
        write_text(store.evaluation(name), json.dumps(rows.means, indent=2) + "\n")
    order = sorted(names, key=lambda n: -on_test.means[n]["FT"])  # stable: equal FT keep the owks-first order
    label = _labels(names, aliases)
    curves = {label[n]: pr_curve(Dt[n], labels[scored]) for n in order}
    highlight = [label[n] for n in order[:PR_HIGHLIGHT]] if len(order) > PR_HIGHLIGHT else None
    figures.pr_curves(curves, store.evaluation("pr_curves.png"), title=f"precision-recall on {scope}",
                      highlight=highlight)

    # Fig. 8: shapes embedded by their dissimilarities, standard WKS against the OWKS protocols.
    panels = {label[n]: classical_mds(D[n]) for n in names}
    figures.embedding_plot(panels, labels, store.evaluation("mds_shapes.png"),
                           f"classical MDS of the shape dissimilarities, all {len(ids)} shapes")
    ranked = _ranked_pictures(store, D, ids, labels, scored, protocols, on_test.means, figures)

    # Table 4: extra- and intra-class scatter of every class.
    scatter_rows = []
    for c in sorted(set(labels.tolist())):
        if (labels == c).sum() < 2:
            continue
        for n in (n for n in names if n == "wks" or n.startswith("owks")):
            extra, intra = scatter(D[n], labels, c)
            ratio = extra / intra if intra else float("inf")
            scatter_rows.append((Name(c), n, f"{extra:.4f}", f"{intra:.4f}", f"{ratio:.2f}"))

    kp_png = _keypoint_figures(store, ids, labels)
    fair = [n for n in order if _leakage_free(protocols[n])]
    flagged = _flagged_blocks(store, ids, labels, D[fair[0]] if fair else None, fair[0] if fair else "")
    training = _training_ft(D, names, labels, np.asarray(art["train"], dtype=int), info)
    extra = {n: (protocols[n], *_costs(n, info, store.root), training[n]) for n in names}
    leak = any(p == TUNED_ALL for p in protocols.values())
    marks_test, marks_all = _marks(order, on_test, protocols), _marks(order, on_all, protocols)
    summary: list[Block] = [
        Heading("owks evaluation report", 1),
        Para((f"{len(ids)} shapes, {len(set(labels.tolist()))} classes; metrics on {scope} unless stated. "
              + ("Nothing was tuned on the scored shapes except where a row says 'tuned on all shapes'. " if leak else
                 "Nothing was learnt from the scored shapes: every tuned entry learnt on the training split only. "
                 if scored is test else "")
              + "`owks-paper` describes each shape with the alpha tuned for its own class: it uses the query's label "
              "(leakage), as the paper does.",)),
        Heading("Retrieval (scored shapes)"),
        _retrieval_table(order, on_test, marks_test, label, extra),
        Para((_intervals_note(len(scored)),)),
        *_paras(_standing(on_test.means, protocols, marks_test, scope)), *_not_computed(info),
        Para((_e_ceiling(labels[scored]),))]
    ref: list[Block] = []
    if published in PUBLISHED:
        what, table = PUBLISHED[published]
        ref = [Heading(f"Published figures ({what}; their numbers, not ours)"),
               _published_table(table, "method (published)"),
               Para(("Compare them with the all-shapes table above: they score every shape.",))]
    report = [
        *summary,
        Para(("Costs: s/mesh is the mean time per mesh of the eigenpairs "
              f"({info.get('seconds_per_mesh', {}).get('eigen', 0):.3g} s, "
              "shared by every spectral descriptor), the signatures, the histograms and the distances; tuning s is the "
              "time of the MPSO runs (or of learning a vocabulary) for the whole collection. Histogram bin ranges are "
              f"pooled from the {info.get('ranges_from', 'training split')} for every descriptor; 'training-free' "
              "entries learn nothing else.",)),
        *flagged,
        *_choices_blocks(info, (info.get("fusion") or {}).get("objective", "ft+dcg")),
        *_fusion_blocks(info, store, figures),
        Heading("Retrieval (all shapes)"),
        Para(("Every shape is a query here, the training shapes too: entries tuned on the training split have seen "
              "their labels, so compare the scored-shapes table for them. Rows in the scored table's order.",)),
        _retrieval_table(order, on_all, marks_all, label, extra),
        *_paras(_standing(on_all.means, protocols, marks_all, f"all {len(ids)} shapes")),
        *ref,
        Heading("Precision-recall"),
        Image("precision-recall" + (f"; in colour the {PR_HIGHLIGHT} entries best by test FT, the others grey"
                                    if highlight else ""), "pr_curves.png"),
        Heading("Ranked lists (like the paper's Tables 5 and 6)"), *[Image(name, png.name) for name, png in ranked],
        Heading("Embeddings"), Image("MDS of shapes", "mds_shapes.png"),
        *([Image("keypoints by multi-scale WKS", kp_png.name), Image("OWKS and keypoints", "keypoints.png")]
          if kp_png else []),
        Heading("Intra- and extra-class scatter (like the paper's Table 4)"),
        Table(("class", "descriptor", "extra-class", "intra-class", "ratio"), tuple(scatter_rows), kind="scatter"),
    ]
    return _Report(report, render_md(summary).rstrip("\n"))


#: Flagged shapes listed in the report; the rest are counted.
FLAGGED_ROWS = 30


def shape_flags(info: dict) -> list[str]:
    """Why a shape's spectrum may mislead, from its laplacian artefact's ``info``: several components (each adds a
    zero eigenvalue, and a small one a spectrum of its own), non-manifold edges, pinch vertices (each an eigenvalue
    near zero), boundaries, repairs that dropped or split part of the input."""
    stats, flags = info.get("stats", {}), []
    if stats.get("components", 1) > 1:
        flags.append(f"{stats['components']} connected components ({stats['components']} zero eigenvalues)")
    if stats.get("nonmanifold_edges"):
        flags.append(f"{stats['nonmanifold_edges']} non-manifold edges")
    if stats.get("pinch_vertices"):
        flags.append(f"{stats['pinch_vertices']} pinch vertices (parts touching in a point: eigenvalues near zero)")
    if stats.get("boundary_edges"):
        flags.append(f"open surface ({stats['boundary_edges']} boundary edges)")
    flags += [r for r in info.get("repairs", []) if (r.startswith("dropped") and "component" in r)
              or r.startswith("split")]
    return flags


def _flagged_blocks(store: Store, ids: list[str], labels: np.ndarray, D: np.ndarray | None,
                    best: str) -> list[Block]:
    """The shapes whose geometry is degenerate for spectral descriptors (:func:`shape_flags`), with where the best
    leakage-free entry ranks them: each stays in every ranking, flagged rather than silently misplaced."""
    from owks_cli.io.artefacts import artefact_info

    rows = []
    for i, mid in enumerate(ids):
        flags = shape_flags(artefact_info(store.mesh(mid, "laplacian"), "laplacian") or {})
        if not flags:
            continue
        cells: tuple = (Name(mid), Name(str(labels[i])), "; ".join(flags))
        if D is not None:
            d = D[i].copy()
            d[i] = np.inf
            j = int(np.argmin(d))
            cells += (Name(ids[j]), Name(str(labels[j])), "yes" if labels[j] == labels[i] else "no")
        rows.append(cells)
    if not rows:
        return []
    head = ("shape", "class", "why", *((f"nearest by {best}", "its class", "same class") if D is not None else ()))
    more = len(rows) - FLAGGED_ROWS
    return [Heading("Shapes flagged"),
            Para((f"{len(rows)} of {len(ids)} shapes have geometry that spectral descriptors read with care; they "
                  "are ranked like every other shape." + (f" The first {FLAGGED_ROWS} are listed." if more > 0
                                                          else ""),)),
            Table(head, tuple(rows[:FLAGGED_ROWS]), kind="flagged")]


def _paras(text: str) -> list[Para]:
    return [Para((text,))] if text else []


def _intervals_note(n_scored: int) -> str:
    return (f"{', '.join(INTERVALS)}: the mean over the scored queries and its {LEVEL:.0%} bootstrap interval "
            f"({RESAMPLES} resamples of the {n_scored} queries, seed {SEED}, the same resamples for every row). Rows "
            "by FT; 'tied with the best': the entry's FT interval overlaps that of its protocol's best, so these "
            "queries do not tell the two apart.")


def _not_computed(info: dict) -> list[Block]:
    """The descriptors left out of the tables, each with why (retrieve's ``skipped``)."""
    skipped = info.get("skipped", {})
    if not skipped:
        return []
    return [Bullets("Not computed:", tuple((f"`{n}`: ", Name(why)) for n, why in sorted(skipped.items())))]


def _e_ceiling(labels: np.ndarray) -> str:
    """Why E is the same in most rows: its largest value for these class sizes (docs/method.md §10)."""
    _, codes, counts = np.unique(labels, return_inverse=True, return_counts=True)
    C = counts[codes.reshape(-1)] - 1
    C = C[C > 0]
    ceiling = float(np.mean(2 * C / (E_DEPTH + C))) if C.size else float("nan")
    return (f"E looks at the top {E_DEPTH} results and divides by 32 whatever the class size, so with these "
            f"classes (2 to {C.max() + 1 if C.size else 0} scored shapes) no ranking can score more than "
            f"{ceiling:.3f}: a row at that value retrieves every class mate within the top {E_DEPTH}.")


def _objective(objective: str) -> str:
    """What the fusion's swarm minimised (:class:`owks_cli.core.retrieval.fusion.FusionFitness`): one minus the
    mean of the objective's scores, e.g. ``1 - (FT + DCG)/2``."""
    keys = SCORES[objective]
    return f"1 - {keys[0]}" if len(keys) == 1 else f"1 - ({' + '.join(keys)})/{len(keys)}"


def _fusion_blocks(info: dict, store: Store, figures) -> list[Block]:
    """The fusion's section: what the folds chose, the weights, the trace figure; or why it was not computed."""
    fusion = info.get("fusion")
    if not fusion:
        reason = info.get("skipped", {}).get("owks-fused")
        return [Heading("owks-fused"), Para(("Not computed: ", Name(reason)))] if reason else []
    try:
        art = read_artefact(store.fusion(), "fusion")
    except ArtefactError as exc:
        return [Heading("owks-fused"), Para(("Trace not shown: ", Name(str(exc))))]
    est = fusion["estimates"]
    alone = est.get("alone", {})
    rows = tuple((n, f"{w:.3f}", f"{alone[n]:.4f}" if n in alone else "-") for n, w in fusion["weights"].items())
    notes: tuple = ((" Not computed, so left out: ", Name(", ".join(fusion["missing"])), ".")
                    if fusion["missing"] else ())
    if fusion.get("flat_runs"):
        notes += (f" In {fusion['flat_runs']} of {len(art['seeds'])} runs every weight vector tried scored the "
                  "same on the training queries: there the weights are the swarm's first best, not a preference "
                  "the training data expressed.",)
    left = [step[0] for step in fusion.get("elimination", [])]
    blend = (f" The learnt metric's share (estimates by share: {_estimates(est, 'blend')}): "
             f"{fusion['blend']:g}." if fusion.get("blend") is not None else "")
    copies = fusion.get("copies")
    if copies:
        blend += (f" Every estimate, and each fit of the weights, also scored {copies['copies']} perturbed copies "
                  f"of the training shapes ({', '.join(copies['entries'])}) as queries, weighing as much as the "
                  f"clean ones; the copies' held-out FT: {copies['cv_ft']:.3f}.")
    blocks: list[Block] = [
        Heading("owks-fused: MPSO-tuned fusion chosen on folds (docs/method.md §13, §16)"),
        Para((f"Kept: {fusion['chosen']} (held-out estimate {fusion['estimate']:.4f}, training FT "
              f"{fusion['cv_ft']:.3f}; fold scores {_folds(fusion['fold_scores'])}). Components left out by "
              f"backward elimination with equal weights: {', '.join(left) or 'none'}. The swarm's weights pulled "
              f"towards equal weights by {fusion['shrinkage']:g} (estimates by pull: "
              f"{_estimates(est, 'shrinkage')}).{blend} "
              + (f"Weights tuned by {len(art['seeds'])} MPSO runs on the {fusion['n_train']} training shapes, "
                 f"minimising {_objective(fusion['objective'])} over their queries." if len(art["seeds"]) else
                 "No swarm on the whole training split: one component or the learnt metric alone carries the "
                 "weights the folds chose."), *notes)),
        Table(("component", "weight", "estimate alone"), rows, kind="fusion")]
    if len(art["seeds"]):
        png = figures.fusion_picture(art["gbest_fitness"], fusion["weights"], "owks-fused",
                                     store.evaluation("mpso_fusion.png"))
        blocks.append(Image("fusion MPSO", png.name))
    return blocks


def _estimates(est: dict, choice: str) -> str:
    """The held-out estimates of one of the fusion's choices (``shrinkage``, ``blend``) and, where several share the
    best, their margins, which chose among them."""
    by, margins = est.get(choice, {}), est.get(f"{choice} margin", {})
    text = ", ".join(f"{float(k):g}: {v:.4f}" for k, v in by.items())
    tied = [k for k, v in by.items() if v == max(by.values())]
    if len(tied) > 1 and margins:
        text += ("; equal best, told apart by the held-out margin: "
                 + ", ".join(f"{float(k):g}: {margins[k]:.3f}" for k in tied))
    return text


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
