"""owks_cli.core.spectral.triangular: solves with a SuperLU factor's triangles against SuperLU's own and A itself."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.spectral.triangular import TriangularSolve
from owks_cli.errors import ParameterError

from conftest import icosphere


@pytest.fixture(scope="module")
def indefinite():
    """A shifted sphere Laplacian, L - sigma M with eigenvalues on both sides of 0, shuffled, factored as the fast
    eigensolver factors it (diagonal pivots only)."""
    V, F = icosphere(3)
    L, mass = cotangent_laplacian(normalize_unit_area(V, F)[0], F)
    order = np.random.default_rng(2).permutation(L.shape[0])
    A = (L - 40.0 * sp.diags(mass)).tocsc()[order][:, order].tocsc()
    lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return A, lu


@pytest.mark.parametrize("shape", [(None,), (1,), (3,), (8,), (13,)])
def test_solutions_are_superlus_up_to_rounding_and_solve_the_system(indefinite, shape):
    A, lu = indefinite
    n = A.shape[0]
    rng = np.random.default_rng(len(shape))
    b = rng.standard_normal(n if shape[0] is None else (n, shape[0]))
    x = TriangularSolve(lu)(b)
    assert x.shape == b.shape
    ref = lu.solve(b)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b)
    np.testing.assert_array_equal(TriangularSolve(lu).diagonal, lu.U.diagonal())  # the pivots the inertia counts


def test_any_memory_layout_of_the_right_hand_sides(indefinite):
    """Column-major and strided blocks (the Lanczos operator passes transposed rows) give the row-major block's
    solution bit for bit."""
    _, lu = indefinite
    solve = TriangularSolve(lu)
    rows = np.random.default_rng(0).standard_normal((16, lu.shape[0]))
    want = solve(np.ascontiguousarray(rows[::2].T))
    np.testing.assert_array_equal(solve(rows[::2].T), want)
    np.testing.assert_array_equal(solve(np.asfortranarray(rows[::2].T)), want)


def test_scaled_rows_are_the_scaled_solution_bit_for_bit(indefinite):
    """The Lanczos operator's step: (D A^{-1} D Bt^T)^T, rows in and out, equal to the scalings and transposes done
    around the plain solve, and solving D^{-1} A D^{-1} y = b."""
    A, lu = indefinite
    solve = TriangularSolve(lu)
    rng = np.random.default_rng(5)
    d = rng.uniform(0.5, 2.0, A.shape[0])
    for c in (1, 8, 11):
        Bt = rng.standard_normal((c, A.shape[0]))
        Y = solve.scaled_rows(Bt, d)
        assert Y.shape == Bt.shape and Y.flags.c_contiguous
        np.testing.assert_array_equal(Y, (d[:, None] * solve(d[:, None] * Bt.T)).T)
        np.testing.assert_array_equal(solve.scaled_rows(np.asfortranarray(Bt), d), Y)
        R = (A @ (Y / d).T) / d[:, None] - Bt.T
        assert np.linalg.norm(R) <= 1e-12 * np.linalg.norm(Bt) * np.abs(d).max() ** 2 / np.abs(d).min() ** 2
    with pytest.raises(ParameterError, match="Bt, d: expected"):
        solve.scaled_rows(rng.standard_normal((2, A.shape[0] - 1)), d)
    with pytest.raises(ParameterError, match="Bt, d: expected"):
        solve.scaled_rows(rng.standard_normal((2, A.shape[0])), d[:-1])


def test_refuses_a_pivoted_factor_and_mismatched_right_hand_sides(indefinite):
    A, lu = indefinite
    rng = np.random.default_rng(1)
    # A nonsymmetric matrix whose factor must pivot rows: perm_r differs from perm_c.
    P = sp.random(30, 30, density=0.2, random_state=3, format="csc") + sp.eye(30, format="csc") * 1e-3
    pivoted = sla.splu(P.tocsc())
    assert not np.array_equal(pivoted.perm_r, pivoted.perm_c)
    with pytest.raises(ParameterError, match="perm_r == perm_c"):
        TriangularSolve(pivoted)
    solve = TriangularSolve(lu)
    for bad in (rng.standard_normal(A.shape[0] + 1), rng.standard_normal((2, 3, A.shape[0]))):
        with pytest.raises(ParameterError, match="b: expected"):
            solve(bad)


def test_an_elimination_order_reused_for_another_shift(indefinite):
    """``order`` of one factor, applied to a matrix of the same pattern and factored in its natural order, gives the
    factor MMD would have chosen (the same elimination order, the pivots up to rounding) and solves that matrix."""
    A, lu = indefinite
    order = TriangularSolve(lu).order
    A2 = (A + 55.0 * sp.diags(A.diagonal() / np.abs(A.diagonal()).max())).tocsc()  # same pattern, other values
    mmd = sla.splu(A2, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    natural = sla.splu(A2[order][:, order].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    reused = TriangularSolve(natural, order)
    np.testing.assert_array_equal(reused.perm, TriangularSolve(mmd).perm)
    np.testing.assert_array_equal(reused.order, order)
    np.testing.assert_allclose(reused.diagonal, mmd.U.diagonal(), rtol=1e-12)
    b = np.random.default_rng(4).standard_normal((A.shape[0], 3))
    assert np.linalg.norm(A2 @ reused(b) - b) <= 1e-12 * np.linalg.norm(b)
    for bad in (order[:-1], np.zeros_like(order)):
        with pytest.raises(ParameterError, match="order: expected a permutation"):
            TriangularSolve(natural, bad)
