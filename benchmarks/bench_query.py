"""Query latency and ranking scale (make bench-query): what `owks query` costs, step by step, and what the
ranking costs as the collection grows.

1. An indexed collection: ``--workdir W`` (e.g. SHREC'11's, after `make shrec11`), else a small generated one
   built here with `owks run` (8 classes x 4 poses).
2. Query meshes of about 5k, 10k and 50k vertices (generated shapes; marching cubes at growing resolution):
   - in-process through the Python API, each step from the artefacts' own timings: read, laplacian, eigen,
     signatures (describe), rows (histograms, bags), ranking; and the whole `owks query --format json` process,
     wall clock, median of 5, beside a process that only starts Python and imports numpy + scipy (the floor any
     Python tool pays);
   - every query on fresh query artefacts (W/queries is cleared before each).
3. Ranking alone against 1k, 10k and 100k entries, by owks-fused and by single descriptors: the index's rows
   tiled with noise (synthetic rows, real parameters), median of 5, with the peak memory of the process.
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

from sized_meshes import sized_meshes

OWKS = Path(sys.executable).parent / "owks"


def collection(args) -> Path:
    if args.workdir:
        return Path(args.workdir)
    from owks_cli.demo.generator import generate_dataset

    root = Path(tempfile.mkdtemp(prefix="owks-bench-query-"))
    quick = "eigen: {k: 30}\nmpso: {swarm_size: 4, iterations: 3, runs: 1}\n" if args.quick else "mpso: {runs: 2}\n"
    generate_dataset(root / "data", classes=["biped", "star", "snake"] if args.quick else None,
                     poses=4, resolution=24 if args.quick else 40)
    (root / "c.yaml").write_text("dataset: data\nworkdir: work\njobs: 2\nkeypoints: {pictures: false}\n" + quick)
    subprocess.run([str(OWKS), "run", str(root / "c.yaml")], check=True, capture_output=True)
    return root / "work"


def in_process(workdir: Path, path: Path) -> dict[str, float]:
    from owks_cli.io.artefacts import read_artefact
    from owks_cli.io.index import read_index
    from owks_cli.io.store import Store
    from owks_cli.stages.common import Outcome
    from owks_cli.stages.query import content_key, describe_query, distances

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


def whole_process(workdir: Path, path: Path, repeat: int) -> float:
    """Median wall clock of ``repeat`` `owks query --format json` processes, each on fresh query artefacts."""
    from owks_cli.io.store import Store

    times = []
    for _ in range(repeat):
        shutil.rmtree(Store(workdir).queries(), ignore_errors=True)
        t0 = time.perf_counter()
        subprocess.run([str(OWKS), "query", str(path), "-w", str(workdir), "--format", "json"], check=True,
                       capture_output=True, env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                                                 "PATH": "/usr/bin:/bin"})
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def python_floor() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numpy, scipy.sparse.linalg"], check=True)
    return time.perf_counter() - t0


#: Descriptors the ranking sweep times: the default, the paper's (10 bins) and the widest rows (100 scales x 10 bins).
RANKED_BY = ("owks-fused", "owks", "shapedna", "wks-multiscale")


def ranking_scale(workdir: Path, sizes: tuple[int, ...]) -> list[tuple[int, dict[str, float], float]]:
    """Per database size: seconds per descriptor of :data:`RANKED_BY` (distances and the top 10, median of 5), peak
    RSS in MB."""
    import dataclasses

    from owks_cli.io.index import read_index
    from owks_cli.stages.query import distances, ranked

    index = read_index(workdir)
    rng = np.random.default_rng(0)
    rows = {name: X[0].astype(float) for name, X in index.X.items()}
    out = []
    for n in sizes:
        reps = -(-n // len(index.ids))
        X = {name: np.abs(np.tile(A, (reps, 1))[:n] * (1 + 0.01 * rng.standard_normal((n, A.shape[1]),
                                                                                      dtype=np.float32)))
             for name, A in index.X.items()}
        big = dataclasses.replace(index, X=X, ids=[str(i) for i in range(n)], labels=["x"] * n)
        seconds = {}
        for name in RANKED_BY:
            times = []
            for _ in range(5):
                t0 = time.perf_counter()
                ranked(big, distances(big, rows, [name])[name], 10)
                times.append(time.perf_counter() - t0)
            seconds[name] = float(np.median(times))
        out.append((n, seconds, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
        del X, big
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workdir", help="an indexed work folder (default: a generated collection)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: tiny collection, one small query, 1k "
                        "entries (the tests run it)")
    args = parser.parse_args()
    from threadpoolctl import threadpool_limits

    workdir = collection(args)
    scratch = Path(tempfile.mkdtemp(prefix="owks-bench-meshes-"))
    meshes = sized_meshes(scratch, (1000,) if args.quick else (5000, 10000, 50000), seed=7)
    print(f"index: {workdir / 'index.h5'}; one BLAS thread; fresh query artefacts each time")
    print("vertices  read   laplacian  eigen  signatures  rows  ranking  | in-process  whole process  (python+numpy+"
          "scipy floor)")
    floor = python_floor()
    for n, path in sorted(meshes.items()):
        with threadpool_limits(limits=1):
            in_process(workdir, path)  # warm: numba's caches and the imports, as a long-lived API user has them
            t = in_process(workdir, path)
        total = sum(v for k, v in t.items() if k != "index")
        whole = whole_process(workdir, path, 1 if args.quick else 5)
        print(f"{n:>8}  {t['read']:5.3f}  {t['laplacian']:9.3f}  {t['eigen']:5.2f}  {t['signatures']:10.3f}  "
              f"{t['rows']:4.2f}  {t['ranking']:7.4f}  | {total:10.2f}  {whole:13.2f}  ({floor:.2f})")
    print("\nranking alone (distances to every entry and the top 10; owks-fused: all its components and the fusion), "
          "seconds, median of 5, synthetic rows (the index's, tiled with 1 % noise), float32 as the index keeps them:")
    print("entries  " + "  ".join(f"{n:>14}" for n in RANKED_BY) + "  peak RSS (MB)")
    with threadpool_limits(limits=1):
        for n, seconds, rss in ranking_scale(workdir, (1000,) if args.quick else (1000, 10000, 100000)):
            print(f"{n:>7}  " + "  ".join(f"{seconds[d]:14.4f}" for d in RANKED_BY) + f"  {rss:13.0f}")
    shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
