"""The fused descriptor ``owks-fused`` (docs/method.md §13, §16): MPSO tunes the weights of a sum of distance
matrices, and held-out folds of the training split decide the rest.

The paper's optimizer grown up: the same swarm (Table 1 settings, the paper's 1-D case generalised to one
weight per descriptor, bounds ``[0, fusion.weight_max]``) minimises one minus a retrieval score of the
training queries among the training shapes. Which components enter, how far the weights are pulled towards equal
weights and the learnt metric's share are chosen on held-out folds
(:func:`owks_cli.core.retrieval.fusion.cross_validated_fusion`). Scales, weights and choices use training shapes
only.

``W/retrieval/fusion.h5`` holds every run's global-best trace of the swarm on the whole training split (for the
report's figure; none when one component alone was kept), the weights and the robust scales; its key is the
retrieval key it was tuned for.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.config import Config
from owks_cli.core.optimize.mpso import mpso_runs
from owks_cli.core.retrieval.folds import pooled_mean
from owks_cli.core.retrieval.fusion import (
    Copies,
    FusionFitness,
    cross_validated_fusion,
    fused_distance,
    robust_scales,
)
from owks_cli.errors import ParameterError
from owks_cli.io.artefacts import write_artefact
from owks_cli.io.store import Store
from owks_cli.stages.selection import LEARNT, Learnt, TrainingFolds


def components(cfg: Config, D: dict[str, np.ndarray], aliases: dict[str, str]) -> tuple[list[str], list[str]]:
    """The configured components that were computed (each named by the descriptor computed for it, once) and
    the ones that were not (e.g. ``owks-global`` without its optimization result)."""
    found, missing = [], []
    for name in cfg.fusion.components:
        real = aliases.get(name, name)
        if real in D:
            found += [real] if real not in found else []
        else:
            missing.append(name)
    return found, missing


def fuse(D: dict[str, np.ndarray], cv: TrainingFolds | None, workdir: Path, cfg: Config, aliases: dict[str, str],
         key: str, learnt: Learnt | None = None,
         copies: tuple[dict[str, np.ndarray], np.ndarray, dict] | None = None) -> tuple[np.ndarray, dict]:
    """Choose and tune the fusion on the training split's folds ``cv``; return the fused (N, N) distances and a
    summary. ``learnt``: the learnt metric, whose share the folds choose (None: no learnt metric). ``copies``:
    perturbed copies of training shapes (``robustness.augment``) as extra queries of every estimate and weight fit,
    ``(component -> distances from each copy to each training shape (a, t), the position of each copy's source in
    the training split (a,), the record of their making)``.

    Raises
    ------
    ParameterError
        Fewer than 2 components, or a training split without a class of 2 shapes.
    """
    names, missing = components(cfg, D, aliases)
    if len(names) < 2:
        raise ParameterError(f"fusion.components: expected at least 2 computed descriptors, got {names}")
    if cv is None:
        raise ParameterError("split: the fusion is tuned on the training split, which has no class of 2 shapes")
    t0 = time.perf_counter()
    stack = np.stack([D[n] for n in names])
    scales = robust_scales(stack, cv.train)
    f = cfg.fusion
    seeds = list(range(cfg.mpso.seed, cfg.mpso.seed + cfg.mpso.runs))
    # The particles on cfg.jobs threads: a SHREC'11 call of 100 particles takes ~0.13 s on one thread, the swarm ~4 s
    # on two.
    with threadpool_limits(limits=1), ThreadPoolExecutor(max(1, cfg.jobs)) as pool:
        def fit_weights(Ds: np.ndarray, labels: np.ndarray, sc: np.ndarray, extra: Copies | None):
            m = len(sc)
            fitness = FusionFitness(Ds, labels, sc, f.objective, pool.map, extra)
            runs = mpso_runs(fitness, cfg.mpso.params(bounds=((0.0,) * m, (f.weight_max,) * m)), seeds, dim=m,
                             vectorized=True)
            return np.mean([r.best_position for r in runs], axis=0), runs  # the paper's estimate: the runs' mean

        train_block = stack[:, cv.train][:, :, cv.train]
        extra = Copies(np.stack([copies[0][n] for n in names]), copies[1]) if copies is not None else None
        choice = cross_validated_fusion(train_block, names, cv.labels, scales, cv.folds, fit_weights, f.objective,
                                        learnt.refit if learnt is not None else None, extra)
    every = names + ([LEARNT] if learnt is not None else [])
    full = np.stack([D[n] if n != LEARNT else learnt.D for n in every])
    runs = choice.fit or []
    summary = {"components": every, "missing": missing, "objective": f.objective, "chosen": choice.chosen,
               "weights": dict(zip(every, choice.weights.tolist())), "kept": choice.kept, "left_out": choice.left_out,
               "shrinkage": choice.shrinkage, "blend": choice.blend if learnt is not None else None,
               "estimates": {k: {str(a): b for a, b in v.items()} for k, v in choice.estimates.items()},
               "estimate": choice.estimate, "fold_scores": choice.fold_scores,
               "cv_ft": pooled_mean(choice.held_out_ft),
               "copies": (dict(copies[2], cv_ft=choice.copies_ft) if copies is not None else None),
               "elimination": [list(step) for step in choice.elimination], "folds": cfg.selection.folds,
               "n_train": int(cv.train.size), "flat_runs": sum(r.all_equal for r in runs),
               "seconds": round(time.perf_counter() - t0, 3)}
    steps = cfg.mpso.iterations + 1
    write_artefact(Store(workdir).fusion(), "fusion", key,
                   {"gbest": (np.stack([r.gbest_history for r in runs]) if runs else
                              np.zeros((0, steps, len(choice.kept)))),
                    "gbest_fitness": (np.stack([r.best_fitness_history for r in runs]) if runs else
                                      np.zeros((0, steps))),
                    "weights": choice.weights, "scales": choice.scales,
                    "seeds": np.array(seeds if runs else [], dtype=int)},
                   params={"fusion": cfg.view("fusion"), "mpso": cfg.view("mpso"), "selection": cfg.view("selection")},
                   info=summary)
    return fused_distance(full, choice.scales, choice.weights), summary
