"""What a user's process costs: `owks eigen` as a whole process beside the solver in a warm process and beside a
whole process of plain igl + scipy eigsh, at about 5k, 10k and 40k vertices (make bench).

Per mesh (generated shapes, marching cubes at growing resolution), one BLAS thread everywhere, ``--repeat`` rounds
(default 3) alternating the five, medians printed:

- ``owks cold``: `owks eigen MESH -w FRESH --k 300` (laplacian, eigenpairs, both artefacts written);
- ``owks no-op``: the same command again on the same work folder (everything fresh: decided from the keys);
- ``in-process``: ``eigenpairs(L, M, k=300, solver="auto")`` (what owks eigen runs) in this process, after one
  warm-up solve (imports and compiled code loaded), what a long-lived Python user pays;
- ``first solve``: the same solve, the first of a fresh process (its imports made and the operator built before the
  clock starts): what compiled code, caches and first-touch memory cost a process once;
- ``igl+eigsh``: a fresh ``python -c`` that reads the mesh with igl, builds ``-cotmatrix`` and the Voronoi mass
  and calls ``scipy.sparse.linalg.eigsh(L, 300, M, sigma=-1e-8)`` (what one would write without owks).

Ratios: igl+eigsh / owks cold (the goal: >= 3.5x at 10k), owks cold - in-process (the process's own cost) and first
solve / in-process (the goal: within 10 %).
Also ``owks --version`` and ``owks eigen --help``, best of 5.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sized_meshes import sized_meshes

OWKS = Path(sys.executable).parent / "owks"
ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
PLAIN = """
import sys, igl, numpy as np, scipy.sparse as sp
from scipy.sparse.linalg import eigsh
V, F = igl.read_triangle_mesh(sys.argv[1])
L = -igl.cotmatrix(V, F)
M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
vals, vecs = eigsh(L.tocsc(), 300, M.tocsc(), sigma=-1e-8)
print(vals[:3])
"""


def wall(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True, env=ENV)
    return time.perf_counter() - t0


_OPERATORS: dict[Path, tuple] = {}


def timed_solve(path: Path) -> float:
    """Seconds of one solve of ``path``'s operator (what owks eigen runs) in this process, one BLAS thread; the
    operator is built once a mesh."""
    from threadpoolctl import threadpool_limits

    from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
    from owks_cli.core.mesh.validate import clean_mesh
    from owks_cli.core.spectral.eigen import eigenpairs
    from owks_cli.io.mesh_io import read_mesh

    with threadpool_limits(limits=1):
        if path not in _OPERATORS:
            V, polygons = read_mesh(path)
            mesh = clean_mesh(path, V, polygons)
            _OPERATORS[path] = cotangent_laplacian(normalize_unit_area(mesh.V, mesh.F)[0], mesh.F)
        t0 = time.perf_counter()
        eigenpairs(*_OPERATORS[path], k=300, solver="auto")
        return time.perf_counter() - t0


def in_process(path: Path) -> float:
    """One solve of ``path``'s operator in this process; the first call for a mesh solves once more before, to warm
    up (imports, compiled code, the first factorisation)."""
    if path not in _OPERATORS:
        timed_solve(path)
    return timed_solve(path)


def first_solve(path: Path) -> float:
    """The first solve of a fresh process (its imports made, the operator built, nothing solved yet)."""
    out = subprocess.run([sys.executable, __file__, "--first-solve", str(path)], check=True, capture_output=True,
                         text=True, env=ENV)
    return float(out.stdout)


def best_of(args: list[str], n: int = 5) -> float:
    return min(wall(args) for _ in range(n))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3, help="alternated rounds (default 3)")
    parser.add_argument("--quick", action="store_true", help="one 1k mesh, one round (the tests' smoke run)")
    parser.add_argument("--first-solve", type=Path, help=argparse.SUPPRESS)  # first_solve's child process
    args = parser.parse_args()
    if args.first_solve:
        print(timed_solve(args.first_solve))
        return
    repeat = 1 if args.quick else args.repeat
    scratch = Path(tempfile.mkdtemp(prefix="owks-bench-process-"))
    print(f"owks --version {best_of([str(OWKS), '--version']):.3f} s, owks eigen --help "
          f"{best_of([str(OWKS), 'eigen', '--help']):.3f} s (best of 5)")
    print("vertices  owks cold  owks no-op  in-process  first solve  igl+eigsh  | igl+eigsh / owks cold  "
          "owks cold - in-process  first / in-process")
    meshes = sized_meshes(scratch / "meshes", (1000,) if args.quick else (5000, 10000, 40000), seed=3)
    for n, path in sorted(meshes.items()):
        times: dict[str, list[float]] = {"cold": [], "noop": [], "warm": [], "first": [], "plain": []}
        for r in range(repeat):
            work = scratch / f"w{n}-{r}"
            times["cold"].append(wall([str(OWKS), "eigen", str(path), "-w", str(work), "--k", "300"]))
            times["noop"].append(wall([str(OWKS), "eigen", str(path), "-w", str(work), "--k", "300"]))
            times["warm"].append(in_process(path))
            times["first"].append(first_solve(path))
            times["plain"].append(wall([sys.executable, "-c", PLAIN, str(path)]))
            shutil.rmtree(work)
        m = {k: float(np.median(v)) for k, v in times.items()}
        print(f"{n:>8}  {m['cold']:9.2f}  {m['noop']:10.2f}  {m['warm']:10.2f}  {m['first']:11.2f}  "
              f"{m['plain']:9.2f}  | {m['plain'] / m['cold']:21.2f}x  {m['cold'] - m['warm']:21.2f} s  "
              f"{m['first'] / m['warm']:19.2f}")
    shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
