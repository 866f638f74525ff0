"""The evaluate stage: SHREC metrics, PR curves, embeddings, scatter and MPSO tables, and ``report.md``.

Works from cached artefacts only (``distances.h5``, ``optimize/*``, ``describe.h5``): no eigenpair is
computed here. Every metric is reported on the test split (the shapes no optimiser saw) and on all shapes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from owks_cli.core.retrieval.distances import pairwise_distances, scatter
from owks_cli.core.retrieval.embedding import classical_mds
from owks_cli.core.retrieval.metrics import pr_curve, retrieval_metrics
from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact
from owks_cli.io.atomic import write_text
from owks_cli.io.store import Store
from owks_cli.stages.report import optimize_summary

METRICS = ("NN", "FT", "ST", "E", "DCG")

#: docs/method.md §11: the paper's SHREC'15 figures, printed beside ours and labelled as the paper's.
PAPER = {
    "WKS (plain)": (0.134, 0.074, 0.137, 0.083, 0.408),
    "FVF-HKS": (0.960, 0.725, 0.809, 0.644, 0.913),
    "OWKS (paper)": (0.969, 0.732, 0.810, 0.656, 0.936),
    "SV-LSF (best SHREC'15 run)": (1.000, 0.997, 1.000, 0.836, 1.000),
}


def _labelled(rows: dict[str, dict], aliases: dict[str, str]) -> dict[str, dict]:
    """Rows keyed ``name (= alias, ...)`` where other descriptors are the same one (computed once)."""
    same = {name: sorted(a for a, b in aliases.items() if b == name) for name in rows}
    return {(f"{n} (= {', '.join(same[n])})" if same[n] else n): m for n, m in rows.items()}


def _table(rows: dict[str, dict], title: str) -> str:
    out = [f"| {title} | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
    for name, m in rows.items():
        out.append(f"| {name} | " + " | ".join(f"{m[k]:.3f}" for k in METRICS) + " |")
    return "\n".join(out)


@dataclass(frozen=True)
class Evaluation:
    """The report written, and its opening (what was scored and the metrics of the scored shapes)."""

    report: Path
    summary: str


def evaluate(workdir: Path) -> Evaluation:
    """Write ``W/evaluation/`` from the cached artefacts."""
    from owks_cli.io import figures  # matplotlib: imported only when drawing, to keep the command line quick

    workdir = Path(workdir)
    store = Store(workdir)
    art = read_artefact(store.retrieval(), "retrieve", require=("ids", "labels", "D", "test"))
    out = store.evaluation()
    ids, labels = list(art["ids"]), np.asarray(art["labels"])
    test = np.asarray(art["test"], dtype=int)
    D = art["D"]
    names = sorted(D, key=lambda n: (not n.startswith("owks"), n))
    aliases = art.attrs["info"].get("aliases", {})
    _, counts = np.unique(labels[test], return_counts=True)
    # Queries need a class mate: with fewer than 2 test shapes in every class, score on all shapes instead.
    scored = test if test.size and counts.max(initial=0) >= 2 else np.arange(len(ids))
    scope = (f"the test split ({len(scored)} shapes, never seen by the optimiser)" if scored is test else
             f"all {len(ids)} shapes (the test split has no class with 2 shapes)")
    on_test, on_all, curves = {}, {}, {}
    for name in names:
        Dt = D[name][np.ix_(scored, scored)]
        on_test[name] = retrieval_metrics(Dt, labels[scored])
        on_all[name] = retrieval_metrics(D[name], labels)
        curves[name] = pr_curve(Dt, labels[scored])
    for name, rows in (("metrics.json", on_test), ("metrics_all.json", on_all)):
        write_text(store.evaluation(name), json.dumps({n: {k: rows[n][k] for k in METRICS} for n in names}, indent=2) + "\n")
    figures.pr_curves(curves, store.evaluation("pr_curves.png"), title=f"{len(scored)} shapes scored")

    # Fig. 8: shapes embedded by their dissimilarities, standard WKS against the OWKS protocols.
    panels = {n: classical_mds(D[n]) for n in names if n in ("wks", "owks") or n.startswith("owks-")}
    figures.embedding_plot(panels, labels, store.evaluation("mds_shapes.png"), "classical MDS of shape dissimilarities")

    # Table 4: extra- and intra-class scatter of every class.
    scatter_rows = ["| class | descriptor | extra-class | intra-class | ratio |", "|---|---|---|---|---|"]
    for c in sorted(set(labels.tolist())):
        if (labels == c).sum() < 2:
            continue
        for n in panels:
            extra, intra = scatter(D[n], labels, c)
            scatter_rows.append(f"| {c} | {n} | {extra:.4f} | {intra:.4f} | {extra / intra if intra else float('inf'):.2f} |")

    kp_png = _keypoint_figures(store, ids, labels)
    opt_md = optimize_summary(workdir, out, sorted(art.attrs["info"].get("alphas", {})))
    summary = [
        "# owks evaluation report", "",
        f"{len(ids)} shapes, {len(set(labels.tolist()))} classes; metrics on {scope} unless stated. "
        "`owks-paper` describes each shape with the alpha tuned for its own class: it uses the query's label "
        "(leakage), as the paper does.", "",
        "## Retrieval (scored shapes)", "", _table(_labelled(on_test, aliases), "descriptor"), ""]
    report = [
        *summary,
        "## Retrieval (all shapes)", "", _table(_labelled(on_all, aliases), "descriptor"), "",
        "## The paper's figures (SHREC'15, 1200 shapes; the paper's numbers, not ours)", "",
        _table({k: dict(zip(METRICS, v)) for k, v in PAPER.items()}, "method (paper)"), "",
        "![precision-recall](pr_curves.png)", "",
        "## Embeddings", "", "![MDS of shapes](mds_shapes.png)", "",
        *( [f"![keypoints]({kp_png.name})", ""] if kp_png else []),
        "## Intra- and extra-class scatter (like the paper's Table 4)", "", "\n".join(scatter_rows), "",
        opt_md,
    ]
    path = write_text(store.evaluation("report.md"), "\n".join(report) + "\n")
    return Evaluation(path, "\n".join(summary))


def _keypoint_figures(store: Store, ids: list[str], labels: np.ndarray) -> Path | None:
    """Fig. 7c/d: MDS of the keypoints of one class's shapes by their multi-scale WKS; Fig. 7 top."""
    from owks_cli.io import figures

    cls = sorted(set(labels.tolist()))[0]
    members = [ids[i] for i in range(len(ids)) if labels[i] == cls]
    vectors, owner = [], []
    for mid in members:
        try:
            art = read_artefact(store.mesh(mid, "describe"), "describe")
        except ArtefactError:
            continue
        kp = np.asarray(art["keypoints"], dtype=int)
        vectors.append(np.asarray(art["wks_multiscale"])[kp])
        owner += [mid] * len(kp)
    if sum(len(v) for v in vectors) < 3:
        return None
    X = np.concatenate(vectors)
    Y = classical_mds(pairwise_distances(X, "l1"))
    path = figures.embedding_plot({f"{cls}: keypoints by multi-scale WKS": Y}, owner,
                                  store.evaluation("mds_keypoints.png"))
    lap = read_artefact(store.mesh(members[0], "laplacian"), "laplacian")
    art = read_artefact(store.mesh(members[0], "describe"), "describe")
    figures.keypoint_picture(lap["V"], lap["F"], art["owks"], np.asarray(art["keypoints"], int),
                             store.evaluation("keypoints.png"),
                             f"{members[0]}: OWKS(s, e1), {len(art['keypoints'])} keypoints")
    return path
