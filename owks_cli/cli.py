"""The ``owks`` command line: thin Typer commands over the stages."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

from owks_cli.errors import OwksError

if TYPE_CHECKING:
    from owks_cli.batch import Summary
    from owks_cli.config import Config

app = typer.Typer(
    add_completion=False,
    # Plain usage errors: the usage line and one "Error:" line, not a framed panel.
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
    help="Optimized wave kernel signature (OWKS) pipeline for deformable 3D shape retrieval.\n\n"
    "Stages read and write HDF5 artefacts under WORKDIR/meshes/<id>/; each stage computes its missing "
    "or stale parents, so any stage can be run directly on a dataset folder.",
)

_state = {"debug": False}

ConfigOpt = typer.Option(None, "--config", "-c", help="YAML config file, or the name of one shipped with owks "
                         "(e.g. shrec11); see owks config show.")
SetOpt = typer.Option([], "--set", help="Override a config value, e.g. --set eigen.k=200 (repeatable).")
WorkdirOpt = typer.Option(None, "--workdir", "-w", help="Artefact folder (default: the config's workdir).")
JobsOpt = typer.Option(None, "--jobs", "-j", help="Parallel workers (joblib loky); one BLAS thread each.")
PathsArg = typer.Argument(..., metavar="PATH", help="Mesh files (OFF/OBJ/PLY/STL) or folders searched recursively; "
                          "in a work folder bound to a collection, also its mesh ids.")
RetuneOpt = typer.Option(False, "--retune", help="Accept a changed collection (meshes added, removed or changed, "
                         "new labels or parameters) and re-tune W's results on it; without it such a command is "
                         "refused, so that nothing of the collection is replaced unasked.")


def _version(value: bool) -> None:
    if value:
        from owks_cli import __version__

        typer.echo(f"owks {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of failures."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    _state["debug"] = debug


def _config(config: Optional[Path], sets: List[str], **options) -> Config:
    """Load the config and apply explicit command-line options (already typed) on top of ``--set``.

    Without ``--config``, a work folder bound to a collection (``-w``) lends its collection's parameters as the
    defaults, so that a command on some of its shapes describes them as the collection did.
    """
    from owks_cli.config import load_config
    from owks_cli.io.collection import read_collection

    values = {k: v for k, v in options.items() if v is not None}
    base = None
    if config is None and values.get("workdir") is not None:
        record = read_collection(values["workdir"])
        base = record["parameters"] if record else None
    return load_config(config, list(sets), values, base=base)


def _legacy_note(cfg: Config) -> None:
    from owks_cli.io.store import Store
    old = Store(cfg.workdir).legacy_optimize_results()
    if old:
        typer.echo(f"  note: {len(old)} optimize results of an older owks in {old[0].parent} are not read (results "
                   "now live in optimize/train/ and optimize/all/); the missing ones are recomputed", err=True)


def _finish(summary: Summary) -> None:
    """Print the batch summary; exit with status 1 when any mesh or target failed."""
    for line, failure in summary.lines(_state["debug"]):
        typer.secho(line, err=True, fg="red" if failure else None)
    if summary.failed_ids():
        raise typer.Exit(1)


def _notes(notes: List[str]) -> None:
    for note in notes:
        typer.echo(f"  note: {note}", err=True)


def _meshes(paths: List[Path], cfg: Config, alpha: Optional[float] = None):
    """The meshes of a per-mesh command, checked against W's collection (io/collection.py); and the alpha to
    describe them at (the collection's unless given)."""
    from owks_cli import pipeline
    from owks_cli.io.collection import check_meshes, read_collection

    record = read_collection(cfg.workdir) or {"meshes": {}}
    # a mesh id of W's collection stands for its file (owks describe cat0 -w W)
    paths = [Path(record["meshes"][str(p)]["path"]) if not p.exists() and str(p) in record["meshes"] else p
             for p in paths]
    ds = pipeline.unlabelled(paths)
    return ds, check_meshes(cfg.workdir, ds.ids, ds.paths, cfg, alpha)


def _spectral(paths: List[Path], cfg: Config, upto: str) -> None:
    from owks_cli import pipeline
    from owks_cli.batch import Summary
    summary = Summary()
    ds, _ = _meshes(paths, cfg)
    pipeline.spectral(ds, cfg, summary, upto, by_keys=True)
    if summary.outcomes and all(o.status == "reused" for o in summary.outcomes):
        typer.echo(f"nothing to do: the {len(ds.ids)} meshes' artefacts are fresh (decided from their keys; the "
                   "arrays are verified where a stage reads them)", err=True)
    _finish(summary)


@app.command()
def laplacian(
    paths: List[Path] = PathsArg,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    mass: Optional[str] = typer.Option(None, help="Mass matrix: voronoi (default) or barycentric."),
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """Validate meshes, normalise to unit area, and write the cotangent stiffness and lumped mass."""
    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"laplacian.mass": mass})
    _spectral(paths, cfg, "laplacian")


@app.command()
def eigen(
    paths: List[Path] = PathsArg,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    k: Optional[int] = typer.Option(None, "--k", help="Number of eigenpairs (default 300; clamped to n-1)."),
    solver: Optional[str] = typer.Option(None, help="Eigensolver: reference (scipy eigsh shift-invert), fast "
                                         "(certified block Lanczos), auto (fast, falling back to reference)."),
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """Compute the k smallest generalized eigenpairs L phi = lambda M phi (M-orthonormal, ascending)."""
    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"eigen.k": k, "eigen.solver": solver})
    _spectral(paths, cfg, "eigen")


def _dataset(paths: List[Path] | None, cfg: Config):
    from owks_cli import pipeline
    return pipeline.dataset_from(cfg, [str(p) for p in paths] if paths else None)


def _bind(ds, cfg: Config, paths: List[Path] | None, retune: bool, whole: bool) -> str:
    """Check ``ds`` against W's collection, binding W to it the first time (io/collection.py); prints the notes
    and returns "collection" or "subset"."""
    from owks_cli.io.collection import bind

    mode, notes = bind(cfg.workdir, ds, cfg, [str(p) for p in paths] if paths else [cfg.dataset], retune, whole)
    _notes(notes)
    return mode


@app.command()
def describe(
    paths: List[Path] = PathsArg,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    alpha: Optional[float] = typer.Option(None, help="WKS variance factor for OWKS (sigma = alpha * delta); default: "
                                          "the alpha W's collection is described at, else wks.alpha."),
    alpha_from: Optional[Path] = typer.Option(None, help="Take alpha_opt from an optimize result "
                                              "(W/optimize/<train|all>/<class>.json)."),
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """Write OWKS(s, e_1), its keypoints and the baseline signatures (WKS, HKS, SI-HKS, GPS) per mesh.

    Also writes W/keypoints/<id>.ply (keypoints in red) and <id>.png (OWKS as colour, keypoints marked; not with
    --set keypoints.pictures=false). run and retrieve write them too.
    """
    import math

    from owks_cli import pipeline
    from owks_cli.batch import Summary
    from owks_cli.errors import ConfigError
    from owks_cli.io.optimize_result import read_optimize_result

    cfg = _config(config, sets, workdir=workdir, jobs=jobs)
    if alpha is not None and alpha_from is not None:
        raise ConfigError("--alpha and --alpha-from: give one of them")
    if alpha_from is not None:
        alpha = float(read_optimize_result(alpha_from)["alpha_opt"])
    from owks_cli.config import ALPHA_RANGE

    if alpha is not None and not (math.isfinite(alpha) and ALPHA_RANGE[0] <= alpha <= ALPHA_RANGE[1]):
        raise ConfigError(f"--alpha: expected a number from {ALPHA_RANGE[0]:g} to {ALPHA_RANGE[1]:g} (sigma = alpha "
                          f"* delta; beyond, the WKS weights underflow or flatten), got {alpha:g}")
    ds, alpha = _meshes(paths, cfg, alpha)
    alpha = cfg.wks.alpha if alpha is None else alpha
    summary = Summary()
    pipeline.describe(ds, cfg, summary, alpha)
    typer.echo(f"alpha = {alpha:g}; keypoints in {Path(cfg.workdir) / 'keypoints'}", err=True)
    _finish(summary)


@app.command()
def optimize(
    dataset: Optional[List[Path]] = typer.Argument(None, metavar="DATASET",
                                                   help="Dataset folder (default: the config's dataset)."),
    cls: Optional[List[str]] = typer.Option(None, "--class", help="Class to tune (repeatable)."),
    all_classes: bool = typer.Option(False, "--all-classes", help="Tune every class."),
    global_: bool = typer.Option(False, "--global", help="Tune one alpha for all classes jointly (mean class "
                                 "fitness and the discriminative within/between ratio)."),
    train_split: bool = typer.Option(False, "--train-split", help="Use only the training half of each class."),
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    runs: Optional[int] = typer.Option(None, help="Repeated MPSO runs with seeds seed..seed+runs-1 (default 10)."),
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
    retune: bool = RetuneOpt,
) -> None:
    """Tune the WKS variance alpha with the modified particle swarm (paper section 3, docs/method.md §8)."""
    from owks_cli import pipeline
    from owks_cli.batch import Summary
    from owks_cli.errors import ConfigError
    from owks_cli.io.atomic import write_text
    from owks_cli.io.store import Store
    from owks_cli.stages.optimize import GLOBAL
    from owks_cli.stages.report import optimize_summary

    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"mpso.runs": runs})
    ds = _dataset(dataset, cfg)
    targets = list(cls or []) + (ds.classes if all_classes else []) + (list(GLOBAL) if global_ else [])
    if not targets:
        raise ConfigError("optimize: name a --class, or give --all-classes or --global")
    subset = "train" if train_split else "all"
    typer.echo(f"{len(ds.ids)} meshes, classes from {ds.rule}: {', '.join(ds.classes)}", err=True)
    _legacy_note(cfg)
    summary = Summary()
    needed, targets = pipeline.check_targets(ds, targets, subset, summary)
    _bind(ds, cfg, dataset, retune, whole=True)
    needed = pipeline.spectral(needed, cfg, summary)
    results = pipeline.optimize(needed, cfg, summary, targets, subset)
    folder = Store(cfg.workdir).optimize_folder(subset)
    if results:
        write_text(folder / "summary.md", optimize_summary(Path(cfg.workdir), folder, sorted(results), cfg.published,
                                                             **cfg.workers))
    typer.echo(f"results in {folder} (summary.md, <target>.json, traces mpso_<target>.png)", err=True)
    _finish(summary)


@app.command()
def retrieve(
    dataset: Optional[List[Path]] = typer.Argument(None, metavar="DATASET",
                                                   help="Dataset folder (default: the config's dataset)."),
    query: Optional[str] = typer.Option(None, help="Mesh id (or file) whose ranked list to print."),
    top: Optional[int] = typer.Option(None, help="Length of the printed ranked list (default 6)."),
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
    retune: bool = RetuneOpt,
) -> None:
    """Histogram every descriptor over shared bins and write the l1 dissimilarity matrices.

    Uses the verified optimize results in WORKDIR/optimize/train (else optimize/all) for the OWKS protocols
    (paper, global, multi-alpha); the global alpha, which owks is described at, is tuned on the training
    split first when there is none. Also writes WORKDIR/index.h5, which owks query and owks add read.
    Given some of W's collection's shapes, it describes those and prints their lists (--query), leaving the
    collection's distances and index as they are.
    """
    from owks_cli import pipeline
    from owks_cli.batch import Summary
    from owks_cli.io.store import SUBSETS, Store
    from owks_cli.stages.optimize import load_alphas
    from owks_cli.stages.query import ensure_index
    from owks_cli.stages.retrieve import build_retrieval

    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"retrieval.top": top})
    ds = _dataset(dataset, cfg)
    mode = _bind(ds, cfg, dataset, retune, whole=False)
    summary = Summary()
    if mode == "subset":
        from owks_cli.io.collection import read_collection

        pipeline.describe(ds, cfg, summary, read_collection(cfg.workdir).get("describe_alpha", cfg.wks.alpha))
        _query_lists(cfg, query)
        _finish(summary)
        return
    ds = pipeline.spectral(ds, cfg, summary)
    _legacy_note(cfg)
    alphas, tuned_on, notes = load_alphas(ds, Path(cfg.workdir), cfg)
    for note in notes:
        typer.echo(f"  note: {note}", err=True)
    # A class whose result is there but stale (made for other shapes or parameters, or edited) is tuned again: left
    # out, its shapes would silently take the global alpha in owks-paper
    stale = [c for c in ds.classes if c not in alphas and len(ds.members(c, "train")) >= 2
             and any(Store(cfg.workdir).optimize(c, subset)[1].exists() for subset in SUBSETS)]
    if stale:
        typer.echo(f"  re-tuning {len(stale)} class{'es' if len(stale) > 1 else ''} whose results are stale "
                   f"({', '.join(stale[:5])}{', ...' if len(stale) > 5 else ''}) on the training split", err=True)
    if "global" not in alphas:
        # owks is described at the global alpha: a missing parent, computed like the others (training split)
        typer.echo("  no global alpha for these shapes yet: tuning it on the training split", err=True)
    todo = stale + (["global"] if "global" not in alphas else [])
    if todo:
        found = pipeline.optimize(ds, cfg, summary, todo, "train")
        alphas.update({t: r["alpha_opt"] for t, r in found.items()})
        tuned_on.update({t: "train" for t in found})
    alpha = alphas.get("global", cfg.wks.alpha)
    ds = pipeline.describe(ds, cfg, summary, alpha, collection=True)
    path = build_retrieval(ds, Path(cfg.workdir), cfg, alphas, alpha, tuned_on=tuned_on)
    index, notes = ensure_index(ds, Path(cfg.workdir), cfg)
    _notes(notes)
    typer.echo(f"distances: {path}; index: {index}", err=True)
    _query_lists(cfg, query)
    _finish(summary)


def _query_lists(cfg: Config, query: Optional[str]) -> None:
    from owks_cli.io.exports import query_lists
    if query is not None:
        lines, tsv = query_lists(Path(cfg.workdir), query, cfg.retrieval.top)
        typer.echo("\n".join(lines))
        typer.echo(f"ranked lists: {tsv}", err=True)


@app.command()
def evaluate(
    workdir: Optional[Path] = WorkdirOpt,
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
    queries: Optional[Path] = typer.Option(None, "--queries", help="Score the meshes of this folder as queries "
                                           "against the indexed collection instead (none of them joins it)."),
    labels: Optional[Path] = typer.Option(None, "--labels", help="With --queries: their classes (a .cla file or a "
                                          "FILE<TAB>CLASS TSV); default: the folder's own labels rule."),
    jobs: Optional[int] = JobsOpt,
) -> None:
    """SHREC metrics (NN, FT, ST, E, DCG), PR curves, embeddings and the report, from cached artefacts.

    With --queries DIR: every mesh of DIR is ranked against the collection (owks query) and scored with the
    collection's class sizes; the tables go to W/queries/evaluation/<DIR>-<key>/ (report.md, metrics.json,
    pr.png), and W's own evaluation is left as it is.
    """
    from owks_cli.stages.evaluate import evaluate as run_evaluate

    cfg = _config(config, sets, workdir=workdir, jobs=jobs)
    if queries is not None:
        _evaluate_queries(cfg, queries, labels)
        return
    if labels is not None:
        from owks_cli.errors import ConfigError

        raise ConfigError("--labels: only with --queries (the collection's own labels are in W/collection.json)")
    evaluation = run_evaluate(Path(cfg.workdir), cfg.published, **cfg.workers)
    if evaluation.fresh:
        typer.echo(f"  note: {FRESH_NOTE}", err=True)
    typer.echo(evaluation.summary)
    typer.echo(f"report: {evaluation.report.with_suffix('.html')} (and .md)", err=True)


def _evaluate_queries(cfg: Config, folder: Path, labels: Optional[Path]) -> None:
    from owks_cli import pipeline
    from owks_cli.batch import Summary
    from owks_cli.io.dataset import load_dataset
    from owks_cli.stages.query import score_queries, write_query_evaluation

    found = load_dataset([folder], labels, cfg.split.train_fraction, cfg.split.seed)
    summary = Summary()
    index, placed = pipeline.query(found.paths, Path(cfg.workdir), summary, cfg.workers)
    by_path = dict(zip(map(str, found.paths), found.labels))
    if placed:
        query_labels = [by_path[p.source] for p in placed]
        metrics, curves = score_queries(index, placed, query_labels)
        out = write_query_evaluation(Path(cfg.workdir), str(folder), index, placed, query_labels, metrics, curves)
        width = max(len(n) for n in metrics)
        typer.echo(f"{len(placed)} queries from {folder} (labels from {found.rule}) against {len(index.ids)} shapes")
        typer.echo(f"{'descriptor':<{width}}  " + "  ".join(f"{k:>5}" for k in ("NN", "FT", "ST", "E", "DCG")))
        for name in sorted(metrics, key=lambda n: -metrics[n]["FT"]):
            typer.echo(f"{name:<{width}}  " + "  ".join(f"{metrics[name][k]:5.3f}" for k in ("NN", "FT", "ST", "E",
                                                                                             "DCG")))
        typer.echo(f"report: {out / 'report.md'}", err=True)
    _finish(summary)


@app.command()
def run(
    config: Path = typer.Argument(..., metavar="CONFIG|DATASET", help="YAML config file or the name of one "
                                  "shipped with owks (e.g. demo, shrec11; see owks config show); or a dataset "
                                  "folder, run with the defaults into runs/<folder name> (or -w)."),
    sets: List[str] = SetOpt,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    retune: bool = RetuneOpt,
) -> None:
    """The whole SHREC-style run: laplacian, eigen, optimize, describe, retrieve (with the index), evaluate.

    Every fresh artefact is reused. The first run binds the work folder to its collection; a later run on a
    changed collection or with other parameters is refused unless --retune says to re-tune it.
    """
    from owks_cli import pipeline

    dataset = None
    if config.is_dir():  # a dataset folder: the defaults, its own work folder
        dataset = config.resolve()
        workdir = workdir if workdir is not None else Path("runs").resolve() / dataset.name
        config = None
    cfg = _config(config, sets, workdir=workdir, jobs=jobs, dataset=dataset)
    ds = pipeline.dataset_from(cfg)
    shown = ", ".join(ds.classes[:12]) + (", ..." if len(ds.classes) > 12 else "")
    typer.echo(f"{len(ds.ids)} meshes, {len(ds.classes)} classes (labels from {ds.rule}: {shown}); "
               f"train {len(ds.train)} / test {len(ds.test)}", err=True)
    _bind(ds, cfg, None, retune, whole=True)
    _legacy_note(cfg)
    result = pipeline.run(ds, cfg)
    for c in result.untuned:
        typer.echo(f"  {c}: fewer than 2 training shapes, not tuned (described with the global alpha)", err=True)
    _notes(result.notes + ([FRESH_NOTE] if result.evaluation is not None and result.evaluation.fresh else []))
    if result.evaluation is not None:
        typer.echo(result.evaluation.summary)
    typer.echo("time per stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.times.items()), err=True)
    if result.evaluation is not None:
        typer.echo(f"report: {result.evaluation.report.with_suffix('.html')} (and .md)", err=True)
    _finish(result.summary)
    if result.evaluation is None:  # no mesh failed, yet the run could not end in a report
        raise typer.Exit(1)


FRESH_NOTE = "evaluate: nothing redrawn, the report was drawn from these very artefacts"

FORMATS = ("table", "tsv", "json")
IndexedOpt = typer.Option(..., "--workdir", "-w", help="Work folder of an indexed collection (left by owks run or "
                          "owks retrieve: W/index.h5).")


@app.command()
def query(
    meshes: List[Path] = typer.Argument(..., metavar="MESH", help="Query meshes (OFF/OBJ/PLY/STL files, or folders "
                                        "searched recursively); none of them joins the collection."),
    workdir: Path = IndexedOpt,
    top: int = typer.Option(10, "--top", help="Results per query."),
    descriptor: Optional[str] = typer.Option(None, "--descriptor", "-d", help="Descriptor to rank by (any of the "
                                             "index's but owks-paper, which needs the query's class). Default: "
                                             "owks-fused, or owks where the collection has no fusion."),
    fmt: str = typer.Option("table", "--format", help="table (for people), tsv (a row per result) or json (one "
                            "object a line per query: {query, descriptor, results: [{rank, id, class, distance}]})."),
    picture: Optional[bool] = typer.Option(None, "--picture/--no-picture", help="Also draw W/queries/<key>.png, "
                                           "the query and its top results (about a second). Default: with --format "
                                           "table, not with tsv or json (scripts)."),
    jobs: Optional[int] = JobsOpt,
) -> None:
    """Rank a collection's shapes by their likeness to new shapes: which of my shapes are like this scan?

    Each query is read and validated, then described with the parameters the collection's index froze
    (laplacian, eigenpairs, signatures, histograms over the collection's bins) and ranked. A query is known by
    its content (sha256), never by its file name. Only W/queries/ is written: the query's cached artefacts,
    W/queries/<key>.json (its ranked list) and the picture; the collection is untouched.
    """
    import json

    from owks_cli import pipeline
    from owks_cli.batch import Summary
    from owks_cli.errors import ConfigError
    from owks_cli.io.mesh_io import discover
    from owks_cli.stages.query import (
        check_descriptor,
        default_descriptor,
        query_picture,
        ranked,
        result_object,
        save_result,
    )

    if fmt not in FORMATS:
        raise ConfigError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    picture = fmt == "table" if picture is None else picture
    if top < 1:
        raise ConfigError(f"--top: expected an integer >= 1, got {top}")
    summary = Summary()
    index = pipeline.open_index(str(workdir))
    if descriptor is None:
        descriptor = default_descriptor(index)
        if descriptor != "owks-fused":
            typer.echo(f"  note: the collection has no owks-fused (its fusion was not tuned): ranking by {descriptor}",
                       err=True)
    check_descriptor(index, descriptor)
    paths = [p for arg in meshes for _, p in discover([arg])]  # in the order given; a folder's meshes sorted
    workers = {"jobs": jobs or 1, "backend": "loky", "scheduler": None}
    index, placed = pipeline.query(paths, workdir, summary, workers, [descriptor])
    if fmt == "tsv":
        typer.echo("query\tdescriptor\trank\tid\tclass\tdistance")
    for one in placed:
        results, predicted, warnings = ranked(index, one.distances[descriptor], top)
        for w in warnings:
            typer.echo(f"  warning {one.source}: {w}", err=True)
        save_result(workdir, one, descriptor, results)
        if fmt == "json":
            typer.echo(json.dumps(result_object(one.source, descriptor, results)))
        elif fmt == "tsv":
            typer.echo("\n".join(f"{one.source}\t{descriptor}\t{r['rank']}\t{r['id']}\t{r['class']}\t"
                                  f"{r['distance']:.9g}" for r in results))
        else:
            width = max([len(r["id"]) for r in results] + [2])
            cw = max([len(r["class"]) for r in results] + [5])
            typer.echo(f"query {one.source}: predicted class {predicted or '-'} (nearest neighbour by {descriptor})")
            typer.echo(f"  rank  {'id':<{width}}  {'class':<{cw}}  distance")
            typer.echo("\n".join(f"  {r['rank']:>4}  {r['id']:<{width}}  {r['class']:<{cw}}  {r['distance']:.6g}"
                                  for r in results))
        if picture:
            drawn = query_picture(workdir, index, one, results, descriptor, predicted)
            if drawn is not None:
                typer.echo(f"  picture: {drawn}", err=True)
    _finish(summary)


@app.command()
def add(
    meshes: List[Path] = typer.Argument(..., metavar="MESH", help="Meshes to add (files, or folders searched "
                                        "recursively); each one's id is its file's stem."),
    workdir: Path = IndexedOpt,
    labels: Optional[Path] = typer.Option(None, "--labels", help="Their classes: a two-column FILE<TAB>CLASS TSV "
                                          "(file stem or name) or a PSB .cla file; unlabelled without it."),
) -> None:
    """Grow an indexed collection: describe new shapes with its frozen parameters and append them to W/index.h5.

    Nothing is re-tuned (alphas, bins, vocabularies, fusion weights and the collection's distances stay as they
    are); owks query finds the new shapes at once. A copy of each file is kept in W/queries/added/, so that a
    later owks run that re-tunes the collection places them again.
    """
    from owks_cli.batch import Summary
    from owks_cli.io.labels import read_labels_file
    from owks_cli.io.mesh_io import discover
    from owks_cli.io.store import Store
    from owks_cli.stages.query import add_shapes

    known = read_labels_file(labels) if labels is not None else {}
    summary = Summary()
    paths = [p for arg in meshes for _, p in discover([arg])]
    outcomes: list = []
    entries = add_shapes(workdir, paths, {Path(k).stem: v for k, v in known.items()}, outcomes)
    summary.add(outcomes)
    for e in entries:
        typer.echo(f"added {e['id']} ({e['label'] or 'unlabelled'}) from {e['source']}", err=True)
    typer.echo(f"{len(entries)} shapes added to {Store(workdir).index()}", err=True)
    _finish(summary)


@app.command()
def prune(
    workdir: Path = typer.Option(..., "--workdir", "-w", help="A work folder whose queries' artefacts to remove."),
    keep_mb: float = typer.Option(0.0, "--keep-mb", help="Megabytes of them to keep, the most recently used "
                                  "(default 0: none)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Say what would be removed; remove nothing."),
) -> None:
    """Free disk space: remove the cached artefacts of past queries, least recently used first.

    owks query keeps each query's laplacian, eigenpairs and signatures in W/queries/meshes/ (about 12 MB for a
    10k-vertex mesh), so that asking it again is instant. Their ranked lists, pictures and query evaluations stay,
    and so do the artefacts of shapes owks add appended; nothing of the collection is touched. A pruned query asked
    again is described again, with the same result. A query used in the last hour is kept: it may be running.
    """
    import math

    from owks_cli.errors import ConfigError
    from owks_cli.io.store import Store
    from owks_cli.stages.prune import prune_queries

    if not (math.isfinite(keep_mb) and keep_mb >= 0):
        raise ConfigError(f"--keep-mb: expected a number >= 0, got {keep_mb:g}")
    if not Store(workdir).marker().is_file():
        raise ConfigError(f"{workdir}: not an owks work folder (no {Store(workdir).marker().name} in it)")
    done = prune_queries(workdir, int(keep_mb * 1e6), dry_run=dry_run)
    verb = "would remove" if dry_run else "removed"
    for q in done.removed:
        typer.echo(f"{verb} {q.path} ({q.size / 1e6:.1f} MB)")
    left = done.kept + done.in_use
    typer.echo(f"{verb} the artefacts of {len(done.removed)} queries ({done.freed / 1e6:.1f} MB); kept "
               f"{len(left)} ({sum(q.size for q in left) / 1e6:.1f} MB"
               f"{f', {len(done.in_use)} of them in use' if done.in_use else ''})", err=True)


@app.command("demo-data")
def demo_data(
    out: Path = typer.Argument(..., metavar="OUT", help="Folder to write the meshes and demo.cla into."),
    poses: int = typer.Option(4, help="Poses per class."),
    resolution: int = typer.Option(64, help="Marching-cubes grid size (vertex count grows as its square)."),
    seed: int = typer.Option(0, help="Seed of the poses."),
) -> None:
    """Generate the demo dataset: articulated watertight shapes of several classes in several poses."""
    from owks_cli.demo.generator import generate_dataset
    from owks_cli.errors import ConfigError

    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder; give a folder to write the demo dataset into")
    files = generate_dataset(out, poses=poses, resolution=resolution, seed=seed)
    typer.echo(f"{len(files)} meshes in {out}", err=True)


config_app = typer.Typer(rich_markup_mode=None, pretty_exceptions_enable=False, no_args_is_help=True,
                         help="The effective config and where each value comes from (owks config show).")
app.add_typer(config_app, name="config")


@config_app.command("show")
def config_show(
    config: Optional[str] = typer.Argument(None, metavar="[CONFIG]", help="YAML config file, or the name of a "
                                           "config shipped with owks (e.g. shrec11; an unknown name lists them). "
                                           "Without it: the defaults."),
    sets: List[str] = SetOpt,
) -> None:
    """Print the effective config, every key, each value with where it came from: default, the config file or --set.

    The output is YAML (the sources are comments), so it can be saved as a config and edited.
    """
    from owks_cli.config import effective_config

    cfg, sources = effective_config(config, list(sets))
    lines = _sourced_lines(cfg, sources)
    # the comments in one column, but a long value (a path, a list) not pushing every other line's far right
    width = min(max(len(text) for text, _ in lines), 40)
    typer.echo("\n".join(f"{text:<{width}}  # {source}" if source else text for text, source in lines))


def _sourced_lines(cfg: dict, sources: dict, indent: str = "") -> list[tuple[str, str | None]]:
    """``cfg`` as YAML lines, each with its value's source (None on a section's line)."""
    import yaml

    lines = []
    for key, value in cfg.items():
        if isinstance(value, dict):
            lines += [(f"{indent}{key}:", None), *_sourced_lines(value, sources[key], indent + "  ")]
        else:
            # flow style keeps a value on its line; a lone scalar's dump ends with the document end marker
            text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).removesuffix("...\n").strip()
            lines.append((f"{indent}{key}: {text}", sources[key]))
    return lines


def _freeze_at_exit() -> None:
    """Every object left at exit is freed with the process: frozen, the interpreter's last collections skip them
    (collecting the modules of numpy, scipy and h5py is most of a process's teardown; docs/results.md)."""
    import gc

    gc.freeze()


def main() -> None:
    """Console entry point.

    Usage errors are the framework's (usage line, one error line, exit 2); expected errors (OwksError)
    become one line and exit 2; an unexpected error is a bug: one line and exit 1, its traceback with
    ``--debug``.
    """
    import atexit
    import signal

    # Once however often a test calls main(), and before the commands' imports, so that their exit handlers run first
    atexit.unregister(_freeze_at_exit)
    atexit.register(_freeze_at_exit)
    # SIGTERM as an exit (status 143) rather than death: the workers' pool is then shut down on the way out, and no
    # loky process is left running for the minutes of its idle timeout
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        app()  # standalone: the framework prints usage errors and exits itself
    except OwksError as exc:
        typer.secho(f"owks: error: {exc}", err=True, fg="red")
        sys.exit(2)
    except Exception as exc:
        if _state["debug"]:
            raise
        typer.secho(f"owks: internal error {type(exc).__name__}: {exc} (rerun with --debug for the traceback)",
                    err=True, fg="red")
        sys.exit(1)
