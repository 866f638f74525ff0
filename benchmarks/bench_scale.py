"""``make bench-scale``: the whole pipeline on N meshes at SHREC resolution, stage by stage, projected to 1200.

Each stage runs as its own ``owks`` command (2 workers, the installed console script) on a fresh work folder,
under GNU time, so the table gives per stage: wall seconds, seconds per mesh, the peak resident memory of the
largest process (a worker or the command itself), and at the end the disk each mesh's artefacts take.
The projection to SHREC'15's 1200 meshes scales every stage linearly in the number of meshes (per-mesh
stages; per-class swarms, whose count grows with the classes; the global objectives, linear in their
training shapes); the retrieval's pairwise distances grow quadratically but take well under a second here.

``--throughput R`` then also runs the ``eigen`` command (laplacian and eigenpairs) on the same meshes with one
worker and with two, alternately R times on fresh work folders, and prints each round's ratio of the two wall times
and their median: the pipeline's own measure of what a second worker gives (memory bandwidth is shared).

Meshes: whole classes of SHREC'11 (``../data/SHREC11`` or ``--dataset``, with its ``test.cla``) when present,
else generated articulated shapes of about 9.4k vertices (``owks demo-data --resolution 112``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OWKS = Path(sys.executable).parent / "owks"
SHREC11 = ROOT.parent / "data" / "SHREC11"


def read_cla(path: Path) -> dict[str, list[str]]:
    """Class name -> mesh ids of a PSB .cla file."""
    lines = [ln.split() for ln in path.read_text().splitlines()[2:]]
    classes, current = {}, None
    for parts in lines:
        if len(parts) == 3:
            current = parts[0]
            classes[current] = []
        elif len(parts) == 1 and current is not None:
            classes[current].append(parts[0])
    return classes


def subset(dataset: Path, n: int, out: Path) -> int:
    """Symlink whole classes of ``dataset`` into ``out`` (at least ``n`` meshes) with their .cla; mesh count."""
    classes = read_cla(dataset / "test.cla")
    chosen, count = {}, 0
    for name, ids in classes.items():
        if count >= n:
            break
        chosen[name] = ids
        count += len(ids)
    out.mkdir(parents=True)
    lines = ["PSB 1", f"{len(chosen)} {count}"]
    for name, ids in chosen.items():
        lines += ["", f"{name} 0 {len(ids)}", *ids]
        for i in ids:
            (out / f"T{i}.off").symlink_to(dataset / f"T{i}.off")
    (out / "test.cla").write_text("\n".join(lines) + "\n")
    return count


def timed(args: list[str]) -> tuple[float, float]:
    """Run ``owks ARGS`` under GNU time: (wall seconds, peak RSS in MB of its largest process)."""
    proc = subprocess.run(["/usr/bin/time", "-v", str(OWKS), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"owks {' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", proc.stderr)
    h, m, s = (float(g) if g else 0.0 for g in wall.groups())
    rss = float(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr).group(1)) / 1024
    return h * 3600 + m * 60 + s, rss


def disk_mb(folder: Path) -> float:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) / 2**20


def throughput(data: Path, tmp: Path, n: int, rounds: int) -> None:
    """Wall time of ``owks eigen`` on the n meshes of ``data`` with one worker and with two, alternately ``rounds``
    times, each on a fresh work folder; prints each round's ratio and the median."""
    ratios = []
    for r in range(rounds):
        walls = {}
        for jobs in (1, 2):
            work = tmp / f"throughput-{jobs}"
            shutil.rmtree(work, ignore_errors=True)
            walls[jobs], _ = timed(["eigen", str(data), "-w", str(work), "-j", str(jobs)])
        ratios.append(walls[1] / walls[2])
        print(f"eigen command, round {r + 1}: 1 worker {walls[1]:.1f} s, 2 workers {walls[2]:.1f} s for {n} meshes: "
              f"{ratios[-1]:.2f}x", flush=True)
    print(f"throughput 2 workers / 1 worker (eigen command): {statistics.median(ratios):.2f}x, the median of "
          f"{rounds} rounds")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", type=int, default=40, help="at least this many meshes, whole classes (default 40)")
    ap.add_argument("--dataset", type=Path, default=SHREC11, help="a SHREC-layout folder with test.cla")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument("--throughput", type=int, default=0, metavar="R",
                    help="also time the eigen command with 1 and 2 workers, alternately R times")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="owks-scale-"))
    data, work = tmp / "data", tmp / "work"
    if (a.dataset / "test.cla").exists():
        n = subset(a.dataset, a.meshes, data)
        source = f"SHREC'11 ({a.dataset}), {n} meshes of whole classes"
    else:
        per = max(2, a.meshes // 6)
        timed(["demo-data", str(data), "--poses", str(per), "--resolution", "112"])
        n = len(list(data.glob("*.off")))
        source = f"generated shapes at resolution 112, {n} meshes"
    common = ["-w", str(work), "-j", str(a.jobs)]
    # No keypoint PNG per mesh, as configs/shrec11.yaml (the PLY files are written): describe draws them, and
    # retrieve, which brings describe.h5 up to date first, would draw the missing ones.
    no_png = ["--set", "keypoints.pictures=false"]
    stages = [
        ("laplacian", ["laplacian", str(data), *common]),
        ("eigen", ["eigen", str(data), *common]),
        ("optimize", ["optimize", str(data), "--all-classes", "--global", "--train-split", *common]),
        ("describe", ["describe", str(data), "--alpha-from", str(work / "optimize" / "train" / "global.json"),
                      *no_png, *common]),
        ("retrieve", ["retrieve", str(data), *no_png, *common]),
        ("evaluate", ["evaluate", "-w", str(work)]),
    ]
    machine = subprocess.run(["uname", "-srm"], capture_output=True, text=True).stdout.strip()
    print(f"{source}; {a.jobs} workers; machine: {machine}")
    print("| stage | wall s | s per mesh | peak RSS MB (largest process) | projected to 1200 meshes, min |")
    print("|---|---|---|---|---|")
    total = 0.0
    for name, args in stages:
        wall, rss = timed(args)
        total += wall
        print(f"| {name} | {wall:.1f} | {wall / n:.3f} | {rss:.0f} | {wall * 1200 / n / 60:.1f} |", flush=True)
    print(f"| all | {total:.1f} | {total / n:.3f} | | {total * 1200 / n / 60:.1f} |")
    per_mesh = {f.name: 0.0 for f in (work / "meshes").glob("*/*.h5")}
    for f in (work / "meshes").glob("*/*.h5"):
        per_mesh[f.name] += f.stat().st_size / 2**20 / n
    kp = disk_mb(work / "keypoints") / n if (work / "keypoints").exists() else 0.0
    print("disk per mesh, MB: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(per_mesh.items()))
          + f", keypoint files {kp:.2f}; total {sum(per_mesh.values()) + kp:.2f}"
          + f" (collection-level: {disk_mb(work) - disk_mb(work / 'meshes') - kp * n:.1f} MB)")
    if a.throughput:
        throughput(data, tmp, n, a.throughput)
    if a.keep:
        print(f"work folder: {work}")
    else:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
