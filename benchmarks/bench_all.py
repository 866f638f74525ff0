"""`make bench`: run the benchmarks, print their tables as they come, and write them to docs/benchmarks.md with the
machine, date, owks version and commit they were measured on (the README's speed figures point there).

Each benchmark is its own process (``sys.executable benchmarks/<name>.py``), so that none inherits another's
imports or compiled code. docs/benchmarks.md is replaced only when every benchmark succeeded, and never by a
``--quick`` smoke run (its sizes are too small to publish).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: (script, title, its arguments): the eigensolver at 9.6k, 10k and 40k vertices (its larger sizes take minutes more:
#: `benchmarks/bench_eigen.py` alone runs all).
BENCHMARKS = (("bench.py", "Stages and inner loops", []),
              ("bench_eigen.py", "The eigensolver against its reference", ["--sizes", "9k", "ico10k", "40k"]),
              ("bench_process.py", "Whole processes: what a user's command costs", []))


def machine() -> list[str]:
    """What the numbers were measured on."""
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else \
        platform.processor()
    memory = ""
    if Path("/proc/meminfo").exists():
        kib = int(Path("/proc/meminfo").read_text().split()[1])
        memory = f", {kib / 2 ** 20:.0f} GiB memory"
    import numpy
    import scipy

    from owks_cli import __version__

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return [f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
            f"- owks {__version__}, commit {commit}{' with uncommitted changes' if dirty else ''}",
            f"- machine: {cpu}, {os.cpu_count()} cores{memory}; {platform.system()} {platform.release()}",
            f"- Python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}"]


def main() -> int:
    sections = ["# owks benchmarks", "",
                "Written by `make bench` (benchmarks/bench_all.py); every ratio compares two ways of doing the same "
                "work measured in the same run, so the ratios carry to other machines better than the seconds.", "",
                *machine()]
    quick = "--quick" in sys.argv[1:]
    for script, title, args in BENCHMARKS:
        print(f"\n== {script}: {title}", flush=True)
        proc = subprocess.Popen([sys.executable, str(HERE / script), *(["--quick"] if quick else args)],
                                stdout=subprocess.PIPE, text=True, cwd=ROOT)
        lines = []
        for line in proc.stdout:
            print(line, end="", flush=True)
            lines.append(line.rstrip("\n"))
        if proc.wait() != 0:
            print(f"bench: {script} failed (exit {proc.returncode}); docs/benchmarks.md left as it was",
                  file=sys.stderr)
            return 1
        tables = any(line.startswith("|") for line in lines)
        body = lines if tables else ["```", *lines, "```"]
        sections += ["", f"## {title} (`benchmarks/{script}`)", "", *body]
    if quick:
        return 0
    out = ROOT / "docs" / "benchmarks.md"
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text("\n".join(sections) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    print(f"\nwritten: {out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
