"""Retrieval of perturbed shapes (make bench-robust), in the manner of the SHREC'11 robustness track: the shapes of a
collection, perturbed by each family at strengths 1 to 3 (seeded, owks_cli/core/mesh/perturb.py),

(a) are queries of `owks evaluate --queries` against the clean collection (C = the query's whole class in it): the
    test split's shapes (``--sources all``: every shape; the fitted entries, lda and owks-fused, and the copies of
    ``robustness.augment`` have seen the training shapes), and
(b) with ``--collections``, every shape perturbed is a collection of its own, run with the clean one's parameters
    and split and any ``--set`` (`owks run`, scored on its test split; a whole run per family and strength);

the tables give each descriptor's FT per family and strength, the plots FT against strength per family.

The collection: ``--workdir W`` (a work folder `owks run` made, e.g. runs/shrec11), else the demo collection, made in
the output folder. Writes ``OUT/queries/<family>-<strength>/`` (the perturbed meshes, PLY, and classes.tsv; those of
(b), where they are other shapes, under ``OUT/every-shape/``),
``OUT/collections/<family>-<strength>/`` (the work folders of (b)), ``OUT/robustness.md`` and ``OUT/robustness*.png``;
the queries' own artefacts go to W/queries/ as for any query.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from owks_cli.core.mesh.perturb import FAMILIES, perturb
from owks_cli.core.mesh.validate import clean_mesh
from owks_cli.io.mesh_io import read_mesh, write_ply

OWKS = Path(sys.executable).parent / "owks"
SHOWN = ("owks-fused", "lda", "shapedna", "wks-multiscale", "sihks", "gps", "owks")


def owks(*args: str) -> subprocess.CompletedProcess:
    out = subprocess.run([str(OWKS), *map(str, args)], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench-robust: owks {' '.join(map(str, args))} failed:\n{out.stderr[-2000:]}")
    return out


def demo_collection(out: Path, quick: bool, settings: list[str]) -> Path:
    """The demo collection, run with the demo config (smaller for --quick) and ``settings`` (``KEY=VALUE``), in
    ``out``."""
    data, work = out / "demo-data", out / "demo-work"
    if not (work / "index.h5").exists():
        owks("demo-data", data, "--poses", 3 if quick else 6, "--resolution", 24 if quick else 48)
        owks("run", "demo", "--set", f"dataset={data}", "--set", f"workdir={work}",
             *(["--set", "mpso.runs=1", "--set", "mpso.iterations=5"] if quick else []),
             *(arg for item in settings for arg in ("--set", item)))
    return work


def perturbed_queries(work: Path, out: Path, family: str, strength: int, seed: int, limit: int | None,
                      per_class: int | None = None, sources: str = "test") -> Path:
    """The collection's shapes (``sources``: of its test split, where it has one, or all; the first ``limit``, or
    the first ``per_class`` of each class, in id order) perturbed by ``family`` at ``strength`` in
    ``out/queries/<family>-<strength>/``."""
    record = json.loads((work / "collection.json").read_text(encoding="utf-8"))
    folder = out / "queries" / f"{family}-{strength}"
    folder.mkdir(parents=True, exist_ok=True)
    lines = []
    test = set(record.get("test") or [])
    shapes = [(mesh_id, entry) for mesh_id, entry in sorted(record["meshes"].items())
              if sources == "all" or not test or mesh_id in test][:limit]
    if per_class:
        chosen, taken = [], {}
        for mesh_id, entry in shapes:
            if taken.get(entry["label"], 0) < per_class:
                chosen.append((mesh_id, entry))
                taken[entry["label"]] = taken.get(entry["label"], 0) + 1
        shapes = chosen
    for i, (mesh_id, entry) in enumerate(shapes):
        path = Path(entry["path"])
        V, polygons = read_mesh(path)
        mesh = clean_mesh(path, V, polygons)
        # One seed per shape, family and strength: a family's strengths differ by their size, not their draw.
        V2, F2 = perturb(mesh.V, mesh.F, family, strength, seed=seed * 1_000_003 + i)
        name = f"{mesh_id.replace('/', '_')}.ply"
        write_ply(folder / name, V2, F2)
        lines.append(f"{name}\t{entry['label']}")
    (folder / "classes.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


def scored(work: Path, folder: Path) -> dict[str, dict[str, float]]:
    """Each descriptor's metrics of the queries in ``folder`` (`owks evaluate --queries`)."""
    out = owks("evaluate", "-w", work, "--queries", folder, "--labels", folder / "classes.tsv")
    report = Path(re.search(r"report: (\S+report\.md)", out.stderr).group(1))
    return json.loads((report.parent / "metrics.json").read_text(encoding="utf-8"))["metrics"]


def as_collection(work: Path, folder: Path, out: Path, settings: list[str] = ()) -> dict[str, dict[str, float]]:
    """Test-split metrics of the perturbed shapes in ``folder`` run as a collection with the clean one's
    parameters and ``settings`` (``KEY=VALUE``, `owks run --set`)."""
    nested: dict[str, dict] = {}
    for name, value in json.loads((work / "collection.json").read_text(encoding="utf-8"))["parameters"].items():
        section, key = name.split(".", 1)
        nested.setdefault(section, {})[key] = value
    target = out / "collections" / folder.name
    cfg = out / "collections" / f"{folder.name}.yaml"
    cfg.parent.mkdir(parents=True, exist_ok=True)
    cfg.write_text(json.dumps({**nested, "dataset": str(folder), "workdir": str(target),
                               "labels": {"cla": str(folder / "classes.tsv")}}), encoding="utf-8")  # JSON is YAML
    owks("run", cfg, *(arg for item in settings for arg in ("--set", item)))
    return json.loads((target / "evaluation" / "metrics.json").read_text(encoding="utf-8"))


def _table(title: str, note: str, clean: dict, results: dict, names: list[str]) -> list[str]:
    return [f"## {title}", "", note, "", "| family | strength | " + " | ".join(names) + " |",
            "|---|---|" + "---|" * len(names),
            "| clean | 0 | " + " | ".join(f"{clean[n]['FT']:.3f}" for n in names) + " |",
            *(f"| {f} | {s} | " + " | ".join(f"{r[n]['FT']:.3f}" if n in r else "-" for n in names) + " |"
              for (f, s), r in results.items()), ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, help="a clean collection's work folder (default: the demo's)")
    ap.add_argument("--out", type=Path, default=Path("runs/robust"), help="output folder (default runs/robust)")
    ap.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    ap.add_argument("--strengths", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--collections", action="store_true",
                    help="also (b): each perturbed set run as a collection of its own (a whole run each)")
    ap.add_argument("--quick", action="store_true", help="a small demo, two families, strength 1, 8 shapes (a test)")
    ap.add_argument("--per-class", type=int, metavar="K",
                    help="perturb only the first K shapes of each class (a large collection's queries in less time)")
    ap.add_argument("--sources", choices=("test", "all"), default="test",
                    help="perturb the test split's shapes (default; all shapes where there is no split: the fitted "
                         "entries, lda and owks-fused, and the augmentation's copies have seen the training shapes) "
                         "or every shape")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                    help="a config value for the demo collection, e.g. laplacian.operator=robust, or with --workdir "
                         "and --collections for the perturbed collections of (b), on top of the clean one's "
                         "parameters, e.g. mesh.split_pinches=true (repeatable)")
    a = ap.parse_args()
    out = a.out.resolve()
    families, strengths, limit = (["noise", "holes"], [1], 8) if a.quick else (a.families, a.strengths, None)
    if a.workdir and a.settings and not a.collections:
        ap.error("--set with --workdir applies to the perturbed collections of --collections; the queries of (a) are "
                 "described with the parameters the work folder was run with")
    work = a.workdir.resolve() if a.workdir else demo_collection(out, a.quick, a.settings)
    results: dict[tuple[str, int], dict] = {}
    collections: dict[tuple[str, int], dict] = {}
    for family in families:
        for s in strengths:
            folder = perturbed_queries(work, out, family, s, a.seed, limit, a.per_class, a.sources)
            results[family, s] = scored(work, folder)
            if a.collections or a.quick:
                every = folder if a.sources == "all" else perturbed_queries(work, out / "every-shape", family, s,
                                                                            a.seed, limit, a.per_class, "all")
                collections[family, s] = as_collection(work, every, out, a.settings if a.workdir else [])
            print(f"{family} {s}: " + ", ".join(f"{n} FT {results[family, s][n]['FT']:.3f}" for n in SHOWN
                                                if n in results[family, s]), flush=True)
    clean_all = json.loads((work / "evaluation" / "metrics_all.json").read_text(encoding="utf-8"))
    names = [n for n in SHOWN if n in clean_all]
    lines = [f"# Perturbed shapes of {work}", ""]
    lines += _table("(a) Perturbed queries against the clean collection", "FT of each descriptor; C is the query's "
                    f"whole class; the perturbed shapes: {'every shape' if a.sources == 'all' else 'the test split'}"
                    f"{f', the first {a.per_class} of each class' if a.per_class else ''} (the clean row: the "
                    "collection's own queries, all shapes).", clean_all, results, names)
    _plot(results, clean_all, names, families, out / "robustness.png")
    if collections:
        clean_test = json.loads((work / "evaluation" / "metrics.json").read_text(encoding="utf-8"))
        lines += _table("(b) Perturbed collections", "Test-split FT of each perturbed set run as a collection of its "
                        "own with the clean one's parameters and split (the clean row: the clean collection's).",
                        clean_test, collections, names)
        _plot(collections, clean_test, names, families, out / "robustness_collections.png")
    (out / "robustness.md").write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    print(f"written: {out / 'robustness.md'} and its plots")

def _plot(results, clean, names, families, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(families), figsize=(3.2 * len(families), 3.0), sharey=True, squeeze=False)
    for ax, family in zip(axes[0], families):
        levels = sorted(s for f, s in results if f == family)
        for n in names:
            ax.plot([0, *levels], [clean[n]["FT"], *(results[family, s][n]["FT"] for s in levels)], marker="o",
                    label=n, lw=2.2 if n == "owks-fused" else 1.2)
        ax.set_title(family)
        ax.set_xlabel("strength")
        ax.set_xticks([0, *levels])
    axes[0][0].set_ylabel("FT")
    axes[0][-1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
