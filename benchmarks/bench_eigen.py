"""Benchmark: reference ARPACK solver vs owks_cli.eigen_fast.fast_solver on one core.

Each size runs in its own subprocess (BLAS limited to one thread by environment and threadpoolctl), fast
solver first, then the reference, in the same process. Peak memory is the child's ``ru_maxrss``: read
after the fast solver (mesh + fast) and again after the reference (the max of both), so the second value
only differs when the reference needed more.

Usage::

    .venv/bin/python benchmarks/bench_eigen.py                 # 9k, tosca20k (if data), 40k; 100k fast only
    .venv/bin/python benchmarks/bench_eigen.py --sizes 100k --ref-100k
    .venv/bin/python benchmarks/bench_eigen.py --quick         # CI smoke run, seconds
    .venv/bin/python benchmarks/bench_eigen.py --backend superlu   # fast solver without scikit-sparse
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOSCA = ROOT.parent / "shared" / "data" / "tosca_5k"
#: name -> geodesic frequency f of a bumpy icosahedral sphere with 10 f^2 + 2 vertices, or "tosca"
SIZES = {"quick": 12, "9k": 31, "tosca20k": "tosca", "40k": 63, "100k": 100}
SINGLE = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def geodesic_sphere(freq: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron with each face split into freq^2 triangles, projected to the sphere, radially bumped."""
    import igl

    V0, F0 = igl.icosahedron()
    V0, F0 = np.asarray(V0, float), np.asarray(F0, np.int64)
    ij = [(i, j) for i in range(freq + 1) for j in range(freq + 1 - i)]
    index = {p: t for t, p in enumerate(ij)}
    tri = []
    for i in range(freq):
        for j in range(freq - i):
            tri.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if j < freq - i - 1:
                tri.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    tri, IJ = np.array(tri), np.array(ij, float) / freq
    P = np.concatenate([V0[a] + IJ[:, :1] * (V0[b] - V0[a]) + IJ[:, 1:] * (V0[c] - V0[a]) for a, b, c in F0])
    Fa = np.concatenate([tri + t * len(ij) for t in range(len(F0))])
    # Shared edge points are computed once per face: merge them by rounded position.
    _, first, inv = np.unique(np.round(P * 1e7).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    V, F = P[first], inv.ravel()[Fa]
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    x, y, z = V.T
    r = 1 + 0.08 * np.sin(5 * x) * np.cos(4 * y) + 0.05 * np.sin(7 * z + 1.0) + 0.03 * np.cos(9 * x * y)
    return V * r[:, None], F


def tosca_mesh() -> tuple[np.ndarray, np.ndarray]:
    """The first TOSCA mesh, loop-subdivided once (~20k vertices)."""
    import igl

    V, F = igl.read_triangle_mesh(str(sorted(TOSCA.glob("*.off"))[0]))
    return igl.loop(np.asarray(V, float), np.asarray(F, np.int64))


def child(name: str, k: int, repeat: int, with_ref: bool, backend: str) -> dict:
    """Run in the subprocess: build the mesh, time both solvers, return the row as a dict."""
    from threadpoolctl import threadpool_limits

    from owks_cli.eigen import canonicalize, quality, reference_solver
    import owks_cli.eigen_fast as ef
    from owks_cli.laplacian import cotangent_laplacian, normalize_unit_area

    V, F = tosca_mesh() if SIZES[name] == "tosca" else geodesic_sphere(SIZES[name])
    V, _, _ = normalize_unit_area(np.asarray(V, float), np.asarray(F, np.int64))
    L, mass = cotangent_laplacian(V, np.asarray(F, np.int64))
    if backend != "auto":
        ef.BACKEND = backend
    row = {"size": name, "n": L.shape[0], "k": k, "backend": ef.BACKEND}
    with threadpool_limits(1):
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            ev, U = ef.fast_solver(L, mass, k)
            times.append(time.perf_counter() - t)
        row["t_fast"] = float(np.median(times))
        ev, U = canonicalize(ev, U)
        row["res_fast"], row["ortho_fast"] = quality(L, mass, ev, U)
        row["rss_fast_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        if with_ref:
            times = []
            for _ in range(repeat):
                t = time.perf_counter()
                er, Ur = reference_solver(L, mass, k)
                times.append(time.perf_counter() - t)
            row["t_ref"] = float(np.median(times))
            er, Ur = canonicalize(er, Ur)
            row["res_ref"], _ = quality(L, mass, er, Ur)
            row["max_rel_err"] = float(np.max(np.abs(ev - er) / np.maximum(np.abs(er), 1.0)))
            row["rss_after_ref_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", choices=[s for s in SIZES if s != "quick"],
                    default=["9k", "tosca20k", "40k", "100k"])
    ap.add_argument("--repeat", type=int, default=None, help="runs per solver (default 3, 1 for 100k)")
    ap.add_argument("-k", type=int, default=300)
    ap.add_argument("--ref-100k", action="store_true", help="also time the reference at 100k (minutes)")
    ap.add_argument("--quick", action="store_true", help="one ~1.4k-vertex mesh, k=100, one repeat")
    ap.add_argument("--backend", choices=["auto", "superlu"], default="auto",
                    help="fast solver's factorisation: auto (CHOLMOD when scikit-sparse imports) or superlu")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        name, k, repeat, with_ref, backend = a.child.split(",")
        print(json.dumps(child(name, int(k), int(repeat), with_ref == "1", backend)))
        return
    sizes, k = (["quick"], 100) if a.quick else (a.sizes, a.k)
    if "tosca20k" in sizes and not TOSCA.is_dir():
        sizes = [s for s in sizes if s != "tosca20k"]
    env = {**os.environ, **SINGLE, "PYTHONPATH": str(ROOT)}
    cols = ["size", "n", "backend", "t_ref", "t_fast", "ratio", "max_rel_err", "res_fast", "res_ref", "rss_fast_MiB",
            "rss_after_ref_MiB"]
    print(" ".join(f"{c:>13}" for c in cols), flush=True)
    for name in sizes:
        repeat = a.repeat or (1 if name in ("100k", "quick") else 3)
        with_ref = name != "100k" or a.ref_100k
        out = subprocess.run([sys.executable, __file__, "--child", f"{name},{k},{repeat},{int(with_ref)},{a.backend}"],
                             env=env, capture_output=True, text=True)
        if out.returncode:
            print(f"{name}: child failed\n{out.stderr}", flush=True)
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        if "t_ref" in row:
            row["ratio"] = row["t_ref"] / row["t_fast"]
        print(" ".join(_fmt(row.get(c)) for c in cols), flush=True)


def _fmt(v) -> str:
    if v is None:
        return f"{'-':>13}"
    if isinstance(v, float):
        return f"{v:13.3g}" if abs(v) < 1e4 else f"{v:13.0f}"
    return f"{v!s:>13}"


if __name__ == "__main__":
    main()
