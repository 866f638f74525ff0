"""The batch runner's process settings."""

import os
import platform
import subprocess
import sys

import pytest

FAULTS = """
import resource, sys
import numpy as np
if sys.argv[1] == "tuned":
    from owks_cli.parallel import tune_memory
    tune_memory()
    tune_memory()  # once a process: a second call changes nothing
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):  # what an eigen solve does dozens of times: several temporaries at once, written, freed
    # 3.5 MB each: below the 4 MB from which numpy asks for huge pages, which would hide the faults
    temporaries = [np.ones((9600, 48)) for _ in range(6)]
    del temporaries
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_freed_arrays_are_reused_without_new_page_faults():
    def faults(mode):
        out = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True)
        return int(out.stdout)

    plain, tuned = faults("plain"), faults("tuned")
    # 20 rounds of 6 x 3.5 MB are ~100k pages; reused, only the first round's ~5k fault.
    assert tuned < 8000 and tuned * 5 < plain, (plain, tuned)


def test_numpy_asks_for_no_huge_pages_once_tuned():
    """Huge-page advice makes the kernel compact memory on first touch where its defrag setting says so: seconds of
    system time in a 40k-vertex solve (owks_cli.parallel.tune_memory)."""
    script = ("from owks_cli.parallel import _numpy_hugepage_setter, tune_memory\n"
              "setter = _numpy_hugepage_setter()\n"
              "tune_memory()\n"
              "print(setter(False))")  # the setter returns the setting it replaces
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                         env={**os.environ, "NUMPY_MADVISE_HUGEPAGE": "1"})
    assert out.stdout.strip() == "False"


RELEASE = """
import os
import numpy as np
from owks_cli.parallel import release_freed_memory, tune_memory
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
tune_memory()
base = rss()
# 400 MB in 4 MB blocks (the heap: under the mmap threshold); every tenth stays, so the freed ones are holes, which
# no automatic trim of the heap's top returns
blocks = [np.ones(512 * 1024) for _ in range(100)]
kept = blocks[::10]
del blocks
held = rss() - base
release_freed_memory()
print(held, rss() - base)
"""


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc_trim")
def test_memory_kept_for_reuse_is_released_after_a_big_task():
    """A worker keeps freed blocks (above); after a target that read 300 shapes they go back to the kernel, or loky
    takes the resident size for a leak and restarts the worker with a warning."""
    out = subprocess.run([sys.executable, "-c", RELEASE], capture_output=True, text=True, check=True)
    held, after = map(int, out.stdout.split())
    assert held > 300e6 and after < 80e6, (held, after)  # 40 MB of the blocks are still in use


WORKER = """
import os, sys
import numpy as np
from owks_cli.parallel import _one_thread
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
def task(mb):
    # mb MB in 4 MB blocks (the heap), every tenth kept: the freed ones are holes no automatic trim returns
    blocks = [np.ones(512 * 1024) for _ in range(mb // 4)]
    return blocks[::10]
_one_thread(task, (8,))  # a worker's first task: the size later ones are compared with
base = rss()
kept = _one_thread(task, (int(sys.argv[1]),))
print(rss() - base)
"""


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc_trim")
def test_a_worker_hands_memory_back_only_after_a_task_that_left_it_much_larger():
    """loky restarts a worker 300 MB larger than after its first task (and warns of a leak): a task that leaves more
    than HAND_BACK_ABOVE (128 MB) of growth is trimmed; a smaller one keeps its free heap for the next task."""
    def grown(mb):
        out = subprocess.run([sys.executable, "-c", WORKER, str(mb)], capture_output=True, text=True, check=True)
        return int(out.stdout)

    small, big = grown(100), grown(400)
    assert small > 80e6, small  # kept for reuse
    assert big < 80e6, big  # 40 MB still in use, the freed 360 MB handed back


def _pid(_):
    import os

    return os.getpid()


def test_a_single_task_runs_in_this_process_and_workers_never_outnumber_tasks():
    import os

    from owks_cli.parallel import run_tasks

    assert list(run_tasks(_pid, [(0,)], jobs=2, progress=False)) == [os.getpid()]
    assert list(run_tasks(_pid, [], jobs=2, progress=False)) == []
    assert os.getpid() not in set(run_tasks(_pid, [(i,) for i in range(4)], jobs=2, progress=False))
