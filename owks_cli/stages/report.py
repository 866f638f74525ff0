"""The parts of the report that several stages' results feed: the MPSO table (the paper's Table 3) and traces."""

from __future__ import annotations

from pathlib import Path

from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact
from owks_cli.io.optimize_result import read_optimize_result
from owks_cli.io.report import Block, Bullets, Gallery, Heading, Image, Link, Name, Table, render_md
from owks_cli.io.safe_names import inside
from owks_cli.io.store import SUBSETS, Store
from owks_cli.parallel import run_tasks


def _verified(workdir: Path, target: str) -> tuple[dict, dict]:
    """The summary and traces of ``target``: of the training split when verified, else of all shapes."""
    problem = None
    for subset in SUBSETS:
        h5, json_path = Store(workdir).optimize(target, subset)
        try:
            summary = read_optimize_result(json_path)
            return summary, read_artefact(h5, "optimize", require=("gbest", "best_fitness"))
        except ArtefactError as exc:
            problem = problem or exc
    raise problem


#: The paper's Table 3 (mean alpha_opt) of SHREC'15 classes, shown beside ours only on that benchmark.
PAPER_ALPHA = {"armadillo": 14.03, "elephant": 3.43, "centaur": 12.29, "cat": 15.93}
#: The ``published`` value (the config's) that names the paper's benchmark.
PAPER_BENCHMARK = "shrec15"


def optimize_section(workdir: Path, out: Path, targets: list[str], published: str | None = None,
                     **run) -> list[Block]:
    """Table 3 (fitness at alpha = 7, mean fitness, mean alpha) as report blocks, and Fig. 7a/b per target in ``out``.

    Only verified results of ``targets`` are shown, of the training split where there is one (a missing or
    inconsistent one is named below the table); [] when no target is given. The paper's alphas are a column only
    where ``published`` names the paper's benchmark (:data:`PAPER_BENCHMARK`): a class of another collection that
    shares a name with one of its classes is another shape. ``run``: :func:`run_tasks`' ``jobs``, ``backend``,
    ``scheduler``, for the figures (SHREC'11's 32 take ~0.3 s each).
    """
    from owks_cli.io import figures

    if not targets:
        return []
    paper_col = published == PAPER_BENCHMARK
    head = ("target", "objective", "fitness at alpha = 7", "mean fitness", "mean alpha_opt (std)",
            "best run: alpha, fitness", "runs on a bound") + (("paper alpha",) if paper_col else ())
    rows, skipped, drawn, images = [], [], [], []
    for target in sorted(targets):
        try:
            s, trace = _verified(workdir, target)
        except ArtefactError as exc:
            skipped.append((Name(target), ": ", Name(str(exc))))
            continue
        png = inside(out, f"mpso_{target}.png")
        drawn.append((trace["gbest"], trace["best_fitness"], target, png, tuple(s["bounds"]), s["alpha_opt"]))
        images.append(Image(f"MPSO traces of {target}; the red line: the alpha kept", png.name))
        rows.append((Link(Name(target), png.name), s["objective"], f"{s['fitness_at_default_alpha']:.4g}",
                     f"{s['fitness']:.4g}", f"{s['alpha_opt']:.2f} ({s['alpha_std']:.2f})",
                     f"{s['alpha_best']:.2f}, {s['fitness_best']:.4g}", f"{sum(s['on_bound'])}/{len(s['on_bound'])}")
                    + ((str(PAPER_ALPHA.get(target.casefold(), "-")),) if paper_col else ()))
    for _ in run_tasks(figures.mpso_traces, drawn, desc="MPSO figures", unit="figure", **run):
        pass
    blocks: list[Block] = [Heading("MPSO (like the paper's Table 3)"), Table(head, tuple(rows), kind="mpso")]
    if skipped:
        blocks.append(Bullets("Results not shown (rerun `owks optimize`):", tuple(skipped)))
    return blocks + [Gallery(f"MPSO traces ({len(images)} figures)", tuple(images))]


def optimize_summary(workdir: Path, out: Path, targets: list[str], published: str | None = None, **run) -> str:
    """:func:`optimize_section` as Markdown (image links relative to ``out``; "" when no target is given)."""
    blocks = optimize_section(workdir, out, targets, published, **run)
    return render_md(blocks) if blocks else ""
