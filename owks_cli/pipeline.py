"""The stage graph behind the commands and ``owks run``: dataset-level steps over per-mesh tasks.

Meshes that fail a stage are reported and left out of the later stages; the rest completes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.batch import Summary
from owks_cli.config import Config
from owks_cli.errors import ConfigError, OwksError
from owks_cli.io.collection import record_describe_alpha
from owks_cli.io.dataset import Dataset, load_dataset
from owks_cli.io.mesh_io import discover
from owks_cli.parallel import run_tasks
from owks_cli.stages.common import Outcome, guarded
from owks_cli.stages.spectral import ensure_spectral, spectral_task

if TYPE_CHECKING:
    from owks_cli.stages.evaluate import Evaluation

# The later stages are imported where they run, so that a per-mesh command (owks eigen) starts without them.


def dataset_from(cfg: Config, paths: list | None = None) -> Dataset:
    paths = paths or ([cfg.dataset] if cfg.dataset else None)
    if not paths:
        raise ConfigError("dataset: no dataset given (set dataset in the config or pass a folder)")
    missing = [p for p in paths if not Path(p).exists()]
    if missing:
        raise ConfigError(f"dataset {missing[0]} does not exist: set dataset in the config or --set dataset=PATH")
    return load_dataset(paths, cfg.labels.cla, cfg.split.train_fraction, cfg.split.seed, exclude=(cfg.workdir,))


def unlabelled(paths: list) -> Dataset:
    """The meshes under ``paths`` as a dataset without labels, for the per-mesh commands."""
    meshes = discover(paths)
    ids = [mid for mid, _ in meshes]
    return Dataset(ids, [p for _, p in meshes], ids, "none", np.arange(0), np.arange(0))


def without(ds: Dataset, failed: set[str]) -> Dataset:
    """The dataset less the shapes that failed, split indices remapped."""
    if not failed:
        return ds
    keep = [i for i, m in enumerate(ds.ids) if m not in failed]
    remap = {old: new for new, old in enumerate(keep)}
    return dataclasses.replace(
        ds, ids=[ds.ids[i] for i in keep], paths=[ds.paths[i] for i in keep], labels=[ds.labels[i] for i in keep],
        train=np.array([remap[i] for i in ds.train if i in remap], dtype=int),
        test=np.array([remap[i] for i in ds.test if i in remap], dtype=int))


def _per_mesh(ds: Dataset, cfg: Config, summary: Summary, func, extra: tuple, desc: str) -> Dataset:
    args = [(mid, str(p), cfg.workdir, cfg, *extra) for mid, p in zip(ds.ids, ds.paths)]
    before = summary.failed_ids()
    for outcomes in run_tasks(func, args, desc=desc, **cfg.workers):
        summary.add(outcomes)
    return without(ds, summary.failed_ids() - before)


def spectral(ds: Dataset, cfg: Config, summary: Summary, upto: str = "eigen", by_keys: bool = False) -> Dataset:
    """laplacian.h5 (and with ``upto="eigen"`` eigen.h5) of every mesh, on the configured workers; ``by_keys``:
    fresh ones recognised by their keys alone (:func:`~owks_cli.stages.spectral.fresh_by_keys`), not read."""
    return _per_mesh(ds, cfg, summary, spectral_task, (upto, by_keys), upto)


def _describe_task(mesh_id: str, mesh_path: str, workdir: str, cfg: Config, alpha: float) -> list[Outcome]:
    """One mesh's eigenpairs (built when missing or stale), describe.h5 and keypoint files (W/keypoints/<id>.ply,
    .png); picklable for the workers."""
    from owks_cli.io.exports import export_keypoints
    from owks_cli.stages.describe import ensure_describe

    def work(out: list[Outcome]) -> None:
        eig = ensure_spectral(mesh_id, Path(mesh_path), Path(workdir), cfg, out)
        art = ensure_describe(mesh_id, eig, Path(workdir), cfg, alpha, out)
        export_keypoints(Path(workdir), mesh_id, picture=cfg.keypoints.pictures, held=(eig["V"], eig["F"], art))

    return guarded("describe", mesh_id, mesh_path, work)


def describe(ds: Dataset, cfg: Config, summary: Summary, alpha: float, collection: bool = False) -> Dataset:
    """describe.h5 and the keypoint files of every mesh at ``alpha``; ``collection``: ``ds`` is W's collection,
    which is then recorded as described at ``alpha``."""
    if collection:
        record_describe_alpha(cfg.workdir, alpha)
    return _per_mesh(ds, cfg, summary, _describe_task, (float(alpha),), "describe")


def check_targets(ds: Dataset, targets: list[str], subset: str, summary: Summary) -> tuple[Dataset, list[str]]:
    """Refuse unknown classes (with the nearest names) before any work; fail targets with too few shapes.

    Returns the shapes the remaining targets read and those targets; a target that cannot be tuned is
    recorded in ``summary`` as failed, so the others still run.

    Raises
    ------
    ConfigError
        A class not in the dataset.
    """
    import difflib

    from owks_cli.stages.optimize import GLOBAL, target_members

    for t in targets:
        if t not in GLOBAL and t not in ds.classes:
            near = difflib.get_close_matches(t, ds.classes, n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(near)}?" if near else f" (classes: {', '.join(ds.classes)})"
            raise ConfigError(f"--class: no class {t!r} in the dataset{hint}")
    needed, runnable = set(), []
    for t in targets:
        try:
            needed.update(ds.ids[i] for i in target_members(ds, t, subset))
            runnable.append(t)
        except OwksError as exc:
            summary.add([Outcome(t, "optimize", "failed", 0.0, str(exc))])
    return without(ds, set(ds.ids) - needed), runnable


def _optimize_task(ds: Dataset, workdir: str, cfg: Config, target: str, subset: str, threads: int = 1,
                   progress: bool = False) -> tuple[str, dict | str, float]:
    """One target's result, or the message of the OwksError that stopped it (a failure does not stop the others).

    ``threads`` > 1: the global objectives hand their classes or shapes to a pool of that many threads (results
    identical to one thread's). Workers draw no step bar of their own (it would interleave with the others'): the
    target bar counts them.
    """
    from owks_cli.stages.optimize import optimize_target

    t0 = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            map_ = stack.enter_context(ThreadPoolExecutor(threads)).map if threads > 1 else map
            res = optimize_target(ds, Path(workdir), cfg, target, subset, progress=progress, map_=map_)
    except OwksError as exc:
        return target, str(exc), time.perf_counter() - t0
    return target, res, time.perf_counter() - t0


def optimize(ds: Dataset, cfg: Config, summary: Summary, targets: list[str], subset: str) -> dict[str, dict]:
    """Run MPSO for each target (class names, ``global``, ``global-discriminative``), reporting failures.

    Targets go to ``cfg.jobs`` workers, one each, the global ones first: they read every training shape (SHREC'11:
    ~3 min each, a class ~7 s), so the classes fill in around them. Each shape's basis is built once and shared
    through ``W/cache/owks_basis`` (stages/bases.py), removed when all targets (of every run on the work folder) are
    done; at rank r ~21 (docs/method.md §4) SHREC'11's 300 training shapes take ~0.5 GB in memory, so two workers can
    each hold them.
    Workers left over when there are fewer targets than jobs become threads of the global objectives.
    """
    from owks_cli.stages.bases import shared_bases
    from owks_cli.stages.optimize import GLOBAL

    # Fresh results are read here: no worker starts to read a JSON file.
    done = [(t, found, 0.0) for t in targets for found in [_fresh_result(ds, cfg, t, subset)] if found is not None]
    reused = {t for t, _, _ in done}
    stale = [t for t in targets if t not in reused]
    firsts = [t for t in stale if t in GLOBAL]
    ordered = firsts + [t for t in stale if t not in GLOBAL]
    threads = max(1, cfg.jobs // max(1, len(ordered)))
    with shared_bases(Path(cfg.workdir)) as kept:  # the targets' shared bases (stages/bases.py), removed after them
        if len(ordered) <= 1 or cfg.jobs == 1:  # here, with a bar counting the swarm's steps
            with threadpool_limits(limits=1):
                done += [_optimize_task(ds, cfg.workdir, cfg, t, subset, threads, progress=True) for t in ordered]
        else:
            done += list(run_tasks(_optimize_task, [(ds, cfg.workdir, cfg, t, subset, threads) for t in ordered],
                                  desc=f"optimize ({len(firsts)} global first)" if firsts else "optimize",
                                  unit="target", **cfg.workers))
    by_target = {target: (res, seconds) for target, res, seconds in done}
    for target in targets:
        out = _optimize_outcome(target, *by_target[target])
        if kept and target == targets[0]:
            out.notes.append(kept)
        summary.add([out])
    return {t: by_target[t][0] for t in targets if not isinstance(by_target[t][0], str)}


def _optimize_outcome(target: str, res: dict | str, seconds: float) -> Outcome:
    """The summary's line of one optimize target (``res``: its result, or its failure's message)."""
    if isinstance(res, str):
        return Outcome(target, "optimize", "failed", seconds, res)
    out = Outcome(target, "optimize", "reused" if res["reused"] else "built", seconds)
    if res["replaced"]:
        out.notes.append(f"rebuilt: {res['replaced']}")
    if any(res["on_bound"]):
        out.notes.append(f"alpha_opt on a bound of {res['bounds']} in {sum(res['on_bound'])} of "
                         f"{len(res['on_bound'])} runs: the fitness prefers the edge of the search range")
    if any(res["flat_fitness"]):
        out.notes.append("fitness constant over every evaluated alpha (identical shapes?): first best returned")
    out.notes.append(f"alpha_opt {res['alpha_opt']:.3f} +- {res['alpha_std']:.3f}, fitness {res['fitness']:.4g} "
                     f"(at alpha 7: {res['fitness_at_default_alpha']:.4g})")
    return out


def _targets(ds: Dataset) -> tuple[list[str], list[str]]:
    """The classes with at least 2 training shapes, and the optimize targets of a run: those and the global ones."""
    from owks_cli.stages.optimize import GLOBAL

    tunable = [c for c in ds.classes if len(ds.members(c, "train")) >= 2]
    targets = tunable + ([g for g in GLOBAL if g != "global-discriminative" or len(ds.classes) >= 2]
                         if tunable else [])
    return tunable, targets


def _fresh_result(ds: Dataset, cfg: Config, target: str, subset: str) -> dict | None:
    """``target``'s stored result when it is fresh (its key: the parameters, members and their eigen keys), else
    None, also where the target cannot be tuned (the optimize task reports that)."""
    from owks_cli.io.store import Store
    from owks_cli.stages.optimize import optimize_key, stored_result

    try:
        key = optimize_key(ds, Path(cfg.workdir), cfg, target, subset)[0]
    except OwksError:
        return None
    return stored_result(Store(cfg.workdir).optimize(target, subset)[1], key)[0]


def _fresh_meshes(ds: Dataset, cfg: Config) -> dict[str, dict] | None:
    """The optimize results (by target, verified) when every per-mesh artefact of a run (laplacian, eigen, describe,
    keypoint files), every optimize result and the retrieval are fresh by their keys alone, else None.

    Decided from the mesh files' hashes and the artefacts' attributes, no array read. The spectral and describe
    stages otherwise verify every array on every run, because the optimizer reads the eigenpairs without rebuilding
    them; when all of them and every result built from them are fresh, nothing in the run reads them, so a rerun
    on an unchanged collection skips the verification (and its worker pool) instead of paying it.
    """
    from owks_cli.io.artefacts import artefact_key
    from owks_cli.io.exports import keypoints_fresh
    from owks_cli.io.store import Store
    from owks_cli.stages.describe import describe_key
    from owks_cli.stages.retrieve import retrieval_key
    from owks_cli.stages.spectral import fresh_by_keys

    workdir, store = Path(cfg.workdir), Store(cfg.workdir)
    try:
        if len(ds.ids) < 2 or not all(fresh_by_keys(m, Path(p), workdir, cfg) for m, p in zip(ds.ids, ds.paths)):
            return None
    except OwksError:  # a mesh the normal path reports (unreadable, over the vertex limit): it takes that path
        return None
    results = {}
    for target in _targets(ds)[1]:
        results[target] = _fresh_result(ds, cfg, target, "train")
        if results[target] is None:
            return None
    alpha = results.get("global", {}).get("alpha_opt", cfg.wks.alpha)
    for m in ds.ids:
        key = describe_key(cfg, alpha, artefact_key(store.mesh(m, "eigen"), "eigen"))
        if artefact_key(store.mesh(m, "describe"), "describe") != key or not keypoints_fresh(
                workdir, m, cfg.keypoints.pictures):
            return None
    # A retrieval to redo reads every describe artefact: they are verified (and a damaged one rebuilt) first.
    alphas = {t: r["alpha_opt"] for t, r in results.items()}
    if retrieval_key(ds, workdir, cfg, alphas, alpha, {t: "train" for t in alphas}) != artefact_key(
            store.retrieval(), "retrieve"):
        return None
    return results


@dataclasses.dataclass
class RunResult:
    """What :func:`run` did: the evaluation (report and its opening; None when a stage could not run, ``notes`` say
    why), the outcomes, seconds per stage, classes left untuned."""

    evaluation: Evaluation | None
    summary: Summary
    times: dict[str, float]
    untuned: list[str]
    notes: list[str] = dataclasses.field(default_factory=list)


def run(ds: Dataset, cfg: Config) -> RunResult:
    """laplacian -> eigen -> optimize -> describe -> retrieve -> evaluate over ``ds``.

    Classes with fewer than 2 training shapes are not tuned (listed in ``untuned``; their shapes take the
    global alpha), nor are the global alphas when no class has 2 training shapes. A stage that cannot run on the
    shapes left (fewer than 2, or a retrieval owks cannot score) is skipped with a note saying why, and so are
    the stages after it; the result's ``evaluation`` is then None and the outcomes hold every failure.
    """
    from owks_cli.stages.evaluate import evaluate
    from owks_cli.stages.query import ensure_index
    from owks_cli.stages.retrieve import build_retrieval

    summary = Summary()
    times: dict[str, float] = {}
    notes: list[str] = []
    t = time.perf_counter()
    n_given = len(ds.ids)
    fresh = _fresh_meshes(ds, cfg)
    if fresh is None:
        ds = spectral(ds, cfg, summary)
    else:
        summary.add([Outcome(m, stage, "reused") for m in ds.ids for stage in ("laplacian", "eigen")])
        notes.append(f"the {len(ds.ids)} meshes' artefacts and every alpha are fresh (decided from their keys): no "
                     "mesh was read again")
    times["laplacian+eigen"] = time.perf_counter() - t
    tunable, targets = _targets(ds)
    if len(ds.ids) < 2:
        notes.append(f"optimize, describe, retrieve and evaluate skipped: {len(ds.ids)} of the {n_given} shapes "
                     "have eigenpairs, and retrieval needs 2")
        return RunResult(None, summary, times, sorted(set(ds.classes) - set(tunable)), notes)
    t = time.perf_counter()
    if not tunable:
        notes.append("global alphas not tuned: no class has 2 training shapes (every shape is described at "
                     f"wks.alpha = {cfg.wks.alpha:g})")
    if fresh is not None:  # read and verified by _fresh_meshes: not read again
        results = fresh
        summary.add([_optimize_outcome(target, res, 0.0) for target, res in results.items()])
    else:
        results = optimize(ds, cfg, summary, targets, "train") if targets else {}
    times["optimize"] = time.perf_counter() - t
    t = time.perf_counter()
    alpha = results.get("global", {}).get("alpha_opt", cfg.wks.alpha)
    if fresh is not None:
        record_describe_alpha(cfg.workdir, alpha)
        summary.add([Outcome(m, "describe", "reused") for m in ds.ids])
    else:
        ds = describe(ds, cfg, summary, alpha, collection=True)
    times["describe"] = time.perf_counter() - t
    if len(ds.ids) < 2:
        notes.append(f"retrieve and evaluate skipped: {len(ds.ids)} of the {n_given} shapes are described, and "
                     "retrieval needs 2")
        return RunResult(None, summary, times, sorted(set(ds.classes) - set(tunable)), notes)
    t = time.perf_counter()
    try:
        build_retrieval(ds, Path(cfg.workdir), cfg, {k: v["alpha_opt"] for k, v in results.items()}, alpha)
        _, placed_again = ensure_index(ds, Path(cfg.workdir), cfg)
        notes += placed_again
        times["retrieve"] = time.perf_counter() - t
        t = time.perf_counter()
        evaluation = evaluate(Path(cfg.workdir), cfg.published, **cfg.workers)
        times["evaluate"] = time.perf_counter() - t
    except OwksError as exc:
        notes.append(f"the run stopped before its report: {exc}")
        return RunResult(None, summary, times, sorted(set(ds.classes) - set(tunable)), notes)
    return RunResult(evaluation, summary, times, sorted(set(ds.classes) - set(tunable)), notes)


def _query_task(workdir: str, path: str, names: list[str] | None) -> tuple[list[Outcome], object]:
    """One query's :class:`~owks_cli.stages.query.Placed` (None when it failed) and its outcomes, named by its file;
    picklable for the workers, each of which reads the index once."""
    from owks_cli.stages.query import place

    found = []
    outcomes = guarded("query", path, path, lambda out: found.append(place(open_index(workdir), Path(path),
                                                                             Path(workdir), out, names)))
    for o in outcomes:
        o.mesh_id = path
    return outcomes, (found[0] if found else None)


def open_index(workdir: str):
    """The work folder's index, read once a process (and again when the file changed)."""
    from owks_cli.io.index import read_index
    from owks_cli.io.store import Store

    path = Store(workdir).index()
    stamp = (str(path.resolve()), path.stat().st_mtime_ns) if path.exists() else None
    if _INDEX.get("stamp") != stamp or stamp is None:
        _INDEX.update(stamp=stamp, index=read_index(Path(workdir)))
    return _INDEX["index"]


_INDEX: dict = {}


def query(paths: list, workdir: Path, summary: Summary, workers: dict,
          names: list[str] | None = None) -> tuple[object, list]:
    """Place every mesh under ``paths`` in the index of ``workdir`` (:func:`owks_cli.stages.query.place`, by the
    descriptors ``names``, None: every one) on the ``workers``; returns the index and the placed queries in the
    order of ``paths`` (failed ones are in ``summary``)."""
    index = open_index(str(workdir))
    files = [str(p) for p in paths]
    placed = {}
    for outcomes, got in run_tasks(_query_task, [(str(workdir), f, names) for f in files], desc="queries", unit="query",
                                   progress=len(files) > 1, **workers):
        summary.add(outcomes)
        if got is not None:
            placed[got.source] = got
    return index, [placed[f] for f in files if f in placed]
