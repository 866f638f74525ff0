"""Compiled inner loops: numba's JIT with its machine code cached on disk, and, for the loops every eigensolve runs,
machine code compiled ahead of time by ``make install`` (:mod:`owks_cli.core.aot`).

numba compiles a function on first use and caches its machine code next to the module (or in the user's cache folder
where that is read-only); where neither can be written, each process compiles it again (~2 s). Loading a cached
function still costs a process numba's import and the set-up of its compiler (~0.2 s and ~0.35 s at first use), which
a one-mesh ``owks eigen`` or a query pays on every start. The loops given ``signatures`` are therefore also built
ahead of time into one extension module, loaded without numba; a call whose arguments are not exactly of one of those
types (dtype, dimensions, memory order: the extension does not check them) goes to the JIT instead, and so does every
call where the extension is absent (an install without a C compiler) or was built from other sources (each export's
name holds a digest of its loop's source).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import types

import numpy as np

#: The extension :mod:`owks_cli.core.aot` builds (in this package's folder).
AOT_MODULE = "owks_cli.core._aot_kernels"

#: numba's spelling of each argument type of a signature: (dtype, dimensions, order), order "C" or "F".
_NUMBA_TYPES = {"float64": "f8", "int32": "i4", "int64": "i8", "uint32": "u4"}


def compiled(func=None, fastmath: bool = False, signatures: tuple = (), returns: str = "void"):
    """``numba.njit`` releasing the GIL, its machine code cached on disk where numba finds a folder to write.

    ``fastmath``: let LLVM reassociate floating-point sums so that they vectorise (results differ by rounding).
    ``signatures``: argument types, each a tuple of ``(dtype name, dimensions, "C" | "F")`` per argument, for which
    the loop is also built ahead of time (:class:`Kernel`); ``returns``: numba's spelling of its return type.
    """
    if func is None:
        return functools.partial(compiled, fastmath=fastmath, signatures=signatures, returns=returns)
    if signatures:
        return Kernel(func, signatures, returns)
    return _jit(func, fastmath)


#: :func:`compiled` with ``fastmath``, as a decorator.
compiled.fast = lambda func: compiled(func, fastmath=True)


def _jit(func, fastmath: bool = False):
    import numba  # here: a loop with ahead-of-time code runs without numba

    try:
        return numba.njit(nogil=True, cache=True, fastmath=fastmath)(func)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available for file ..."
        if "no locator available" not in str(exc):
            raise
        return numba.njit(nogil=True, fastmath=fastmath)(func)


class Kernel:
    """A loop with ahead-of-time machine code for some argument types and numba's JIT for the others.

    Calling it calls the ahead-of-time export whose signature the arguments match exactly, else the JIT (compiled,
    or loaded from numba's cache, on first need). ``py_func`` is the Python function, as numba's dispatchers have it.
    """

    def __init__(self, func, signatures: tuple, returns: str):
        self.py_func = func
        self.signatures = tuple(tuple(tuple(arg) for arg in sig) for sig in signatures)
        self.returns = returns
        self._jitted = None
        functools.update_wrapper(self, func)

    def export_name(self, i: int) -> str:
        """The name of signature ``i``'s export in the extension. It holds a digest of the loop's source, the
        signature and numpy's major version, so that an extension built from other sources has no such export."""
        h = hashlib.sha256(f"{np.__version__.split('.')[0]}|{self.numba_signature(i)}|".encode())
        h.update(self._source)
        return f"{self.py_func.__name__.strip('_')}_{i}_{h.hexdigest()[:16]}"

    @functools.cached_property
    def _source(self) -> bytes:
        """The bytes of the loop's source file on the lines its code spans: its decorators to its last statement."""
        # Not inspect.getsource, whose text this is: finding the end of the block tokenizes it, on every process's
        # first call. Nor the whole file's bytes: an edit elsewhere in the module would leave the exports unused
        # until the next build. Any edit of the loop's text changes these bytes, and one that adds code past its last
        # line moves that line; the lines are counted as the compiler counts them (bytes.splitlines).
        code = self.py_func.__code__
        with open(code.co_filename, "rb") as f:
            lines = f.read().splitlines(keepends=True)
        return b"".join(lines[code.co_firstlineno - 1:_last_line(code)])

    def numba_signature(self, i: int) -> str:
        """Signature ``i`` in numba's spelling (``void(f8[:, ::1], ...)``)."""
        def spell(dtype, ndim, order):
            dims = ", ".join([":"] * ndim)
            if ndim:
                dims = dims[:-1] + "::1" if order == "C" else "::1" + dims[1:]
            return f"{_NUMBA_TYPES[dtype]}[{dims}]"
        return f"{self.returns}({', '.join(spell(*arg) for arg in self.signatures[i])})"

    @functools.cached_property
    def _exports(self) -> dict[tuple, object]:
        module = ahead_of_time()
        if module is None:
            return {}
        return {sig: getattr(module, self.export_name(i)) for i, sig in enumerate(self.signatures)
                if hasattr(module, self.export_name(i))}

    def __call__(self, *args):
        exports = self._exports
        if exports:
            found = exports.get(tuple(_argument_type(a) for a in args))
            if found is not None:
                return found(*args)
        if self._jitted is None:
            self._jitted = _jit(self.py_func)
        return self._jitted(*args)


def _last_line(code: types.CodeType) -> int:
    """The last line holding bytecode of ``code`` or of the functions, classes and comprehensions nested in it."""
    last = code.co_firstlineno
    for _, _, line in code.co_lines():
        if line is not None and line > last:
            last = line
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            last = max(last, _last_line(const))
    return last


def _argument_type(value) -> tuple | None:
    """``(dtype name, dimensions, "C" | "F")`` of a native-order contiguous array, else None (no export matches)."""
    if type(value) is not np.ndarray or not value.dtype.isnative:
        return None
    if value.flags.c_contiguous:
        order = "C"
    elif value.flags.f_contiguous:
        order = "F"
    else:
        return None
    return value.dtype.name, value.ndim, order


@functools.lru_cache(maxsize=None)
def ahead_of_time():
    """The extension of ahead-of-time loops, or None where it was not built."""
    try:
        return importlib.import_module(AOT_MODULE)
    except ImportError:
        return None
