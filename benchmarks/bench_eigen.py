"""Benchmark: reference ARPACK solver vs owks_cli.core.spectral.eigen_fast.fast_solver on one core, in several vertex
orders.

Each mesh and vertex order runs in its own subprocess (BLAS limited to one thread by environment and
threadpoolctl) with the memory settings of owks's own processes (owks_cli.parallel.tune_memory: malloc keeps
freed blocks, numpy advises no huge pages), the fast solver and the reference alternately in the same process,
``--repeat`` times; the ratio is the median of each side-by-side pair's. Vertex
orders: ``subdivision`` (as the mesh is built: face patch by face patch for the geodesic spheres, loop
subdivision's for the icospheres and TOSCA; SuperLU's MMD ordering took 41 s per factor on ``ico41k`` in it),
``sorted-x`` (by the x coordinate) and ``random`` (a seeded permutation). Peak memory is the child's
``ru_maxrss``: read after the first fast solve (mesh + fast) and again at the end (the max of both), so the
second value only differs when the reference needed more.

``--throughput`` instead solves 4 meshes with the fast solver in one worker, then 2 + 2 in two concurrent
workers (one BLAS thread each), and prints meshes per second and the ratio (memory bandwidth is shared); the two
alternate ``--repeat`` rounds (default 5) in the same processes, and the ratio is the median of the rounds'. One
round at a time drifted with the VM's stretches: the same 4 solves took 3.0 s, 4.3 s and 6.7 s within 15 minutes.

Usage::

    .venv/bin/python benchmarks/bench_eigen.py                 # all sizes and orders; 100k fast only
    .venv/bin/python benchmarks/bench_eigen.py --sizes 100k --orders random --ref-100k
    .venv/bin/python benchmarks/bench_eigen.py --quick         # CI smoke run, seconds
    .venv/bin/python benchmarks/bench_eigen.py --backend superlu   # fast solver without scikit-sparse
    .venv/bin/python benchmarks/bench_eigen.py --throughput --sizes 9k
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
#: name -> ("geodesic", f): bumpy geodesic sphere with 10 f^2 + 2 vertices; ("ico", l): bumpy icosphere loop-
#: subdivided l times (10 4^l + 2 vertices); ("tosca", 1): the first TOSCA mesh loop-subdivided once
SIZES = {"quick": ("geodesic", 12), "9k": ("geodesic", 31), "ico10k": ("ico", 5), "tosca20k": ("tosca", 1),
         "40k": ("geodesic", 63), "ico41k": ("ico", 6), "100k": ("geodesic", 100)}
ORDERS = ("subdivision", "sorted-x", "random")
SINGLE = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _bumped(V: np.ndarray) -> np.ndarray:
    """Projected to the unit sphere, then radially bumped (no symmetry left: simple eigenvalues)."""
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    x, y, z = V.T
    r = 1 + 0.08 * np.sin(5 * x) * np.cos(4 * y) + 0.05 * np.sin(7 * z + 1.0) + 0.03 * np.cos(9 * x * y)
    return V * r[:, None]


def geodesic_sphere(freq: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron with each face split into freq^2 triangles, projected to the sphere, radially bumped.

    Vertices come face patch by face patch, in the order they are first generated.
    """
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
    # Shared edge points are computed once per face: merge them by rounded position, in first-seen order.
    _, first, inv = np.unique(np.round(P * 1e7).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    seen = np.argsort(first)
    rank = np.empty_like(seen)
    rank[seen] = np.arange(len(seen))
    return _bumped(P[first[seen]]), rank[inv.ravel()][Fa]


def icosphere(levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron loop-subdivided ``levels`` times (new vertices after old ones), radially bumped."""
    import igl

    V, F = igl.icosahedron()
    V, F = np.asarray(V, float), np.asarray(F, np.int64)
    for _ in range(levels):
        V, F = igl.loop(V, F)
    return _bumped(np.asarray(V, float)), np.asarray(F, np.int64)


def tosca_mesh() -> tuple[np.ndarray, np.ndarray]:
    """The first TOSCA mesh, loop-subdivided once (~20k vertices)."""
    import igl

    V, F = igl.read_triangle_mesh(str(sorted(TOSCA.glob("*.off"))[0]))
    return igl.loop(np.asarray(V, float), np.asarray(F, np.int64))


def mesh(name: str, order: str) -> tuple[np.ndarray, np.ndarray]:
    """The named mesh with its vertices in the named order."""
    kind, param = SIZES[name]
    V, F = {"geodesic": geodesic_sphere, "ico": icosphere, "tosca": lambda _: tosca_mesh()}[kind](param)
    V, F = np.asarray(V, float), np.asarray(F, np.int64)
    perm = {"subdivision": np.arange(len(V)), "sorted-x": np.argsort(V[:, 0], kind="stable"),
            "random": np.random.default_rng(0).permutation(len(V))}[order]
    new = np.empty_like(perm)
    new[perm] = np.arange(len(perm))
    return V[perm], new[F]


def operator(name: str, order: str):
    """Cotangent Laplacian and lumped mass of the unit-area mesh."""
    from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area

    V, F = mesh(name, order)
    V, _, _ = normalize_unit_area(V, F)
    return cotangent_laplacian(V, F)


def child(name: str, order: str, k: int, repeat: int, with_ref: bool, backend: str) -> dict:
    """Run in the subprocess: build the mesh, time both solvers, return the row as a dict."""
    from threadpoolctl import threadpool_limits

    import owks_cli.core.spectral.eigen_fast as ef
    from owks_cli.core.spectral.checks import quality
    from owks_cli.core.spectral.eigen import canonicalize, reference_solver
    from owks_cli.parallel import tune_memory

    tune_memory()
    L, mass = operator(name, order)
    if backend != "auto":
        ef.BACKEND = backend
    row = {"size": name, "order": order, "n": L.shape[0], "k": k, "backend": ef.BACKEND}
    with threadpool_limits(1):
        # Alternately, so that both solvers see the same stretches of the machine: a VM's speed can move by a
        # third within a minute (measured: a one-core dgemm at 32 then 44 GFlop/s, back and forth).
        t_fast, t_ref = [], []
        for _ in range(repeat):
            t = time.perf_counter()
            ev, U = ef.fast_solver(L, mass, k)
            t_fast.append(time.perf_counter() - t)
            if "rss_fast_MiB" not in row:
                row["rss_fast_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            if with_ref:
                t = time.perf_counter()
                er, Ur = reference_solver(L, mass, k)
                t_ref.append(time.perf_counter() - t)
        row["t_fast"] = float(np.median(t_fast))
        ev, U = canonicalize(ev, U)
        row["res_fast"], row["ortho_fast"] = quality(L, mass, ev, U)
        if with_ref:
            row["t_ref"] = float(np.median(t_ref))
            row["ratio"] = float(np.median(np.array(t_ref) / np.array(t_fast)))  # each pair side by side
            er, Ur = canonicalize(er, Ur)
            row["res_ref"], _ = quality(L, mass, er, Ur)
            row["max_rel_err"] = float(np.max(np.abs(ev - er) / np.maximum(np.abs(er), 1.0)))
            row["rss_after_ref_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def worker(name: str, orders: list[str], k: int) -> None:
    """Run in a throughput subprocess: build the meshes and solve the first (numba's kernels loaded, the heap grown:
    ~1.4 s more in a first round), say "ready"; then, for each line read, solve them all and print the time, until
    stdin closes."""
    from threadpoolctl import threadpool_limits

    import owks_cli.core.spectral.eigen_fast as ef
    from owks_cli.parallel import tune_memory

    tune_memory()
    problems = [operator(name, order) for order in orders]
    with threadpool_limits(1):
        ef.fast_solver(*problems[0], k)
        print("ready", flush=True)
        for _ in sys.stdin:
            t = time.perf_counter()
            for L, mass in problems:
                ef.fast_solver(L, mass, k)
            print(json.dumps({"seconds": time.perf_counter() - t}), flush=True)


def throughput(name: str, k: int, env: dict, rounds: int) -> None:
    """Meshes per second of 4 solves in one worker and of 2 + 2 in two concurrent workers, alternately ``rounds``
    times (the same processes throughout, meshes built once), each round's ratio, and their median."""
    orders = ["subdivision", "sorted-x", "random", "subdivision"]
    # One process for the lone worker, two for the pair: all started before the first round.
    groups = {workers: [subprocess.Popen([sys.executable, __file__, "--worker",
                                          f"{name},{k}," + "+".join(orders[w::workers])],
                                         env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                        for w in range(workers)] for workers in (1, 2)}
    for p in groups[1] + groups[2]:
        assert p.stdout.readline().strip() == "ready"
    ratios = []
    for r in range(rounds):
        rates = {}
        for workers, procs in groups.items():
            for p in procs:  # start the solves together
                p.stdin.write("go\n")
                p.stdin.flush()
            each = [json.loads(p.stdout.readline())["seconds"] for p in procs]
            rates[workers] = len(orders) / max(each)
            print(f"{name} k={k} round {r + 1}: {workers} worker(s), {len(orders)} meshes in {max(each):.2f} s "
                  f"(each worker: {', '.join(f'{t:.2f}' for t in each)} s): {rates[workers]:.3f} meshes/s",
                  flush=True)
        ratios.append(rates[2] / rates[1])
    for p in groups[1] + groups[2]:
        p.communicate()
    print(f"throughput 2 workers / 1 worker: {np.median(ratios):.2f}x, the median of {rounds} alternated rounds "
          f"({', '.join(f'{x:.2f}' for x in ratios)})", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", choices=[s for s in SIZES if s != "quick"],
                    default=["9k", "ico10k", "tosca20k", "40k", "ico41k", "100k"])
    ap.add_argument("--orders", nargs="+", choices=ORDERS, default=list(ORDERS))
    ap.add_argument("--repeat", type=int, default=None,
                    help="runs per solver, alternated (default 3 for 9k and ico10k, else 1); with --throughput, "
                         "rounds of one and two workers, alternated (default 5)")
    ap.add_argument("-k", type=int, default=300)
    ap.add_argument("--ref-100k", action="store_true", help="also time the reference at 100k (minutes)")
    ap.add_argument("--quick", action="store_true", help="one ~1.4k-vertex mesh, k=100, one repeat")
    ap.add_argument("--backend", choices=["auto", "superlu"], default="auto",
                    help="fast solver's factorisation: auto (CHOLMOD when scikit-sparse imports) or superlu")
    ap.add_argument("--throughput", action="store_true", help="1 vs 2 concurrent workers, fast solver only")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        name, order, k, repeat, with_ref, backend = a.child.split(",")
        print(json.dumps(child(name, order, int(k), int(repeat), with_ref == "1", backend)))
        return
    if a.worker:
        name, k, orders = a.worker.split(",")
        worker(name, orders.split("+"), int(k))
        return
    sizes, k = (["quick"], 100) if a.quick else (a.sizes, a.k)
    if "tosca20k" in sizes and not TOSCA.is_dir():
        sizes = [s for s in sizes if s != "tosca20k"]
    env = {**os.environ, **SINGLE, "PYTHONPATH": str(ROOT)}
    if a.throughput:
        for name in sizes:
            throughput(name, k, env, a.repeat or 5)
        return
    cols = ["size", "order", "n", "backend", "t_ref", "t_fast", "ratio", "max_rel_err", "res_fast", "res_ref",
            "rss_fast_MiB", "rss_after_ref_MiB"]
    print(" ".join(f"{c:>13}" for c in cols), flush=True)
    for name in sizes:
        with_ref = name != "100k" or a.ref_100k
        repeat = a.repeat or (3 if name in ("9k", "ico10k") else 1)
        for order in a.orders:
            out = subprocess.run([sys.executable, __file__, "--child",
                                  f"{name},{order},{k},{repeat},{int(with_ref)},{a.backend}"],
                                 env=env, capture_output=True, text=True)
            if out.returncode:
                print(f"{name} {order}: child failed\n{out.stderr}", flush=True)
                continue
            row = json.loads(out.stdout.strip().splitlines()[-1])
            print(" ".join(_fmt(row.get(c)) for c in cols), flush=True)


def _fmt(v) -> str:
    if v is None:
        return f"{'-':>13}"
    if isinstance(v, float):
        return f"{v:13.3g}" if abs(v) < 1e4 else f"{v:13.0f}"
    return f"{v!s:>13}"


if __name__ == "__main__":
    main()
