"""The fused descriptor ``owks-fused`` (docs/method.md §13): MPSO tunes the weights of a sum of distance matrices.

The paper's optimizer grown up: the same swarm (Table 1 settings, the paper's 1-D case generalised to one
weight per descriptor, bounds ``[0, fusion.weight_max]``) minimises one minus a retrieval score of the
training queries among the training shapes. Scales, weights and the choice below use training shapes only.

``W/retrieval/fusion.h5`` holds every run's global-best trace (for the report's figure), the weights and the
robust scales; its key is the retrieval key it was tuned for.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from owks_cli.config import Config
from owks_cli.core.optimize.mpso import mpso_runs
from owks_cli.core.retrieval.fusion import FusionFitness, fused_distance, robust_scales
from owks_cli.errors import ParameterError
from owks_cli.io.artefacts import write_artefact
from owks_cli.io.dataset import Dataset
from owks_cli.io.store import Store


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


def fuse(D: dict[str, np.ndarray], ds: Dataset, workdir: Path, cfg: Config, aliases: dict[str, str],
         key: str) -> tuple[np.ndarray, dict]:
    """Tune the fusion weights on the training split; return the fused (N, N) distances and a summary.

    Of the swarm's mean weights (the paper's estimate: the mean of the runs' best positions), the best run's
    weights and each component alone, the one with the highest training score is kept, so the fused entry
    is never worse on the training queries than any component alone.

    Raises
    ------
    ParameterError
        Fewer than 2 components, or a training split without a class of 2 shapes.
    """
    names, missing = components(cfg, D, aliases)
    if len(names) < 2:
        raise ParameterError(f"fusion.components: expected at least 2 computed descriptors, got {names}")
    train = np.asarray(ds.train, dtype=int)
    labels = np.asarray(ds.labels)[train]
    if train.size < 2 or np.unique(labels, return_counts=True)[1].max(initial=0) < 2:
        raise ParameterError("split: the fusion is tuned on the training split, which has no class of 2 shapes")
    t0 = time.perf_counter()
    stack = np.stack([D[n] for n in names])
    scales = robust_scales(stack, train)
    m, f = len(names), cfg.fusion
    params = cfg.mpso.params(bounds=((0.0,) * m, (f.weight_max,) * m))
    seeds = list(range(cfg.mpso.seed, cfg.mpso.seed + cfg.mpso.runs))
    # The particles on cfg.jobs threads: a SHREC'11 call of 100 particles takes ~0.13 s on one thread, the swarm ~4 s
    # on two.
    with threadpool_limits(limits=1), ThreadPoolExecutor(max(1, cfg.jobs)) as pool:
        fitness = FusionFitness(stack[:, train][:, :, train], labels, scales, cfg.fusion.objective, pool.map)
        runs = mpso_runs(fitness, params, seeds, dim=m, vectorized=True)
    best_run = min(runs, key=lambda r: r.best_fitness)
    candidates = {"mean of the runs": np.mean([r.best_position for r in runs], axis=0),
                  "best run": best_run.best_position}
    candidates |= {f"{n} alone": np.eye(m)[j] for j, n in enumerate(names)}
    scores = {label: fitness.score(w) for label, w in candidates.items()}
    chosen = max(scores, key=scores.get)  # the first of equal scores: the swarm's mean before the rest
    weights = candidates[chosen]
    summary = {"components": names, "missing": missing, "objective": f.objective, "chosen": chosen,
               "weights": dict(zip(names, weights.tolist())), "train_scores": scores,
               "n_train": int(train.size), "flat_runs": sum(r.all_equal for r in runs),
               "seconds": round(time.perf_counter() - t0, 3)}
    write_artefact(Store(workdir).fusion(), "fusion", key,
                   {"gbest": np.stack([r.gbest_history for r in runs]),
                    "gbest_fitness": np.stack([r.best_fitness_history for r in runs]),
                    "weights": weights, "scales": scales, "seeds": np.array(seeds)},
                   params={"fusion": cfg.view("fusion"), "mpso": cfg.view("mpso")}, info=summary)
    return fused_distance(stack, scales, weights), summary
