"""The ``owks`` command line: thin Typer commands over the stages."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from .batch import Summary
from .config import load_config
from .errors import OwksError
from .mesh_io import discover
from .parallel import run_tasks
from .stages.spectral import spectral_task

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Optimized wave kernel signature (OWKS) pipeline for deformable 3D shape retrieval.\n\n"
    "Stages read and write HDF5 artefacts under WORKDIR/meshes/<id>/; each stage computes its missing "
    "or stale parents, so any stage can be run directly on a dataset folder.",
)

_state = {"debug": False}

ConfigOpt = typer.Option(None, "--config", "-c", help="YAML config (defaults: configs/default.yaml values).")
SetOpt = typer.Option([], "--set", help="Override a config value, e.g. --set eigen.k=200 (repeatable).")
WorkdirOpt = typer.Option(None, "--workdir", "-w", help="Artefact folder (default: the config's workdir).")
JobsOpt = typer.Option(None, "--jobs", "-j", help="Parallel workers (joblib loky); one BLAS thread each.")
PathsArg = typer.Argument(..., help="Mesh files (OFF/OBJ/PLY/STL) or folders searched recursively.")


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show tracebacks of failures.")) -> None:
    _state["debug"] = debug


def _config(config: Optional[Path], sets: List[str], **options) -> dict:
    """Load the config and apply explicit command-line options on top of ``--set`` overrides."""
    extra = [f"{k}={v}" for k, v in options.items() if v is not None]
    return load_config(config, list(sets) + extra)


def _spectral(paths: List[Path], cfg: dict, upto: str) -> None:
    meshes = discover(paths)
    workdir = Path(cfg["workdir"])
    summary = Summary()
    args = [(mid, str(p), str(workdir), cfg, upto) for mid, p in meshes]
    for outcomes in run_tasks(spectral_task, args, jobs=cfg["jobs"], backend=cfg["backend"],
                              scheduler=cfg["scheduler"], desc=upto):
        summary.add(outcomes)
    summary.print(_state["debug"])
    if summary.failed_ids():
        raise typer.Exit(1)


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
    solver: Optional[str] = typer.Option(None, help="Eigensolver: reference (scipy eigsh shift-invert)."),
    config: Optional[Path] = ConfigOpt,
    sets: List[str] = SetOpt,
) -> None:
    """Compute the k smallest generalized eigenpairs L phi = lambda M phi (M-orthonormal, ascending)."""
    cfg = _config(config, sets, workdir=workdir, jobs=jobs, **{"eigen.k": k, "eigen.solver": solver})
    _spectral(paths, cfg, "eigen")


def main() -> None:
    """Console entry point: expected errors become one line on stderr and exit status 2."""
    try:
        status = app(standalone_mode=False)
    except OwksError as exc:
        typer.secho(f"owks: error: {exc}", err=True, fg="red")
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("owks: aborted", err=True)
        sys.exit(130)
    except Exception as exc:  # click usage errors arrive as ClickException subclasses
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise
    sys.exit(status if isinstance(status, int) else 0)
