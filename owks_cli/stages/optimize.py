"""The optimize stage: MPSO over alpha per class and globally, ``W/optimize/<subset>/<name>.h5`` and ``.json``.

Per class (the paper): the class fitness of the reference shape against the other members. Globally: one
alpha for all training shapes, with either the mean class fitness (``global``) or the discriminative
ratio of within- to between-class MSE (``global-discriminative``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from owks_cli.config import Config
from owks_cli.core.optimize.fitness import ClassFitness, DiscriminativeFitness, MeanClassFitness
from owks_cli.core.optimize.mpso import mpso_runs, summarize_runs
from owks_cli.core.signatures.owks_basis import OwksBasis
from owks_cli.core.signatures.wks import STANDARD_ALPHA
from owks_cli.errors import ArtefactError, ParameterError
from owks_cli.io.artefacts import artefact_key, write_artefact
from owks_cli.io.atomic import write_text
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import make_key
from owks_cli.io.optimize_result import read_optimize_result
from owks_cli.io.safe_names import RESERVED
from owks_cli.io.store import SUBSETS, Store
from owks_cli.stages.bases import bases_for

GLOBAL = RESERVED


def target_members(ds: Dataset, target: str, subset: str) -> list[int]:
    """Indices of the shapes the objective of ``target`` reads, ascending within each class."""
    if target in GLOBAL:
        return [i for c in ds.classes for i in ds.members(c, subset)]
    if target not in ds.classes:
        raise ParameterError(f"--class: no class {target!r} in the dataset (classes: {', '.join(ds.classes)})")
    idx = ds.members(target, subset)
    if len(idx) < 2:
        raise ParameterError(f"class {target!r}: needs at least 2 shapes in the {subset} set, has {len(idx)}")
    return idx


def _fitness_options(cfg: Config) -> dict:
    return cfg.view("histogram")


def optimize_key(ds: Dataset, workdir: Path, cfg: Config, target: str, subset: str) -> tuple[str, list[int], dict]:
    """Content key of ``target``'s result (parameters, members, their eigen keys), its members and parameters."""
    idx = target_members(ds, target, subset)
    m = cfg.view("mpso")
    params = {"mpso": m, "fitness": _fitness_options(cfg), "n_energies": cfg.wks.n_energies,
              "target": target, "subset": subset, "members": [ds.ids[i] for i in idx],
              "seeds": [m["seed"] + r for r in range(m["runs"])]}
    eig_keys = [artefact_key(Store(workdir).mesh(ds.ids[i], "eigen"), "eigen") or "missing" for i in idx]
    return make_key("optimize", params, parents=eig_keys), idx, params


def stored_result(json_path: Path, key: str) -> tuple[dict | None, str]:
    """The verified result at ``json_path`` of content key ``key`` (None when absent or not reusable) and why it was
    not reusable ("" when absent)."""
    if not json_path.exists():
        return None, ""
    try:
        return dict(read_optimize_result(json_path, key), reused=True, replaced=""), ""
    except ArtefactError as exc:
        return None, str(exc)


def _fitness(ds: Dataset, target: str, idx: list[int], bases: list[OwksBasis], cfg: Config, map_=map):
    fit_opts = _fitness_options(cfg)
    if target == "global":
        parts = []
        for c in ds.classes:
            members = [j for j, i in enumerate(idx) if ds.labels[i] == c]
            if len(members) >= 2:
                parts.append(ClassFitness([bases[j] for j in members], 0, **fit_opts))
        return MeanClassFitness(parts, map_)
    if target == "global-discriminative":
        return DiscriminativeFitness(bases, [ds.labels[i] for i in idx], **fit_opts, map_=map_)
    return ClassFitness(bases, 0, **fit_opts)


def optimize_target(ds: Dataset, workdir: Path, cfg: Config, target: str, subset: str, progress: bool = True,
                    map_=map) -> dict:
    """Optimize alpha for one class, or for ``global``/``global-discriminative``; reuse a fresh result.

    The R seeded runs advance in lockstep in this process (:func:`mpso_runs`): each step streams every shape's
    basis once for all R x S particles. ``map_``: how the global objectives evaluate their classes or shapes (a
    thread pool's ``map``; the result does not depend on it).

    Returns the JSON summary written to ``W/optimize/<subset>/<target>.json``; ``replaced`` says why an existing
    result was not reused ("" when there was none).
    """
    key, idx, params = optimize_key(ds, workdir, cfg, target, subset)
    h5_path, json_path = Store(workdir).optimize(target, subset)
    found, replaced = stored_result(json_path, key)
    if found is not None:
        return found
    m, seeds = params["mpso"], params["seeds"]
    fitness = _fitness(ds, target, idx, bases_for(ds, workdir, idx, cfg), cfg, map_)
    t0 = time.perf_counter()
    params_ = cfg.mpso.params()
    with tqdm(total=params_.iterations + 1, desc=f"optimize {target}", unit="step", dynamic_ncols=True,
              disable=not progress) as bar:
        runs = mpso_runs(fitness, params_, seeds, dim=1, vectorized=True, on_step=lambda t: bar.update())
    seconds = time.perf_counter() - t0
    s = summarize_runs(runs)
    at_default = float(fitness(np.array([[STANDARD_ALPHA]]))[0])
    summary = {
        "target": target,
        "objective": {"global": "mean class fitness", "global-discriminative": "within/between MSE ratio"}.get(
            target, "class fitness (reference vs members)"),
        "alpha_opt": float(s["mean_position"][0]),
        "alpha_std": float(s["std_position"][0]),
        "alpha_runs": [float(r.best_position[0]) for r in runs],
        # Runs can end in different basins of the jagged fitness, so the mean (docs/method.md §8, the paper's Table 3)
        # may sit between them: the best run is reported beside it.
        "alpha_best": float(min(runs, key=lambda r: r.best_fitness).best_position[0]),
        "fitness_best": float(min(r.best_fitness for r in runs)),
        "fitness": float(s["mean_fitness"]),
        "fitness_std": float(s["std_fitness"]),
        "fitness_runs": [float(r.best_fitness) for r in runs],
        "fitness_at_default_alpha": at_default,
        "default_alpha": STANDARD_ALPHA,
        "on_bound": [bool(r.on_bound) for r in runs],
        "flat_fitness": [bool(r.all_equal) for r in runs],
        "seeds": seeds,
        "members": params["members"],
        "reference": params["members"][0],
        "subset": subset,
        "bounds": m["bounds"],
        "seconds": round(seconds, 3),
        "evaluations": int(sum(r.n_evaluations for r in runs)),
        "key": key,
    }
    datasets = {
        "gbest": np.stack([r.gbest_history[:, 0] for r in runs]),
        "best_fitness": np.stack([r.best_fitness_history for r in runs]),
        "positions": np.stack([r.positions[:, :, 0] for r in runs]),
        "fitness": np.stack([r.fitness for r in runs]),
        "seeds": np.array(seeds),
    }
    write_artefact(h5_path, "optimize", key, datasets, params=params, info={k: v for k, v in summary.items()
                                                                              if k != "members"})
    write_text(json_path, json.dumps(summary, indent=2) + "\n")
    return dict(summary, reused=False, replaced=replaced)


def load_alphas(ds: Dataset, workdir: Path, cfg: Config) -> tuple[dict[str, float], dict[str, str], list[str]]:
    """alpha_opt of every result in ``W/optimize`` made for this dataset's shapes and these parameters.

    A result of the training split is preferred to one of all shapes. Returns the alphas by target, the subset
    each was tuned on (``train`` or ``all``), and a note for each result that was found but not used (stale,
    or malformed).
    """
    alphas, subsets, notes = {}, {}, []
    for target in [*ds.classes, *GLOBAL]:
        problems = []
        for subset in SUBSETS:
            json_path = Store(workdir).optimize(target, subset)[1]
            if not json_path.exists():
                continue
            try:
                key = optimize_key(ds, workdir, cfg, target, subset)[0]
                alphas[target] = float(read_optimize_result(json_path, key)["alpha_opt"])
                subsets[target] = subset
                break
            except (ArtefactError, ParameterError) as exc:
                problems.append(str(exc))
        else:
            notes += [f"not used: {p}" for p in problems]
    return alphas, subsets, notes
