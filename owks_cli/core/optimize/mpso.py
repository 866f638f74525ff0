"""Modified particle swarm optimization (MPSO, paper section 2.3; docs/method.md §8): minimises a fitness.

The inertia weight falls linearly from ``w_max`` to ``w_min``; personal bests follow equation (10)
(a position replaces the personal best when its fitness is ``<=``), the global best equation (11)
(argmin over the personal bests, ties to the lowest particle index). One ``numpy.random.Generator``
drives every draw, so a seed fixes the result bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from typing import Callable, Iterable

import numpy as np

from owks_cli.errors import NumericalError, ParameterError, check_int

#: A best position within this fraction of the range from a bound counts as "on the bound".
ON_BOUND_RTOL = 1e-6


def _check_real(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ParameterError(f"{name}: expected a finite number, got {value!r}")


@dataclass(frozen=True)
class MPSOParams:
    """Swarm settings.

    swarm_size : int >= 1, particles S
    iterations : int >= 1, velocity/position updates T
    w_max, w_min : float, inertia at the first and (limit of the) last update
    c1, c2 : float >= 0, cognitive and social acceleration
    bounds : (lo, hi), finite, lo < hi: either two floats (the same box side in every dimension, the paper's
        1-D case) or two equal-length tuples (one side per dimension, for a d-dimensional search)
    velocity_clamp : float > 0, |v_j| <= velocity_clamp * (hi_j - lo_j) in each dimension j
    """

    swarm_size: int = 10
    iterations: int = 50
    w_max: float = 0.9
    w_min: float = 0.4
    c1: float = 2.0
    c2: float = 2.0
    bounds: tuple[float, float] = (1.0, 30.0)
    velocity_clamp: float = 0.2

    def __post_init__(self):
        check_int("swarm_size", self.swarm_size, 1)
        check_int("iterations", self.iterations, 1)
        for name in ("w_max", "w_min", "c1", "c2", "velocity_clamp"):
            _check_real(name, getattr(self, name))
        for name in ("c1", "c2"):
            if getattr(self, name) < 0:
                raise ParameterError(f"{name}: expected >= 0, got {getattr(self, name)!r}")
        if self.velocity_clamp <= 0:
            raise ParameterError(f"velocity_clamp: expected > 0, got {self.velocity_clamp!r}")
        try:
            lo, hi = self.bounds
        except (TypeError, ValueError):
            raise ParameterError(f"bounds: expected a pair (lo, hi), got {self.bounds!r}") from None
        per_dim = not isinstance(lo, Real) or not isinstance(hi, Real)
        if per_dim and (np.ndim(lo) != 1 or np.ndim(hi) != 1 or len(lo) != len(hi) or len(lo) == 0):
            raise ParameterError(f"bounds: expected two floats or two sequences of equal length, got {self.bounds!r}")
        sides = zip(lo, hi) if per_dim else [(lo, hi)]
        for j, (a, b) in enumerate(sides):
            _check_real(f"bounds[0][{j}]" if per_dim else "bounds[0]", a)
            _check_real(f"bounds[1][{j}]" if per_dim else "bounds[1]", b)
            if not a < b:
                raise ParameterError(f"bounds: expected lo < hi in every dimension, got {self.bounds!r}")

    def box(self, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """The search box as (d,) float arrays ``lo``, ``hi``; per-dimension bounds must have ``dim`` sides."""
        lo, hi = (np.broadcast_to(np.asarray(b, dtype=float), (dim,)) if np.ndim(b) == 0 else np.asarray(b, float)
                  for b in self.bounds)
        if lo.shape != (dim,):
            raise ParameterError(f"bounds: expected {dim} sides for a {dim}-dimensional search, got {lo.size}")
        return lo, hi

    def vmax(self, dim: int = 1) -> np.ndarray:
        """Largest speed in each dimension, ``velocity_clamp * (hi - lo)``: (d,) float array."""
        lo, hi = self.box(dim)
        return self.velocity_clamp * (hi - lo)


@dataclass(frozen=True)
class MPSOResult:
    """One MPSO run; index 0 of every history is the state after initialisation.

    best_position : (d,) float array, the global best at the end (see ``all_equal``)
    best_fitness : float, its fitness
    gbest_history : (T+1, d) float array, global best after each step
    best_fitness_history : (T+1,) float array, its fitness (non-increasing)
    positions : (T+1, S, d) float array, every particle's position
    fitness : (T+1, S) float array, fitness at those positions
    n_evaluations : int, S * (T + 1)
    on_bound : bool, ``best_position`` lies within ``ON_BOUND_RTOL * (hi_j - lo_j)`` of a bound in some dimension j
    all_equal : bool, every evaluated fitness was identical; ``best_position`` is then the first global
        best (``gbest_history[0]``), since the ``<=`` rule would otherwise let it wander
    """

    best_position: np.ndarray
    best_fitness: float
    gbest_history: np.ndarray
    best_fitness_history: np.ndarray
    positions: np.ndarray
    fitness: np.ndarray
    n_evaluations: int
    on_bound: bool
    all_equal: bool


def inertia_schedule(params: MPSOParams) -> np.ndarray:
    """Inertia of each update, ``w_t = w_max - (w_max - w_min) * t / T`` for t = 0..T-1; (T,) float array."""
    T = params.iterations
    return params.w_max - (params.w_max - params.w_min) * np.arange(T) / T


def _evaluate(fitness: Callable, X: np.ndarray, vectorized: bool) -> np.ndarray:
    """Fitness of each row of ``X`` (S, d) as an (S,) float array; non-finite values raise.

    Rows equal bit for bit are evaluated once (the fitness is a function of the position): particles pinned at a
    bound share its exact value (``make bench``'s class budget: 3643 of 5100 evaluations left; SHREC'11's alien
    class 2741, its global objectives all 5100). The distinct rows keep their order of first appearance, so a call
    without repeats is the call itself.
    """
    keys = np.ascontiguousarray(X).view(np.dtype((np.void, X.dtype.itemsize * X.shape[1])))[:, 0]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    order = np.argsort(first)
    distinct = X[first[order]]
    if vectorized:
        f = np.asarray(fitness(distinct.copy()), dtype=float)
        if f.shape != (len(distinct),):
            raise ParameterError(f"fitness: expected shape ({len(distinct)},) from a vectorized call, got {f.shape}")
    else:
        values = []
        for x in distinct:
            val = fitness(x.copy())
            if np.ndim(val) != 0:
                raise ParameterError(f"fitness: expected a scalar, got shape {np.shape(val)}")
            values.append(float(val))
        f = np.array(values, dtype=float)
    bad = ~np.isfinite(f)
    if bad.any():
        i = int(np.argmax(bad))
        raise NumericalError(f"fitness: got {f[i]} at position {distinct[i].tolist()}")
    slot = np.empty(len(order), dtype=np.intp)
    slot[order] = np.arange(len(order))
    return f[slot[inverse.reshape(-1)]]


def mpso(
    fitness: Callable,
    params: MPSOParams = MPSOParams(),
    dim: int = 1,
    seed: int | np.random.Generator = 0,
    vectorized: bool = False,
) -> MPSOResult:
    """Minimise ``fitness`` over the box ``params.box(dim)`` with the modified PSO.

    Each update: ``v = w_t v + c1 r1 (p - x) + c2 r2 (g - x)`` with r1, r2 ~ U(0, 1) per particle and
    dimension, v clamped to [-vmax_j, vmax_j], ``x += v``, x clipped to the bounds (a clipped component's
    velocity is set to 0). The same arithmetic in every dimension: a 1-D search gives the paper's case bit
    for bit, whether its bounds are given as floats or as 1-tuples.

    Parameters
    ----------
    fitness : callable
        ``fitness(x)`` with x a (d,) float array returns a float; with ``vectorized=True`` it takes an
        (m, d) array and returns an (m,) array. It receives copies, so it may modify them. Positions equal bit for
        bit are evaluated once a step (m <= S): the fitness must be a function of the position alone.
    params : MPSOParams
    dim : int >= 1, dimension d of the search space
    seed : int or numpy.random.Generator
        Draw order: initial positions (S, d), initial velocities (S, d), then r1, r2 per update.
    vectorized : bool

    Returns
    -------
    MPSOResult

    Raises
    ------
    NumericalError
        When the fitness is NaN or infinite somewhere (the message names the position).
    """
    return mpso_runs(fitness, params, [seed], dim=dim, vectorized=vectorized)[0]


def mpso_runs(
    fitness: Callable,
    params: MPSOParams = MPSOParams(),
    seeds: Iterable[int | np.random.Generator] = range(10),
    dim: int = 1,
    vectorized: bool = False,
    on_step: Callable[[int], None] | None = None,
) -> list[MPSOResult]:
    """One :func:`mpso` run per seed, the R runs advancing in lockstep: (R, S, d) positions per step.

    With ``vectorized=True`` each step makes one fitness call on the distinct rows of the (R * S, d) positions of
    all runs (run r's particles are rows ``r * S .. r * S + S - 1``, repeats dropped), so a fitness that streams
    per-shape data reads it once per step for all runs. Every run keeps its own generator and the update arithmetic
    is elementwise, so each run's trace is bit-identical to running it alone whenever the fitness of a row does not
    depend on the other rows it is evaluated with (tests).

    ``on_step(t)`` is called after step t's evaluations (t = 0 for the initial swarm, then 1..T): progress.

    Returns
    -------
    list of MPSOResult, in the order of ``seeds``
    """
    if not isinstance(params, MPSOParams):
        raise ParameterError(f"params: expected MPSOParams, got {type(params).__name__}")
    check_int("dim", dim, 1)
    rngs = [np.random.default_rng(s) for s in seeds]
    if not rngs:
        raise ParameterError("seeds: expected at least one seed, got none")
    R, S, T, d = len(rngs), params.swarm_size, params.iterations, int(dim)
    lo, hi = params.box(d)
    vmax = params.vmax(d)
    runs = np.arange(R)

    def evaluate(x: np.ndarray, t: int) -> np.ndarray:
        f = _evaluate(fitness, x.reshape(R * S, d), vectorized).reshape(R, S)
        if on_step is not None:
            on_step(t)
        return f

    positions = np.empty((T + 1, R, S, d))
    fit = np.empty((T + 1, R, S))
    gbest_hist = np.empty((T + 1, R, d))
    gbest_fit = np.empty((T + 1, R))

    x = np.stack([lo + (hi - lo) * rng.random((S, d)) for rng in rngs])
    v = np.stack([rng.uniform(-vmax, vmax, (S, d)) for rng in rngs])
    f = evaluate(x, 0)
    pbest, pbest_f = x.copy(), f.copy()
    g = np.argmin(pbest_f, axis=1)
    positions[0], fit[0], gbest_hist[0], gbest_fit[0] = x, f, pbest[runs, g], pbest_f[runs, g]

    for t, w in enumerate(inertia_schedule(params), start=1):
        r1, r2 = np.empty((R, S, d)), np.empty((R, S, d))
        for r, rng in enumerate(rngs):
            r1[r] = rng.random((S, d))
            r2[r] = rng.random((S, d))
        v = w * v + params.c1 * r1 * (pbest - x) + params.c2 * r2 * (pbest[runs, g][:, None, :] - x)
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        hit = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        # A particle pinned at a bound would otherwise keep pushing outwards with its old momentum.
        v[hit] = 0.0
        f = evaluate(x, t)
        better = f <= pbest_f
        pbest[better], pbest_f[better] = x[better], f[better]
        g = np.argmin(pbest_f, axis=1)
        positions[t], fit[t], gbest_hist[t], gbest_fit[t] = x, f, pbest[runs, g], pbest_f[runs, g]

    return [_result(positions[:, r], fit[:, r], gbest_hist[:, r], gbest_fit[:, r], lo, hi) for r in range(R)]


def _result(positions, fit, gbest_hist, gbest_fit, lo, hi) -> MPSOResult:
    T, S = fit.shape[0] - 1, fit.shape[1]
    all_equal = bool(np.all(fit == fit[0, 0]))
    k = 0 if all_equal else T
    best = gbest_hist[k].copy()
    tol = ON_BOUND_RTOL * (hi - lo)
    on_bound = bool(np.any((best - lo <= tol) | (hi - best <= tol)))
    return MPSOResult(
        best_position=best,
        best_fitness=float(gbest_fit[k]),
        gbest_history=np.ascontiguousarray(gbest_hist),
        best_fitness_history=np.ascontiguousarray(gbest_fit),
        positions=np.ascontiguousarray(positions),
        fitness=np.ascontiguousarray(fit),
        n_evaluations=S * (T + 1),
        on_bound=on_bound,
        all_equal=all_equal,
    )


def summarize_runs(results: list[MPSOResult]) -> dict:
    """Mean and population standard deviation (ddof = 0) over R runs of the best position and fitness.

    Returns
    -------
    dict with keys
        ``n_runs`` int; ``mean_position``, ``std_position`` (d,) float arrays (the paper's "mean alpha"
        is ``mean_position[0]``); ``mean_fitness``, ``std_fitness`` floats; ``best_positions`` (R, d)
        and ``best_fitness`` (R,) float arrays, per run; ``on_bound``, ``all_equal`` (R,) bool arrays.
    """
    results = list(results)
    if not results:
        raise ParameterError("results: expected at least one MPSOResult, got none")
    P = np.stack([r.best_position for r in results])
    F = np.array([r.best_fitness for r in results], dtype=float)
    return {
        "n_runs": len(results),
        "mean_position": P.mean(axis=0),
        "std_position": P.std(axis=0),
        "mean_fitness": float(F.mean()),
        "std_fitness": float(F.std()),
        "best_positions": P,
        "best_fitness": F,
        "on_bound": np.array([r.on_bound for r in results], dtype=bool),
        "all_equal": np.array([r.all_equal for r in results], dtype=bool),
    }
