"""The parts of the report that several stages' results feed: the MPSO table (the paper's Table 3) and traces."""

from __future__ import annotations

from pathlib import Path

from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact, read_optimize_result
from owks_cli.io.markup import md, md_link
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


#: The paper's Table 3 (mean alpha_opt), beside ours where a class has the same name.
PAPER_ALPHA = {"armadillo": 14.03, "elephant": 3.43, "centaur": 12.29, "cat": 15.93}


def optimize_summary(workdir: Path, out: Path, targets: list[str], **run) -> str:
    """Table 3 (fitness at alpha = 7, mean fitness, mean alpha) as Markdown, and Fig. 7a/b per target in ``out``.

    Only verified results of ``targets`` are shown, of the training split where there is one (a missing or inconsistent one is named below the
    table). Returns the Markdown ("" when no target is given); image links are relative to ``out``.
    ``run``: :func:`run_tasks`' ``jobs``, ``backend``, ``scheduler``, for the figures (SHREC'11's 32 take ~0.3 s each).
    """
    from owks_cli.io import figures

    # The paper's column only where a target is one of the paper's classes (its TOSCA classes).
    paper_col = any(t in PAPER_ALPHA for t in targets)
    rows = ["## MPSO (like the paper's Table 3)", "",
            "| target | objective | fitness at alpha = 7 | mean fitness | mean alpha_opt (std) | best run: alpha, "
            "fitness | runs on a bound |" + (" paper alpha |" if paper_col else ""),
            "|---|---|---|---|---|---|---|" + ("---|" if paper_col else "")]
    skipped, drawn = [], []
    for target in sorted(targets):
        try:
            s, trace = _verified(workdir, target)
        except ArtefactError as exc:
            skipped.append(f"- {md(target)}: {md(exc)}")
            continue
        png = inside(out, f"mpso_{target}.png")
        drawn.append((trace["gbest"], trace["best_fitness"], target, png, tuple(s["bounds"])))
        rows.append(f"| {md_link(target, png.name)} | {s['objective']} | {s['fitness_at_default_alpha']:.4g} | "
                    f"{s['fitness']:.4g} | {s['alpha_opt']:.2f} ({s['alpha_std']:.2f}) | "
                    f"{s['alpha_best']:.2f}, {s['fitness_best']:.4g} | "
                    f"{sum(s['on_bound'])}/{len(s['on_bound'])} |"
                    + (f" {PAPER_ALPHA.get(target, '-')} |" if paper_col else ""))
    for _ in run_tasks(figures.mpso_traces, drawn, desc="MPSO figures", unit="figure", **run):
        pass
    if skipped:
        rows += ["", "Results not shown (rerun `owks optimize`):", *skipped]
    return "\n".join(rows) + "\n" if targets else ""
