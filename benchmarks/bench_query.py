"""Query latency and ranking scale (make bench-query): what `owks query` costs, step by step, and what the
ranking costs as the collection grows.

1. An indexed collection: ``--workdir W`` (e.g. SHREC'11's, after `make shrec11`), else a small generated one
   built here with `owks run` (8 classes x 4 poses).
2. Query meshes of about 5k, 10k and 50k vertices (generated shapes; marching cubes at growing resolution):
   - in-process through the Python API, each step from the artefacts' own timings: read, laplacian, eigen,
     signatures (describe), ranking; and the whole `owks query --no-picture` process, wall clock, beside a
     process that only starts Python and imports numpy + scipy (the floor any Python tool pays);
   - every query on fresh query artefacts (W/queries is cleared before each).
3. Ranking alone by owks-fused against 1k, 10k and 100k entries: the index's rows tiled with noise (synthetic
   rows, real parameters), median of 5, with the peak memory of the process.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

OWKS = Path(sys.executable).parent / "owks"


def collection(args) -> Path:
    if args.workdir:
        return Path(args.workdir)
    from owks_cli.demo.generator import generate_dataset

    root = Path(tempfile.mkdtemp(prefix="owks-bench-query-"))
    generate_dataset(root / "data", poses=4, resolution=40)
    (root / "c.yaml").write_text("dataset: data\nworkdir: work\njobs: 2\nkeypoints: {pictures: false}\n"
                                 "mpso: {runs: 2}\n")
    subprocess.run([str(OWKS), "run", str(root / "c.yaml")], check=True, capture_output=True)
    return root / "work"


def query_meshes(folder: Path) -> dict[int, Path]:
    from owks_cli.demo.generator import generate_dataset
    from owks_cli.io.mesh_io import read_mesh

    out = {}
    for target, resolution in ((5000, 74), (10000, 104), (50000, 232)):
        generate_dataset(folder / str(target), classes=["biped"], poses=1, resolution=resolution, seed=7)
        path = next((folder / str(target)).glob("*.off"))
        out[len(read_mesh(path)[0])] = path
    return out


def in_process(workdir: Path, path: Path) -> dict[str, float]:
    from owks_cli.stages.common import Outcome
    from owks_cli.stages.index import read_index
    from owks_cli.stages.query import content_key, describe_query, distances
    from owks_cli.io.artefacts import read_artefact
    from owks_cli.io.store import Store

    shutil.rmtree(Store(workdir).queries(), ignore_errors=True)
    t0 = time.perf_counter()
    index = read_index(workdir)
    t_index = time.perf_counter() - t0
    raw = path.read_bytes()
    key = content_key(raw)[1]
    outcomes: list[Outcome] = []
    folder = Store(workdir).queries()
    t0 = time.perf_counter()
    rows = describe_query(index, key, path, folder, outcomes)
    t_describe_all = time.perf_counter() - t0
    t0 = time.perf_counter()
    distances(index, rows, ["owks-fused"])
    t_rank = time.perf_counter() - t0
    lap = read_artefact(Store(folder).mesh(key, "laplacian"), "laplacian", only=("mass",)).attrs["info"]
    by_stage = {o.stage: o.seconds for o in outcomes}
    return {"index": t_index, "read": lap["read_seconds"], "laplacian": lap["assemble_seconds"],
            "eigen": by_stage["eigen"], "signatures": by_stage["describe"],
            "rows": t_describe_all - sum(by_stage.values()), "ranking": t_rank}


def whole_process(workdir: Path, path: Path) -> float:
    from owks_cli.io.store import Store

    shutil.rmtree(Store(workdir).queries(), ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run([str(OWKS), "query", str(path), "-w", str(workdir), "--no-picture", "--format", "json"],
                   check=True, capture_output=True, env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                                                         "PATH": "/usr/bin:/bin"})
    return time.perf_counter() - t0


def python_floor() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numpy, scipy.sparse.linalg"], check=True)
    return time.perf_counter() - t0


def ranking_scale(workdir: Path) -> list[tuple[int, float, float]]:
    import dataclasses

    from owks_cli.stages.index import read_index
    from owks_cli.stages.query import distances

    index = read_index(workdir)
    rng = np.random.default_rng(0)
    rows = {name: X[0] for name, X in index.X.items()}
    out = []
    for n in (1000, 10000, 100000):
        reps = -(-n // len(index.ids))
        X = {name: np.abs(np.tile(A, (reps, 1))[:n] * (1 + 0.01 * rng.standard_normal((n, A.shape[1]))))
             for name, A in index.X.items()}
        big = dataclasses.replace(index, X=X, ids=[str(i) for i in range(n)], labels=["x"] * n)
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            d = distances(big, rows, ["owks-fused"])["owks-fused"]
            np.argpartition(d, 10)[:10]
            times.append(time.perf_counter() - t0)
        out.append((n, float(np.median(times)), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
        del X, big
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workdir", help="an indexed work folder (default: a generated collection)")
    args = parser.parse_args()
    from threadpoolctl import threadpool_limits

    workdir = collection(args)
    scratch = Path(tempfile.mkdtemp(prefix="owks-bench-meshes-"))
    meshes = query_meshes(scratch)
    print(f"index: {workdir / 'index.h5'}; one BLAS thread; fresh query artefacts each time")
    print("vertices  read   laplacian  eigen  signatures  rows  ranking  | in-process  whole process  (python+numpy+"
          "scipy floor)")
    floor = python_floor()
    for n, path in sorted(meshes.items()):
        with threadpool_limits(limits=1):
            in_process(workdir, path)  # warm: numba's caches and the imports, as a long-lived API user has them
            t = in_process(workdir, path)
        total = sum(v for k, v in t.items() if k != "index")
        whole = whole_process(workdir, path)
        print(f"{n:>8}  {t['read']:5.3f}  {t['laplacian']:9.3f}  {t['eigen']:5.2f}  {t['signatures']:10.3f}  "
              f"{t['rows']:4.2f}  {t['ranking']:7.4f}  | {total:10.2f}  {whole:13.2f}  ({floor:.2f})")
    print("\nranking by owks-fused (all its components' distances, the fusion, the top 10), median of 5:")
    print("entries  seconds  peak RSS (MB)")
    with threadpool_limits(limits=1):
        for n, seconds, rss in ranking_scale(workdir):
            print(f"{n:>7}  {seconds:7.4f}  {rss:10.0f}")
    shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
