"""Perturbed copies of the training shapes (``robustness.augment``, docs/method.md §16): more examples of each training
class for the learnt metric and extra queries of the fusion, so that both learn what a scanner's noise, holes or
missing parts leave unchanged.

Each copy is one training mesh perturbed by one ``FAMILY:STRENGTH`` of :mod:`owks_cli.core.mesh.perturb`, seeded by
the mesh's place in the collection and the entry, written as ``W/augment/shapes/<family>-<strength>-<i>.ply`` and
described like a query: its per-mesh artefacts under ``W/augment/meshes/<key>/`` (``<key>`` from its bytes), its
rows by the collection's ranges and vocabularies. No test shape is ever copied.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from owks_cli.config import Config
from owks_cli.core.mesh.perturb import perturb
from owks_cli.core.mesh.validate import clean_mesh
from owks_cli.core.signatures.shapedna import shape_dna
from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import OwksError
from owks_cli.io.atomic import replacing
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import content_key
from owks_cli.io.mesh_io import read_mesh, read_regular, write_ply
from owks_cli.io.readers import described
from owks_cli.io.store import Store
from owks_cli.parallel import run_tasks
from owks_cli.stages.describe import ensure_describe
from owks_cli.stages.rows import descriptor_rows, shape_inputs
from owks_cli.stages.selection import TrainingFolds
from owks_cli.stages.spectral import ensure_spectral


@dataclasses.dataclass
class Augmented:
    """The copies' rows of the descriptors asked (name -> (a, length)), the position in the training split of each
    copy's source (a,), what was made (``copies``, ``failed`` with why, ``seconds``) and each copy's eigenvalues
    (a arrays, as :func:`~owks_cli.core.signatures.shapedna.shape_dna` takes them). ShapeDNA's row is missing from
    ``rows`` until :func:`with_shapedna` gives it the length the folds chose, with the copies' spectra among their
    queries."""

    rows: dict[str, np.ndarray]
    source: np.ndarray
    record: dict
    spectra: list[np.ndarray]


def with_shapedna(augmented: Augmented, n_dna: int, form: str) -> Augmented:
    """``augmented`` with ShapeDNA's rows of length ``n_dna`` in ``form``; a copy with fewer nonzero eigenvalues is
    left out, and named in the record."""
    keep = [int(nonzero_spectrum(e).sum()) >= n_dna for e in augmented.spectra]
    failed = [f"copy {k} of training shape {int(augmented.source[k])}: fewer than {n_dna} nonzero eigenvalues"
              for k, ok in enumerate(keep) if not ok]
    keep = np.array(keep, dtype=bool)
    rows = {n: r[keep] for n, r in augmented.rows.items()}
    spectra = [e for e, ok in zip(augmented.spectra, keep) if ok]
    rows["shapedna"] = np.array([shape_dna(e, n_dna, form) for e in spectra]).reshape(len(spectra), n_dna)
    record = dict(augmented.record, copies=len(spectra), failed=augmented.record["failed"] + failed)
    return Augmented(rows, augmented.source[keep], record, spectra)


def _copy_seed(i: int, entry: int, seed: int) -> int:
    return (seed * 1_000_003 + i) * 64 + entry


def _copy_task(path: str, i: int, entry: int, item: str, folder: Path, cfg: Config, shape_args: tuple,
               ranges: dict, names: list[str]) -> tuple[int, dict | None, str]:
    """One copy's rows of ``names``, ShapeDNA's its whole spectrum (None and why when its mesh or spectrum cannot be
    used)."""
    family, _, strength = item.partition(":")
    protocols, aliases, describe_alpha, vocabularies = shape_args
    try:
        V, polygons = read_mesh(Path(path), max_vertices=cfg.mesh.max_vertices)
        mesh = clean_mesh(path, V, polygons, min_component_area=cfg.mesh.min_component_area,
                          split_pinches=cfg.mesh.split_pinches)
        V2, F2 = perturb(mesh.V, mesh.F, family, int(strength), seed=_copy_seed(i, entry, cfg.split.seed))
        ply = Store(folder).root / "shapes" / f"{family}-{strength}-{i}.ply"
        with replacing(ply) as tmp:
            write_ply(tmp, V2, F2)
        _, key = content_key(read_regular(ply))
        local = dataclasses.replace(cfg, workdir=str(folder), jobs=1)
        eig = ensure_spectral(key, ply, folder, local, [])
        art = ensure_describe(key, eig, folder, local, describe_alpha, [])
        shape = shape_inputs(described(art, eig), str(ply), protocols, aliases, describe_alpha, vocabularies, local)
        rows, _ = descriptor_rows(shape, ranges, local)
    except OwksError as exc:
        return i, None, f"{item} of {path}: {exc}"
    return i, {n: np.asarray(rows[n], float).ravel() for n in {*names, "shapedna"}}, ""


def augmented_rows(ds: Dataset, workdir: Path, cfg: Config, cv: TrainingFolds, protocols: dict, aliases: dict,
                   describe_alpha: float, vocabularies: dict, ranges: dict, names: list[str],
                   progress: bool = True) -> Augmented:
    """Every ``robustness.augment`` copy of every training shape, described on the workers, with the rows of
    ``names`` but ShapeDNA's (:func:`with_shapedna`); a copy that cannot be described is left out and named in the
    record."""
    t0 = time.perf_counter()
    folder = Store(workdir).augment()
    # owks-paper's alpha is its class's: a copy is never asked for it (it is no input of the learnt metric)
    shape_args = ({p: a for p, a in protocols.items() if p != "owks-paper"}, aliases, describe_alpha, vocabularies)
    tasks = [(str(ds.paths[i]), int(i), entry, item, folder, cfg, shape_args, ranges, names)
             for i in cv.train for entry, item in enumerate(cfg.robustness.augment)]
    position = {int(i): k for k, i in enumerate(cv.train)}
    rows: dict[str, list] = {n: [] for n in names if n != "shapedna"}
    source, failed, spectra = [], [], []
    for i, found, why in run_tasks(_copy_task, tasks, desc="augment", **cfg.workers, progress=progress):
        if found is None:
            failed.append(why)
            continue
        for n in rows:
            rows[n].append(found[n])
        spectra.append(found["shapedna"])
        source.append(position[i])
    return Augmented({n: np.array(r, float).reshape(len(source), -1) if source else np.zeros((0, 0))
                      for n, r in rows.items()}, np.array(source, int),
                     {"entries": list(cfg.robustness.augment), "copies": len(source), "failed": failed,
                      "seconds": round(time.perf_counter() - t0, 3)}, spectra)
