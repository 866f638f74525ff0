"""Run per-mesh tasks on joblib workers (loky here, dask.distributed beyond), one BLAS thread each."""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterable, Iterator

from joblib import Parallel, delayed, parallel_config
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

    ``jobs == 1`` or backend ``sequential`` runs in this process. Workers get one BLAS thread each:
    2 workers each running a 2-thread BLAS on 2 cores was measured 3.7x slower than 1 thread each.
    """
    arglists = list(arglists)
    bar = tqdm(total=len(arglists), desc=desc, unit=unit, disable=not progress or not arglists,
               dynamic_ncols=True, leave=True)
    try:
        if backend == "sequential" or (jobs == 1 and backend == "loky"):
            for args in arglists:
                result = func(*args)
                bar.update()
                yield result
            return
        with _backend(backend, scheduler, jobs):
            runner = Parallel(n_jobs=jobs, return_as="generator_unordered")
            for result in runner(delayed(_one_thread)(func, args) for args in arglists):
                bar.update()
                yield result
    finally:
        bar.close()


def _one_thread(func: Callable[..., Any], args: tuple) -> Any:
    with threadpool_limits(limits=1):
        return func(*args)


@contextlib.contextmanager
def _backend(backend: str, scheduler: str | None, jobs: int):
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
