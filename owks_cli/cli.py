"""The ``owks`` command line: thin Typer commands over the stages."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from owks_cli import pipeline
from owks_cli.batch import Summary
from owks_cli.config import Config, load_config
from owks_cli.errors import OwksError
from owks_cli.io.exports import query_lists
from owks_cli.io.store import Store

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

ConfigOpt = typer.Option(None, "--config", "-c", help="YAML config (defaults: configs/default.yaml values).")
SetOpt = typer.Option([], "--set", help="Override a config value, e.g. --set eigen.k=200 (repeatable).")
WorkdirOpt = typer.Option(None, "--workdir", "-w", help="Artefact folder (default: the config's workdir).")
JobsOpt = typer.Option(None, "--jobs", "-j", help="Parallel workers (joblib loky); one BLAS thread each.")
PathsArg = typer.Argument(..., metavar="PATH", help="Mesh files (OFF/OBJ/PLY/STL) or folders searched recursively.")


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
    """Load the config and apply explicit command-line options (already typed) on top of ``--set``."""
    return load_config(config, list(sets), {k: v for k, v in options.items() if v is not None})


def _legacy_note(cfg: Config) -> None:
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


def _spectral(paths: List[Path], cfg: Config, upto: str) -> None:
    summary = Summary()
    pipeline.spectral(pipeline.unlabelled(paths), cfg, summary, upto)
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
    return pipeline.dataset_from(cfg, [str(p) for p in paths] if paths else None)


@app.command()
def describe(
    paths: List[Path] = PathsArg,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    alpha: Optional[float] = typer.Option(None, help="WKS variance factor for OWKS (sigma = alpha * delta)."),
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

    from owks_cli.errors import ConfigError
    from owks_cli.io.artefacts import read_optimize_result

    cfg = _config(config, sets, workdir=workdir, jobs=jobs)
    if alpha is not None and alpha_from is not None:
        raise ConfigError("--alpha and --alpha-from: give one of them")
    if alpha_from is not None:
        alpha = float(read_optimize_result(alpha_from)["alpha_opt"])
    alpha = cfg.wks.alpha if alpha is None else alpha
    if not (math.isfinite(alpha) and alpha > 0):
        raise ConfigError(f"--alpha: expected a finite number > 0, got {alpha}")
    summary = Summary()
    pipeline.describe(pipeline.unlabelled(paths), cfg, summary, alpha)
    typer.echo(f"alpha = {alpha:g}; keypoints in {Path(cfg.workdir) / 'keypoints'}", err=True)
    _finish(summary)


@app.command()
def optimize(
    dataset: Optional[List[Path]] = typer.Argument(None, metavar="DATASET", help="Dataset folder (default: the config's dataset)."),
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
) -> None:
    """Tune the WKS variance alpha with the modified particle swarm (paper section 3, docs/method.md §8)."""
    from owks_cli.io.atomic import write_text
    from owks_cli.errors import ConfigError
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
    needed = pipeline.spectral(needed, cfg, summary)
    results = pipeline.optimize(needed, cfg, summary, targets, subset)
    folder = Store(cfg.workdir).optimize_folder(subset)
    if results:
        write_text(folder / "summary.md", optimize_summary(Path(cfg.workdir), folder, sorted(results), **cfg.workers))
    typer.echo(f"results in {folder} (summary.md, <target>.json, traces mpso_<target>.png)", err=True)
    _finish(summary)


@app.command()
def retrieve(
    dataset: Optional[List[Path]] = typer.Argument(None, metavar="DATASET", help="Dataset folder (default: the config's dataset)."),
    query: Optional[str] = typer.Option(None, help="Mesh id (or file) whose ranked list to print."),
    top: Optional[int] = typer.Option(None, help="Length of the printed ranked list (default 6)."),
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """Histogram every descriptor over shared bins and write the l1 dissimilarity matrices.

    Uses the verified optimize results in WORKDIR/optimize/train (else optimize/all) for the OWKS protocols
    (paper, global, multi-alpha); the global alpha, which owks is described at, is tuned on the training
    split first when there is none.
    """
    from owks_cli.stages.optimize import load_alphas
    from owks_cli.stages.retrieve import build_retrieval

    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"retrieval.top": top})
    ds = _dataset(dataset, cfg)
    summary = Summary()
    ds = pipeline.spectral(ds, cfg, summary)
    _legacy_note(cfg)
    alphas, tuned_on, notes = load_alphas(ds, Path(cfg.workdir), cfg)
    for note in notes:
        typer.echo(f"  note: {note}", err=True)
    if "global" not in alphas:
        # owks is described at the global alpha: a missing parent, computed like the others (training split)
        typer.echo("  no global alpha for these shapes yet: tuning it on the training split", err=True)
        found = pipeline.optimize(ds, cfg, summary, ["global"], "train")
        alphas.update({t: r["alpha_opt"] for t, r in found.items()})
        tuned_on.update({t: "train" for t in found})
    alpha = alphas.get("global", cfg.wks.alpha)
    ds = pipeline.describe(ds, cfg, summary, alpha)
    path = build_retrieval(ds, Path(cfg.workdir), cfg, alphas, alpha, tuned_on=tuned_on)
    typer.echo(f"distances: {path}", err=True)
    if query:
        lines, tsv = query_lists(Path(cfg.workdir), query, cfg.retrieval.top)
        typer.echo("\n".join(lines))
        typer.echo(f"ranked lists: {tsv}", err=True)
    _finish(summary)


@app.command()
def evaluate(
    workdir: Optional[Path] = WorkdirOpt,
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """SHREC metrics (NN, FT, ST, E, DCG), PR curves, embeddings and the report, from cached artefacts."""
    from owks_cli.stages.evaluate import evaluate as run_evaluate

    cfg = _config(config, sets, workdir=workdir)
    evaluation = run_evaluate(Path(cfg.workdir), cfg.published, **cfg.workers)
    typer.echo(evaluation.summary)
    typer.echo(f"report: {evaluation.report}", err=True)


@app.command()
def run(
    config: Path = typer.Argument(..., metavar="CONFIG", help="YAML config, e.g. configs/demo.yaml."),
    sets: List[str] = SetOpt,
    workdir: Optional[Path] = WorkdirOpt,
    jobs: Optional[int] = JobsOpt,
) -> None:
    """The whole SHREC-style run: laplacian, eigen, optimize, describe, retrieve, evaluate.

    Every fresh artefact is reused; only what a changed parameter or input makes stale is rebuilt.
    """
    cfg = _config(config, sets, workdir=workdir, jobs=jobs)
    ds = pipeline.dataset_from(cfg)
    typer.echo(f"{len(ds.ids)} meshes, {len(ds.classes)} classes (labels from {ds.rule}); "
               f"train {len(ds.train)} / test {len(ds.test)}", err=True)
    _legacy_note(cfg)
    result = pipeline.run(ds, cfg)
    for c in result.untuned:
        typer.echo(f"  {c}: fewer than 2 training shapes, not tuned (described with the global alpha)", err=True)
    typer.echo(result.evaluation.summary)
    typer.echo("time per stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.times.items()), err=True)
    typer.echo(f"report: {result.evaluation.report}", err=True)
    _finish(result.summary)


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


def main() -> None:
    """Console entry point.

    Usage errors are the framework's (usage line, one error line, exit 2); expected errors (OwksError)
    become one line and exit 2; an unexpected error is a bug: one line and exit 1, its traceback with
    ``--debug``.
    """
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
