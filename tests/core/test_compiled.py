"""owks_cli.core.compiled: the ahead-of-time loops equal numba's JIT bit for bit, and only arguments of exactly an
exported signature reach them (the extension does not check its arguments' types)."""

from __future__ import annotations

import importlib.util
import inspect
import itertools
import textwrap

import numpy as np
import pytest

from owks_cli.core import aot
from owks_cli.core.compiled import Kernel, _argument_type, _jit, ahead_of_time


def _double(x, out):  # pragma: no cover (compiled)
    for i in range(x.shape[0]):
        out[i] = 2.0 * x[i]


def test_argument_types_name_dtype_dimensions_and_memory_order():
    a = np.zeros((3, 4))
    assert _argument_type(a) == ("float64", 2, "C")
    assert _argument_type(np.asfortranarray(a)) == ("float64", 2, "F")
    assert _argument_type(a[:, ::2]) is None  # strided: no export takes it
    assert _argument_type(a.astype(">f8")) is None  # byte-swapped
    assert _argument_type(np.zeros(3, np.uint32)) == ("uint32", 1, "C")
    assert _argument_type(3.0) is None


def test_a_kernel_without_its_export_runs_on_the_jit():
    k = Kernel(_double, ((("float64", 1, "C"), ("float64", 1, "C")),), "void")
    assert k.numba_signature(0) == "void(f8[::1], f8[::1])"
    x, out = np.arange(5.0), np.zeros(5)
    k(x, out)  # no extension holds a loop of this source: the JIT
    np.testing.assert_array_equal(out, 2 * x)
    assert k.export_name(0) != Kernel(lambda x, out: None, k.signatures, "void").export_name(0)


def test_numba_spells_each_memory_order():
    k = Kernel(_double, ((("float64", 2, "C"), ("float64", 2, "F"), ("int32", 1, "C")),), "i8")
    assert k.numba_signature(0) == "i8(f8[:, ::1], f8[::1, :], i4[::1])"


_MODULES = itertools.count()


def _kernel_of(folder, source):
    """The Kernel ``_loop`` of a module written from ``source`` into ``folder``, imported afresh."""
    path = folder / f"m{next(_MODULES)}.py"  # a new name each time: no cached bytecode of an earlier text
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("_owks_test_kernel", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module._loop


_LOOP = textwrap.dedent("""
    from owks_cli.core.compiled import compiled

    # a comment above the loop
    X = 1


    @compiled(signatures=((("float64", 1, "C"), ("float64", 1, "C")),))
    def _loop(x, out):
        for i in range(x.shape[0]):
            out[i] = (2.0
                      * x[i])
""")


def test_the_digest_reads_the_text_inspect_gives_of_the_loop(tmp_path):
    for k in [_kernel_of(tmp_path, _LOOP), *aot.kernels()]:
        assert k._source == inspect.getsource(k.py_func).encode(), k.py_func.__name__


def test_an_edited_loop_does_not_match_the_exports_of_the_old_one(tmp_path):
    name = _kernel_of(tmp_path, _LOOP).export_name(0)
    for old, new in [("2.0", "3.0"),  # a constant
                     ("* x[i])", "* x[i] + 1)"),  # the last line
                     ("out[i] = (2.0", "out[i] = (2.0 + x[0]"),  # a line inside
                     ("def _loop(x, out):", "def _loop(x, out, y=1):"),  # the signature line
                     ('"C")),))', '"C")),), fastmath=True)'),  # the decorator
                     ("* x[i])\n", "* x[i])\n        out[0] = 0\n")]:  # a statement added at the end
        assert old in _LOOP
        assert _kernel_of(tmp_path, _LOOP.replace(old, new)).export_name(0) != name, new


def test_an_edit_outside_the_loop_keeps_its_exports(tmp_path):
    name = _kernel_of(tmp_path, _LOOP).export_name(0)
    moved = _LOOP.replace("X = 1\n", "X = 2\nY = 3\n\n\n").replace("# a comment", "# another comment")
    assert _kernel_of(tmp_path, moved).export_name(0) == name
    assert _kernel_of(tmp_path, moved + "\n\ndef after():\n    return 1\n").export_name(0) == name


needs_aot = pytest.mark.skipif(ahead_of_time() is None, reason="the ahead-of-time loops are not built (make install)")


@needs_aot
def test_every_kernel_has_its_exports_in_the_built_extension():
    for k in aot.kernels():
        assert len(k._exports) == len(k.signatures), k.py_func.__name__


@needs_aot
def test_the_sweep_ahead_of_time_equals_the_jit_bit_for_bit():
    """Both triangular layouts, on one SuperLU factor, against numba's JIT of the same source."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from owks_cli.core.spectral import triangular

    rng = np.random.default_rng(3)
    n = 300
    M = sp.random(n, n, density=0.02, random_state=4)
    A = (M + M.T + sp.eye(n) * 10).tocsc()
    solve = triangular.TriangularSolve(splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                            options={"SymmetricMode": True}))
    jit = _jit(triangular._solve.py_func)
    B = rng.standard_normal((n, 8))
    for layout in ("C", "F"):
        Bl = B if layout == "C" else np.asfortranarray(B)
        args = [*solve._lower, *solve._upper, solve._inv_diag, solve.perm, solve._ones, Bl, np.empty(B.shape)]
        got, want = (np.empty(B.shape, order=layout) for _ in range(2))
        found = triangular._solve._exports[tuple(_argument_type(a) for a in (*args, got))]
        found(*args, got)
        jit(*args, want)
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(A @ solve(B), B, atol=1e-10)


@needs_aot
def test_the_residual_sums_ahead_of_time_equal_the_jit_bit_for_bit():
    from owks_cli.core.spectral import eigen_fast

    k = eigen_fast._residual_sums
    rng = np.random.default_rng(5)
    args = [rng.standard_normal((50, 7)), rng.standard_normal((50, 7)), rng.random(7), rng.random(50) + 0.5,
            rng.random(50) + 0.5]
    for got, want in zip(k(*args), _jit(k.py_func)(*args)):
        np.testing.assert_array_equal(got, want)
    # Another memory order goes to the JIT: the export would read the values in the wrong order.
    F = [np.asfortranarray(args[0]), *args[1:]]
    for got, want in zip(k(*F), _jit(k.py_func)(*args)):
        np.testing.assert_array_equal(got, want)
