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

from owks_cli.config import Config
from owks_cli.core.optimise.fitness import ClassFitness, DiscriminativeFitness
from owks_cli.core.optimise.mpso import MPSOParams, mpso, summarize_runs
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.errors import ArtefactError, ParameterError
from owks_cli.io.artefacts import artefact_key, make_key, read_optimize_result, write_artefact
from owks_cli.io.atomic import write_text
from owks_cli.io.dataset import Dataset
from owks_cli.io.safe_names import RESERVED
from owks_cli.parallel import run_tasks
from owks_cli.io.store import SUBSETS, Store
from owks_cli.stages.common import load_eigen

GLOBAL = RESERVED


class MeanClassFitness:
    """Mean of the class fitness over several classes (the ``global`` objective of docs/method.md §9)."""

    def __init__(self, parts: list[ClassFitness]):
        self.parts = parts

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.mean([f(X) for f in self.parts], axis=0)


def _one_run(fitness, params: MPSOParams, seed: int) -> tuple[int, object]:
    """One seeded MPSO run (a picklable task, so the R runs can go to parallel workers)."""
    return seed, mpso(fitness, params, dim=1, seed=seed, vectorized=True)


def _bases(ds: Dataset, workdir: Path, idx: list[int], cfg: Config) -> list[Spectrum]:
    # float32: the fitness streams phi^2 once per shape and swarm step; its rounding (1e-7) is far below the
    # histogram bin widths, and the result stays bit-reproducible. One float64 artefact at a time is held: the
    # 300 training shapes of SHREC'11 would otherwise need 6.6 GB of them at once beside their 3.4 GB bases.
    out = []
    for i in idx:
        e = load_eigen(workdir, ds.ids[i])
        out.append(Spectrum.from_eigen(e["evals"], e["evecs"], e["mass"], cfg.wks.n_energies, np.float32))
    return out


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


def optimize_target(ds: Dataset, workdir: Path, cfg: Config, target: str, subset: str) -> dict:
    """Optimise alpha for one class, or for ``global``/``global-discriminative``; reuse a fresh result.

    Returns the JSON summary written to ``W/optimize/<subset>/<target>.json``; ``replaced`` says why an existing
    result was not reused ("" when there was none).
    """
    key, idx, params = optimize_key(ds, workdir, cfg, target, subset)
    fit_opts, m, seeds = params["fitness"], params["mpso"], params["seeds"]
    h5_path, json_path = Store(workdir).optimize(target, subset)
    replaced = ""
    if json_path.exists():
        try:
            return dict(read_optimize_result(json_path, key), reused=True, replaced="")
        except ArtefactError as exc:
            replaced = str(exc)
    bases = _bases(ds, workdir, idx, cfg)
    if target == "global":
        parts = []
        for c in ds.classes:
            members = [j for j, i in enumerate(idx) if ds.labels[i] == c]
            if len(members) >= 2:
                parts.append(ClassFitness([bases[j] for j in members], 0, **fit_opts))
        fitness = MeanClassFitness(parts)
    elif target == "global-discriminative":
        fitness = DiscriminativeFitness(bases, [ds.labels[i] for i in idx], **fit_opts)
    else:
        fitness = ClassFitness(bases, 0, **fit_opts)
    t0 = time.perf_counter()
    params_ = cfg.mpso.params()
    done = run_tasks(_one_run, [(fitness, params_, seed) for seed in seeds], jobs=min(cfg.jobs, len(seeds)),
                     backend=cfg.backend, scheduler=cfg.scheduler, desc=f"optimize {target}", unit="run")
    runs = [res for _, res in sorted(done, key=lambda pair: pair[0])]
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
