"""``make bench``: stage timings and the optimizer's hot path against plain reference implementations.

Prints medians and ratios measured in this run, on one BLAS thread:
- stages of one mesh (read+validate, Laplacian, eigenpairs with the reference solver, describe) on TOSCA
  meshes when ../shared/data/tosca_5k exists, else on generated shapes;
- OWKS for a new alpha: the single-energy path (one (n, K) @ (K,) product) against building the full
  n x M WKS matrix and taking its first column, at about 9.4k vertices;
- histograms of rows (the fitness's inner loop, 100 particles x ~9.4k float32 values): the compiled loop of
  ``owks_cli/core/binning.py`` against numpy's passes (scale, clip, truncate, one weighted bincount a row);
- one MPSO class budget (24 shapes at ~9.4k vertices, 10 particles x 50 iterations x 10 runs): the R runs in
  lockstep and one at a time on the rank-r OWKS bases, the lockstep on the full phi^2 product, against evaluating
  particles one at a time through the full product (timed on a fraction, extrapolated).
The eigensolver comparison lives in benchmarks/bench_eigen.py (``make bench`` runs both).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
TOSCA = ROOT.parent / "shared" / "data" / "tosca_5k"

from owks_cli.config import Config  # noqa: E402
from owks_cli.core.histogram import row_histograms  # noqa: E402
from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area  # noqa: E402
from owks_cli.core.mesh.validate import clean_mesh  # noqa: E402
from owks_cli.core.optimize.fitness import ClassFitness  # noqa: E402
from owks_cli.core.optimize.mpso import MPSOParams, mpso, mpso_runs  # noqa: E402
from owks_cli.core.signatures.owks_basis import OwksBasis  # noqa: E402
from owks_cli.core.signatures.wks import Spectrum  # noqa: E402
from owks_cli.core.spectral.eigen import eigenpairs  # noqa: E402
from owks_cli.io.mesh_io import read_mesh  # noqa: E402
from owks_cli.stages.describe import describe_params, signatures  # noqa: E402


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def stage_table(files: list[Path], k: int) -> None:
    print(f"\n## stages per mesh (k = {k}, reference solver, median over {len(files)} meshes)")
    rows = {"read+validate": [], "laplacian": [], "eigen": [], "describe": []}
    cfg = Config()
    for f in files:
        t0 = time.perf_counter()
        V, polys = read_mesh(f)
        mesh = clean_mesh(f, V, polys)
        t1 = time.perf_counter()
        Vn, _, scale = normalize_unit_area(mesh.V, mesh.F)
        L, m = cotangent_laplacian(Vn, mesh.F)
        t2 = time.perf_counter()
        res = eigenpairs(L, m, k=k)
        t3 = time.perf_counter()
        signatures({"evals": res.evals, "evecs": res.evecs, "mass": m, "F": mesh.F, "area": scale ** -2},
                   describe_params(cfg, 7.0))
        t4 = time.perf_counter()
        for name, dt in zip(rows, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            rows[name].append(dt)
    n = len(read_mesh(files[0])[0])
    print(f"| stage | median s (n ~ {n}) |\n|---|---|")
    for name, ts in rows.items():
        print(f"| {name} | {statistics.median(ts):.3f} |")


def bumpy_sphere(freq: int):
    from bench_eigen import geodesic_sphere

    return geodesic_sphere(freq)


def basis_of(V, F, k: int) -> Spectrum:
    Vn, _, _ = normalize_unit_area(V, F)
    L, m = cotangent_laplacian(Vn, F)
    r = eigenpairs(L, m, k=k)
    return Spectrum.from_eigen(r.evals, r.evecs, m)


def hot_path(basis: Spectrum, repeat: int) -> None:
    n, K = basis.phi2.shape
    print(f"\n## OWKS for a new alpha (n = {n}, K = {K}, M = 100, median of {repeat})")
    t_single = median_time(lambda: basis.owks(np.array([9.0])), repeat)
    t_full = median_time(lambda: basis.multiscale(9.0)[:, 0], max(3, repeat // 10))
    np.testing.assert_allclose(basis.owks(np.array([9.0]))[:, 0],
                               basis.multiscale(9.0)[:, 0], rtol=1e-10)
    print("| path | ms | ratio |\n|---|---|---|")
    print(f"| full n x M matrix, column 0 (reference) | {t_full * 1e3:.2f} | 1.0 |")
    print(f"| single energy (owks) | {t_single * 1e3:.3f} | {t_full / t_single:.0f}x faster |")


def numpy_row_histograms(values, weights, bins, lo, hi):
    """The plain reference of :func:`row_histograms`: numpy's passes, one weighted bincount a row."""
    x = np.subtract(values, lo[:, None], dtype=np.float64) * (bins / (hi - lo))[:, None]
    idx = np.clip(x, 0, bins - 1).astype(np.intp)
    counts = np.array([np.bincount(r, weights=weights, minlength=bins) for r in idx])
    return counts / counts.sum(axis=1, keepdims=True)


def histogram_rows(basis: Spectrum, repeat: int) -> None:
    fitted = OwksBasis.from_spectrum(basis, (1.0, 30.0))
    rows = fitted.owks_rows(np.geomspace(1.0, 30.0, 100))
    S, n = rows.shape
    lo, hi = np.zeros(S), np.quantile(rows, 0.99, axis=1)
    args = (rows, basis.mass, 10, lo, hi)
    np.testing.assert_array_equal(row_histograms(*args), numpy_row_histograms(*args))  # compiles, and checks
    t_numpy = median_time(lambda: numpy_row_histograms(*args), repeat)
    t_loop = median_time(lambda: row_histograms(*args), repeat)
    print(f"\n## histograms of rows ({S} OWKS rows x n = {n} float32, 10 bins, area weights, median of {repeat})")
    print("| path | ms | ratio |\n|---|---|---|")
    print(f"| numpy: scale, clip, truncate, weighted bincount a row (reference) | {t_numpy * 1e3:.2f} | 1.0 |")
    print(f"| compiled loop (row_histograms), the same counts bit for bit | {t_loop * 1e3:.2f} | "
          f"{t_numpy / t_loop:.1f}x faster |")


class FullProduct:
    """The plain reference of :meth:`OwksBasis.owks_rows`: the whole float32 (n, K) phi^2 times the weights."""

    def __init__(self, spectrum: Spectrum):
        self.spectrum, self.n, self.mass = spectrum, spectrum.phi2.shape[0], spectrum.mass

    def owks_rows(self, alphas):
        return np.ascontiguousarray(self.spectrum.owks(alphas).T)


def mpso_budget(basis64: Spectrum, shapes: int, runs: int) -> None:
    rng = np.random.default_rng(0)
    # The optimizer's own precision (owks_cli/stages/optimize.py): float32 phi^2, then its rank-r basis.
    basis = Spectrum(basis64.phi2.astype(np.float32), basis64.log_E, basis64.energies, basis64.delta, basis64.mass)
    t0 = time.perf_counter()
    fitted = OwksBasis.from_spectrum(basis, (1.0, 30.0))
    fit_s = time.perf_counter() - t0
    spectra, bases = [basis], [fitted]
    for _ in range(shapes - 1):  # same cost as distinct shapes: permuted vertices
        p = rng.permutation(basis.phi2.shape[0])
        spectra.append(dataclasses.replace(basis, phi2=basis.phi2[p], mass=basis.mass[p]))
        bases.append(dataclasses.replace(fitted, Bt=np.ascontiguousarray(fitted.Bt[:, p]), mass=basis.mass[p]))
    f, f_full = ClassFitness(bases), ClassFitness([FullProduct(s) for s in spectra])
    params = MPSOParams()

    def timed(fn):
        t0 = time.perf_counter()
        out = fn()
        return out, (time.perf_counter() - t0) * 10 / runs

    full, t_full = timed(lambda: mpso_runs(f_full, params, seeds=range(runs), vectorized=True))
    lockstep, together = timed(lambda: mpso_runs(f, params, seeds=range(runs), vectorized=True))
    alone, separate = timed(lambda: [mpso(f, params, seed=s, vectorized=True) for s in range(runs)])
    # Reference: particles one at a time through the full product, timed on one iteration's worth of evaluations.
    X = rng.uniform(1, 30, size=(params.swarm_size, 1))
    t0 = time.perf_counter()
    for x in X:
        f_full(x[None, :])
    single = (time.perf_counter() - t0) * (params.iterations + 1) * 10
    same = sum(np.array_equal(a.positions, b.positions) for a, b in zip(lockstep, alone))
    same_full = sum(np.array_equal(a.positions, b.positions) for a, b in zip(lockstep, full))
    gap = max(abs(a.best_position[0] - b.best_position[0]) for a, b in zip(lockstep, full))
    n, K = basis.phi2.shape
    print(f"\n## one MPSO class budget ({shapes} shapes x n = {n}, 10 particles x 50 iterations x 10 runs, one core)")
    print("| fitness evaluation | s (10 runs) | ratio |\n|---|---|---|")
    print(f"| one particle at a time, full phi^2 product (reference, extrapolated from one iteration) | {single:.1f} | "
          "1.0 |")
    print(f"| lockstep, full (n, {K}) phi^2 product | {t_full:.1f} | {single / t_full:.1f}x faster |")
    print(f"| rank-{fitted.rank} basis, one run at a time ({runs} runs, scaled to 10) | {separate:.1f} | "
          f"{single / separate:.1f}x faster |")
    print(f"| rank-{fitted.rank} basis, lockstep: the runs' swarms in one call per step ({runs} runs, scaled to 10) | "
          f"{together:.1f} | {single / together:.1f}x faster ({t_full / together:.1f}x the full product's) |")
    print(f"(fitting the basis: {fit_s * 1e3:.0f} ms a shape; lockstep traces identical to the lone runs' in {same} of "
          f"{runs}, to the full product's in {same_full} of {runs}, best alphas within {gap:.2e})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    args = ap.parse_args()
    with threadpool_limits(limits=1):
        files = sorted(TOSCA.glob("*.off"))[:: 20] if TOSCA.is_dir() else []
        k = 50 if args.quick else 300
        if files:
            stage_table(files[:2] if args.quick else files, k)
        else:
            print("\n(../shared/data/tosca_5k absent: stage table skipped)")
        V, F = bumpy_sphere(12 if args.quick else 31)
        basis = basis_of(V, F, k)
        hot_path(basis, 20 if args.quick else 200)
        histogram_rows(basis, 5 if args.quick else 50)
        mpso_budget(basis, 4 if args.quick else 24, 2 if args.quick else 10)


if __name__ == "__main__":
    main()
