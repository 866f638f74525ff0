"""The batch runner's process settings."""

import platform
import subprocess
import sys

import pytest

FAULTS = """
import resource, sys
import numpy as np
if sys.argv[1] == "tuned":
    from owks_cli.parallel import reuse_freed_memory
    reuse_freed_memory()
    reuse_freed_memory()  # once a process: a second call changes nothing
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


RELEASE = """
import os
import numpy as np
from owks_cli.parallel import release_freed_memory, reuse_freed_memory
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
reuse_freed_memory()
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
