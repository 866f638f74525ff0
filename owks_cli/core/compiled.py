"""numba compilation of owks's inner loops: machine code cached on disk where numba finds a folder to write.

numba compiles a function on first use and caches its machine code next to the module (or in the user's cache folder
where that is read-only); where neither can be written, each process compiles it again (~2 s). Modules that use this
are imported only where their loops run, so that the command line starts without numba.
"""

from __future__ import annotations

import numba


def compiled(func, fastmath: bool = False):
    """``numba.njit`` releasing the GIL, its machine code cached on disk where numba finds a folder to write.

    ``fastmath``: let LLVM reassociate floating-point sums so that they vectorise (results differ by rounding).
    """
    try:
        return numba.njit(nogil=True, cache=True, fastmath=fastmath)(func)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available for file ..."
        if "no locator available" not in str(exc):
            raise
        return numba.njit(nogil=True, fastmath=fastmath)(func)


#: :func:`compiled` with ``fastmath``, as a decorator.
compiled.fast = lambda func: compiled(func, fastmath=True)
