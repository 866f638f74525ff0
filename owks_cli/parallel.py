"""Run per-mesh tasks on joblib workers (loky here, dask.distributed beyond), one BLAS thread each."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import importlib
import os
from typing import Any, Callable, Iterable, Iterator

from threadpoolctl import threadpool_limits
from tqdm import tqdm

from owks_cli.errors import ConfigError


def run_tasks(
    func: Callable[..., Any],
    arglists: Iterable[tuple],
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    desc: str = "",
    progress: bool = True,
    unit: str = "mesh",
) -> Iterator[Any]:
    """Yield ``func(*args)`` for every argument tuple, as they finish, with a progress bar counting ``unit``s
    (what one task is: a mesh, an MPSO run).

    ``jobs == 1``, a single task or backend ``sequential`` runs in this process (loky starts no more workers than
    there are tasks). Workers get one BLAS thread each: 2 workers each running a 2-thread BLAS on 2 cores are
    3.7x slower than with 1 thread each (oversubscribed cores).
    """
    arglists = list(arglists)
    jobs = max(1, min(jobs, len(arglists)))
    tune_memory()
    bar = tqdm(total=len(arglists), desc=desc, unit=unit, disable=not progress or not arglists,
               dynamic_ncols=True, leave=True)
    try:
        if backend == "sequential" or (jobs == 1 and backend == "loky"):
            for args in arglists:
                result = func(*args)
                bar.update()
                yield result
            return
        from joblib import Parallel, delayed  # here: a command on one worker starts without joblib

        with _backend(backend, scheduler, jobs):
            runner = Parallel(n_jobs=jobs, return_as="generator_unordered")
            for result in runner(delayed(_one_thread)(func, args) for args in arglists):
                bar.update()
                yield result
    finally:
        bar.close()


def _one_thread(func: Callable[..., Any], args: tuple) -> Any:
    tune_memory()
    try:
        with threadpool_limits(limits=1):
            return func(*args)
    finally:
        _hand_back_if_grown()


#: A worker hands its free memory back to the kernel after a task that leaves it this much larger than its first task
#: did. loky restarts a worker that grew by 300 MB over that, with a UserWarning about a memory leak, and one worker
#: runs every stage of ``owks run``: on SHREC'11 a reused eigen check leaves a worker at ~115 MB, a describe task at
#: 300-410 MB, ~160 of them free heap that :func:`tune_memory` keeps (enough, untrimmed, to get a worker restarted
#: in a full run). Below this, the heap stays for the next task: trimming after every task would give an eigen solve
#: its ~10k page faults back.
HAND_BACK_ABOVE = 128 << 20
_first_size: int | None = None


def _resident_bytes() -> int | None:
    """This process's resident set size (Linux: /proc/self/statm), else None."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _hand_back_if_grown() -> None:
    global _first_size
    size = _resident_bytes()
    if size is None:
        return
    if _first_size is None:
        _first_size = size
    elif size - _first_size > HAND_BACK_ABOVE:
        release_freed_memory()


@contextlib.contextmanager
def _backend(backend: str, scheduler: str | None, jobs: int):
    from joblib import parallel_config

    if backend == "loky":
        with parallel_config(backend="loky", inner_max_num_threads=1):
            yield
        return
    if backend != "dask":
        raise ConfigError(f"backend: expected loky, dask or sequential, got {backend!r}")
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("backend dask needs the 'distributed' package: pip install 'owks[dask]'") from None
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False)
    except OSError as exc:
        raise ConfigError(f"scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        with client.as_current(), parallel_config(backend="dask"):
            yield
    finally:
        client.close()


#: glibc's mallopt parameters (malloc.h) and the values set: blocks up to 32 MiB (the documented maximum on 64-bit)
#: from the heap, and up to 256 MiB of free heap kept (64 MiB leaves an eigen solve its ~10k faults).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD, _TRIM_THRESHOLD = 32 << 20, 256 << 20
_memory_tuned = False


@functools.lru_cache(maxsize=1)
def _glibc():
    """The C library when it has glibc's ``mallopt`` and ``malloc_trim``, else None (macOS, musl: their allocators'
    defaults stay; these are speed settings, not requirements)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


def _numpy_hugepage_setter():
    """numpy's switch of its huge-page advice (``_set_madvise_hugepage``: what the environment variable
    NUMPY_MADVISE_HUGEPAGE sets at import), else None: then numpy's default stays (a speed setting)."""
    for module in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            return getattr(importlib.import_module(module), "_set_madvise_hugepage")
        except (ImportError, AttributeError):
            continue
    return None


def tune_memory() -> None:
    """Have glibc's malloc keep freed large blocks for reuse instead of handing them back to the kernel, and numpy not
    ask for transparent huge pages (once a process).

    A SHREC'11 eigen solve allocates and frees dozens of (n, k) float64 arrays of ~23 MB; by default freed ones go
    back to the kernel, which faults their pages in and zeroes them again on the next use: ~10k page faults and
    0.11-0.13 s of system time a solve, against ~1.1k and 0.06 s with the malloc settings.
    numpy advises huge pages (madvise) for every array of 4 MB or more, and where the kernel compacts memory to
    satisfy such advice (``/sys/kernel/mm/transparent_hugepage/defrag`` = madvise, a common default) each first touch
    of a fresh array can stall: with the advice a 40k-vertex solve spends 4.5-4.8 s of its 13.4-14.0 s in the kernel,
    without it 0.9 s of 9.5-10.2 s (the reference solver 43.6 s against 46.9 s; one core).
    """
    global _memory_tuned
    if _memory_tuned:
        return
    _memory_tuned = True
    advice = _numpy_hugepage_setter()
    if advice is not None:
        advice(False)
    libc = _glibc()
    if libc is not None:
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)


def release_freed_memory() -> None:
    """Hand every free block malloc holds back to the kernel, after a task that left far more free memory than the
    next ones need (:func:`tune_memory` keeps it otherwise)."""
    libc = _glibc()
    if libc is not None:
        libc.malloc_trim(0)
