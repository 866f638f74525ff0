"""owks_cli.core.spectral.eigen_fast: accuracy against independent solvers, sphere structure, vertex orders,
certification."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from threadpoolctl import threadpool_limits

import owks_cli.core.spectral.eigen_fast as ef
from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.spectral.checks import quality
from owks_cli.core.spectral.eigen import reference_solver
from owks_cli.errors import NumericalError, ParameterError

from conftest import TOSCA, icosphere, needs_tosca


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Tall-skinny BLAS gains nothing from threads here, and busy-waiting threads stall on a shared box."""
    with threadpool_limits(1):
        yield


def _operator(V, F):
    V, _, _ = normalize_unit_area(V, F)
    return cotangent_laplacian(V, F)


def _dense_evals(L, mass, k):
    """Independent truth: LAPACK on the full generalized pencil."""
    return la.eigh(L.toarray(), np.diag(mass), eigvals_only=True, subset_by_index=[0, k - 1])


def _rel(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0)))


def _bumped(V):
    """Radial bumps: the icosahedral symmetry broken, so the eigenvalues are simple, as on real meshes."""
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    x, y, z = V.T
    return V * (1 + 0.08 * np.sin(5 * x) * np.cos(4 * y) + 0.05 * np.sin(7 * z + 1.0))[:, None]


def _reordered(V, F, order):
    """The same mesh with new vertex i = old vertex ``order[i]``."""
    new = np.empty_like(order)
    new[order] = np.arange(len(order))
    return V[order], new[F]


#: icosphere()'s own order (loop subdivision's, on which SuperLU's MMD ordering is slowest) and two others.
VERTEX_ORDERS = {
    "subdivision": lambda V: np.arange(len(V)),
    "sorted-x": lambda V: np.argsort(V[:, 0], kind="stable"),
    "random": lambda V: np.random.default_rng(5).permutation(len(V)),
}


@pytest.fixture(scope="module")
def op3(sphere3):
    return _operator(*sphere3)


@pytest.fixture(scope="module")
def op4(sphere4):
    return _operator(*sphere4)


@pytest.fixture(scope="module")
def fast4(op4):
    return ef.fast_solver(*op4, 150)


def test_sphere3_matches_dense_lapack(op3):
    L, mass = op3
    for k in (50, 100):
        evals, evecs = ef.fast_solver(L, mass, k)
        assert evals.shape == (k,) and evecs.shape == (L.shape[0], k)
        assert _rel(evals, _dense_evals(L, mass, k)) <= 1e-9


def test_sphere4_matches_reference_with_small_residuals(op4, fast4):
    L, mass = op4
    evals, evecs = fast4
    ref = np.sort(reference_solver(L, mass, 150)[0])
    assert _rel(evals, ref) <= 1e-9
    assert np.all(np.diff(evals) >= 0)
    residual, ortho = quality(L, mass, evals, evecs)
    assert residual <= 1e-8
    assert ortho <= 1e-10


def test_sphere_shells_have_the_continuous_multiplicities(fast4):
    """Unit-area sphere: lambda = 4 pi l (l + 1) with multiplicity 2l + 1 (l = 1, 2 stay exact under I_h)."""
    evals = fast4[0]
    assert abs(evals[0]) < 1e-8
    start = 1
    for l in range(1, 8):
        shell = evals[start:start + 2 * l + 1]
        exact = 4 * np.pi * l * (l + 1)
        assert np.all(np.abs(shell / exact - 1) < 0.03), l  # discretisation error ~2 % at l = 7
        if l <= 2:  # irreducible icosahedral representations: exactly degenerate
            assert np.ptp(shell) <= 1e-9 * exact, l
        assert evals[start + 2 * l + 1] > shell.max() * (1 + 0.1 / l), l  # a real gap to the next shell
        start += 2 * l + 1


def test_deterministic_for_a_seed_and_seed_independent(op3):
    L, mass = op3
    a = ef.fast_solver(L, mass, 60, seed=3)
    b = ef.fast_solver(L, mass, 60, seed=3)
    c = ef.fast_solver(L, mass, 60, seed=4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert _rel(a[0], c[0]) <= 1e-10
    # Same invariant subspace: the M-projector onto the first 49 (a whole number of shells) agrees.
    Pa, Pc = a[1][:, :49], c[1][:, :49]
    overlap = Pa.T @ (mass[:, None] * Pc)
    assert np.allclose(np.linalg.svd(overlap, compute_uv=False), 1.0, atol=1e-8)


def test_eigenvalues_scale_with_the_inverse_area(sphere3):
    """Scaling the mesh by c scales L by 1 and M by c^2: lambda -> lambda / c^2, M-orthonormal vectors by 1 / c.

    The shifts are set from the area, so this also exercises them away from the unit-area convention.
    """
    V, F = sphere3
    V, _, _ = normalize_unit_area(V, F)
    L, mass = cotangent_laplacian(V, F)
    c = 3.0
    L3, mass3 = cotangent_laplacian(c * V, F)
    e1, U1 = ef.fast_solver(L, mass, 60)
    e3, U3 = ef.fast_solver(L3, mass3, 60)
    assert _rel(e3 * c**2, e1) <= 1e-9
    # Same subspace of the first 49 pairs (whole shells), vectors scaled by 1 / c.
    overlap = (c * U3[:, :49]).T @ (mass[:, None] * U1[:, :49])
    assert np.allclose(np.linalg.svd(overlap, compute_uv=False), 1.0, atol=1e-8)


def test_two_disjoint_spheres_have_two_zero_eigenvalues():
    V1, F1 = icosphere(3)
    V2, F2 = icosphere(3)
    V = np.concatenate([V1, 0.7 * V2 + [5.0, 0.0, 0.0]])
    F = np.concatenate([F1, F2 + len(V1)])
    L, mass = _operator(V, F)
    evals, evecs = ef.fast_solver(L, mass, 80)
    assert np.all(np.abs(evals[:2]) < 1e-8) and evals[2] > 1.0
    assert _rel(evals, _dense_evals(L, mass, 80)) <= 1e-9
    residual, ortho = quality(L, mass, evals, evecs)
    assert residual <= 1e-8 and ortho <= 1e-10
    # Each null vector is constant on each component.
    comp = np.r_[np.zeros(len(V1)), np.ones(len(V2))]
    for v in evecs[:, :2].T:
        assert np.ptp(v[comp == 0]) < 1e-6 * np.abs(v).max() and np.ptp(v[comp == 1]) < 1e-6 * np.abs(v).max()


def test_tiny_mesh_uses_lapack_and_clamps_nothing():
    L, mass = _operator(*icosphere(1))  # 42 vertices: a Krylov basis would not be smaller than n
    evals, evecs = ef.fast_solver(L, mass, 41)
    assert _rel(evals, _dense_evals(L, mass, 41)) <= 1e-9
    assert quality(L, mass, evals, evecs)[1] <= 1e-10


def test_a_missed_eigenvalue_is_caught_by_the_inertia_count(op3, monkeypatch):
    """A pair dropped from the Krylov basis' output is refused at the cut's inertia count. (Dropping pair 10 of a
    sphere shell instead, the refinement's inverse iteration, which amplifies low frequencies, brought part of it
    back on one BLAS thread with factors in the reused elimination order, and the residual check refused first.)"""
    lanczos = ef._lanczos

    def drop_one(*args, **kwargs):
        Y, theta = lanczos(*args, **kwargs)
        return np.delete(Y, 30, axis=1), np.delete(theta, 30)

    monkeypatch.setattr(ef, "_lanczos", drop_one)
    with pytest.raises(NumericalError, match="eigenvalues lie below"):
        ef.fast_solver(*op3, 50)


def test_a_converged_run_ending_inside_a_cluster_is_not_yet_wanted():
    """k + 1 converged pairs are not enough while the last of them share a value: the cut needs a gap after the k-th
    (the sphere's shells at k = 50 ended one run with lambda_50 = lambda_51 and failed certification)."""
    sigma, k = 0.5, 3
    lam = np.array([1.0, 2.0, 3.0, 3.0, 3.0 * (1 + 1e-9), 4.0, 5.0])
    theta = 1.0 / (lam - sigma)
    converged = np.ones(len(lam), bool)
    converged[5:] = False
    sel, done = ef._wanted(theta, converged, sigma, 0, k)
    assert sel is None and done == 5
    converged[5] = True
    sel, done = ef._wanted(theta, converged, sigma, 0, k)
    np.testing.assert_array_equal(np.sort(lam[sel]), lam[:6])
    assert ef._cut(lam[sel], k)[0] == 5


def test_unmet_tolerances_raise(op3, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(ef, "RESIDUAL_TOL", 1e-30)
        with pytest.raises(NumericalError, match="residual"):
            ef.fast_solver(*op3, 50)
    with monkeypatch.context() as m:
        m.setattr(ef, "KRYLOV_TOL", 1e-30)
        with pytest.raises(NumericalError, match="did not converge"):
            ef.fast_solver(*op3, 50)


BACKENDS = ["superlu"] + (["cholmod"] if ef._cholmod_ldl is not None else [])


def test_backend_is_cholmod_exactly_when_scikit_sparse_imports():
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        assert ef.BACKEND == "superlu"
    else:
        assert ef.BACKEND == "cholmod"


@pytest.mark.parametrize("backend", BACKENDS)
def test_factor_inertia_matches_dense_eigenvalue_counts(op3, backend, monkeypatch):
    """Sylvester: the negative pivots of L - s M count the dense eigenvalues below s, at interior shifts too."""
    monkeypatch.setattr(ef, "BACKEND", backend)
    L, mass = op3
    dense = _dense_evals(L, mass, 200)
    x = np.random.default_rng(1).standard_normal(L.shape[0])
    # A negative shift like the refinement's (-0.63) and three in gaps of the spectrum, interior ones included;
    # SuperLU's factors also in the elimination order of the first (as the solver's refinement and certification).
    first = None
    for s in (-0.6, 0.5 * (dense[15] + dense[16]), 0.5 * (dense[120] + dense[121]), 1.3 * dense[77]):
        A = ef._shifted(L, mass, s)
        for order in ((None,) if first is None or backend == "cholmod" else (None, first.order)):
            solve, negatives = ef._factor(A, s, "test", order)
            assert negatives == np.count_nonzero(dense < s), s
            assert np.linalg.norm(solve(A @ x) - x) <= 1e-8 * np.linalg.norm(x)
        if first is None:
            first = solve


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_inaccurate_shift_factor_is_replaced_at_a_nearby_shift(op3, backend, monkeypatch):
    """Where the shift's test solve shows a backward error above SHIFT_BACKWARD (forced: solves of the first factor
    perturbed by 1e-6 relative), the Lanczos shift moves by SHIFT_STEP and the pairs are those of dense LAPACK; where
    no factor is accurate enough the most accurate is kept; an accurate first factor keeps sigma."""
    monkeypatch.setattr(ef, "BACKEND", backend)
    L, mass = op3
    real, shifts = ef._factor, []

    def first_inaccurate(A, shift, what, order=None):
        solve, negatives = real(A, shift, what, order)
        if what == "shift":
            shifts.append(shift)
        if what == "shift" and len(shifts) == 1:
            noisy = lambda b: solve(b) * (1 + 1e-6 * np.cos(np.arange(len(b))).reshape((-1,) + (1,) * (b.ndim - 1)))
            return noisy, negatives
        return solve, negatives

    monkeypatch.setattr(ef, "_factor", first_inaccurate)
    sigma = ef.SHIFT_FRACTION * 4.0 * np.pi * 100 / mass.sum()
    taken, solve, negatives = ef._shift_factor(L, mass, sigma)
    assert shifts == [sigma, sigma * ef.SHIFT_STEP] and taken == shifts[-1]
    assert negatives == np.count_nonzero(_dense_evals(L, mass, 200) < taken)
    shifts.clear()
    evals, evecs = ef.fast_solver(L, mass, 100)
    assert len(shifts) == 2
    assert _rel(evals, _dense_evals(L, mass, 100)) <= 1e-9
    residual, ortho = quality(L, mass, evals, evecs)
    assert residual <= ef.RESIDUAL_TOL and ortho <= ef.ORTHO_TOL
    shifts.clear()
    monkeypatch.setattr(ef, "SHIFT_BACKWARD", 0.0)  # none accepted: all tries, the most accurate (an exact one) kept
    taken, _, _ = ef._shift_factor(L, mass, sigma)
    assert shifts == [sigma * ef.SHIFT_STEP ** i for i in range(ef.SHIFT_TRIES)] and taken != sigma
    monkeypatch.setattr(ef, "_factor", real)
    monkeypatch.setattr(ef, "SHIFT_BACKWARD", 1e-13)
    assert ef._shift_factor(L, mass, sigma)[0] == sigma


def test_superlu_path_matches_dense_lapack(op3, monkeypatch):
    """The fallback without scikit-sparse gives the same certified pairs."""
    monkeypatch.setattr(ef, "BACKEND", "superlu")
    L, mass = op3
    evals, evecs = ef.fast_solver(L, mass, 100)
    assert _rel(evals, _dense_evals(L, mass, 100)) <= 1e-9
    residual, ortho = quality(L, mass, evals, evecs)
    assert residual <= 1e-8 and ortho <= 1e-10


def test_arguments_are_validated(op3):
    L, mass = op3
    n = L.shape[0]
    with pytest.raises(ParameterError, match="k"):
        ef.fast_solver(L, mass, n)
    with pytest.raises(ParameterError, match="k"):
        ef.fast_solver(L, mass, 0)
    with pytest.raises(ParameterError, match="mass"):
        ef.fast_solver(L, -mass, 10)
    with pytest.raises(ParameterError, match="L"):
        ef.fast_solver(L.toarray(), mass, 10)


@pytest.mark.parametrize("name", ["sorted-x", "random"])
def test_vertex_order_permutes_the_eigenvectors_and_nothing_else(sphere4, name):
    """Same certified eigenvalues; the eigenvectors, put back in the first order, are the same ones."""
    V, F = sphere4
    V = _bumped(V)
    L, mass = _operator(V, F)
    order = VERTEX_ORDERS[name](V)
    evals, evecs = ef.fast_solver(L, mass, 100)
    evals_p, evecs_p = ef.fast_solver(*_operator(*_reordered(V, F, order)), 100)
    assert _rel(evals_p, evals) <= 1e-9
    back = np.empty_like(evecs_p)
    back[order] = evecs_p
    # Each eigenvector of an isolated eigenvalue is the same up to sign (error <~ residual / gap).
    overlap = np.abs(np.einsum("ij,ij,i->j", evecs, back, mass))
    gap = np.minimum(np.diff(evals, prepend=-np.inf), np.diff(evals, append=np.inf)) / np.maximum(evals, 1.0)
    isolated = gap > 1e-3
    assert isolated.sum() >= 50
    assert np.all(np.abs(overlap[isolated] - 1) <= 1e-8)
    assert quality(L, mass, evals, back)[0] <= 1e-9


def test_the_shuffled_factor_does_not_depend_on_the_vertex_order(sphere4):
    """After fast_solver's seeded shuffle, SuperLU's MMD factor has about the same fill for every input order."""
    V, F = sphere4

    def fill(name):
        L, mass = _operator(*_reordered(V, F, VERTEX_ORDERS[name](V)))
        order = np.random.default_rng(0).permutation(L.shape[0])
        A = (L - 100.0 * sp.diags(mass)).tocsc()[order][:, order].tocsc()
        lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        return lu.L.nnz + lu.U.nnz

    fills = [fill(name) for name in VERTEX_ORDERS]
    assert max(fills) <= 1.15 * min(fills), fills


def _count_expansions(monkeypatch):
    calls = []
    expand = ef._expanded_rayleigh_ritz

    def spy(*args):
        calls.append(len(args[-1]))
        return expand(*args)

    monkeypatch.setattr(ef, "_expanded_rayleigh_ritz", spy)
    return calls


def test_pairs_missing_the_residual_bound_are_refined_not_rejected(sphere3, monkeypatch):
    """A refinement factor far below 0 damps less, leaving pairs 3x outside the bound, as on real meshes.

    Pairs then miss from REFINE_SHIFT ~100 on, and the expansion brings them inside up to ~5000.
    """
    V, F = sphere3
    L, mass = _operator(_bumped(V), F)
    monkeypatch.setattr(ef, "REFINE_SHIFT", 1000.0)

    def no_expansion(L, mass, solve0, evals, Phi, LPhi, miss):
        return evals, Phi, LPhi

    with monkeypatch.context() as m:  # the case is forced: without the expansion the pairs are rejected
        m.setattr(ef, "_expanded_rayleigh_ritz", no_expansion)
        with pytest.raises(NumericalError, match="residual"):
            ef.fast_solver(L, mass, 100)
    calls = _count_expansions(monkeypatch)
    evals, evecs = ef.fast_solver(L, mass, 100)
    assert len(calls) == 1 and calls[0] > 0
    assert _rel(evals, _dense_evals(L, mass, 100)) <= 1e-9
    residual, ortho = quality(L, mass, evals, evecs)
    assert residual <= 1e-9 and ortho <= 1e-10


@pytest.mark.slow
@needs_tosca
def test_every_tosca_mesh_is_certified(monkeypatch):
    """All 81 TOSCA meshes certify without the reference fallback. Which mesh, if any, needs the expanded
    Rayleigh-Ritz depends on rounding (8_gorilla_03 did in nested-dissection order, none in the shuffled one);
    the forced-miss test above covers that path."""
    import igl

    calls = _count_expansions(monkeypatch)
    for f in sorted(TOSCA.glob("*.off")):
        V, F = igl.read_triangle_mesh(str(f))
        L, mass = _operator(np.asarray(V, float), np.asarray(F, np.int64))
        evals, evecs = ef.fast_solver(L, mass, 300)
        residual, ortho = quality(L, mass, evals, evecs)
        assert residual <= 1e-9 and ortho <= 1e-10, f.name
    print(f"expanded Rayleigh-Ritz on {len(calls)} of 81 meshes")


def test_a_null_space_at_the_rounding_floor_is_certified(sphere3, monkeypatch):
    """A sliver (one edge shortened ten million times) gives cotangent weights of 1e7, whose rounding leaves
    lambda_0 a residual far above RESIDUAL_TOL that no float64 solver can remove (SHREC'11's T132 at 6.7e4): the
    fast solver accepts it up to the rounding floor, agreeing with the reference, and only up to there. (Shortened
    a million times, the residual, 1e-9 to 1e-8 by seed and BLAS threads, was sometimes refined below the bound.)"""
    V, F = sphere3
    V = _bumped(V)
    u, v = F[0, 0], F[0, 1]
    V[v] = V[u] + 1e-7 * (V[v] - V[u])
    L, mass = _operator(V, F)
    assert L.diagonal().max() > 1e7
    with monkeypatch.context() as m:  # the case is forced: without the floor the null space is rejected
        m.setattr(ef, "_rounding_floor", lambda L, mass, evals, Phi: np.zeros(len(evals)))
        with pytest.raises(NumericalError, match=r"residual .* \(pair 0;"):
            ef.fast_solver(L, mass, 20)
    evals, evecs = ef.fast_solver(L, mass, 20)
    ref_evals, ref_evecs = reference_solver(L, mass, 20)
    residual, ortho = quality(L, mass, evals, evecs)
    ref_residual, _ = quality(L, mass, ref_evals, ref_evecs)
    # Each eigenvalue is within its residual of the truth (lambda_0: -3.9e-9 and -2.0e-9 here; the others 1e-12).
    assert _rel(evals, np.sort(ref_evals)) <= residual + ref_residual
    # Neither solver gets lambda_0 below RESIDUAL_TOL; both residuals are roundings well inside the floor (the fast
    # solver's 1.6e-8 to 6.6e-8 by seed and Lanczos threshold, the reference's 1.5e-8; the floor 5.6e-7).
    assert ref_residual > 1e-9 and ortho <= 1e-11
    floor = ef._rounding_floor(L, mass, evals[:1], evecs[:, :1])[0]
    assert max(residual, ref_residual) < 0.2 * floor < 1e-6


def test_measured_quality_is_that_of_the_returned_pairs(op4, monkeypatch):
    """What the certification measured (in the shuffled order) is checks.quality of the pairs returned: the caller
    records it instead of computing it again."""
    import owks_cli.core.spectral.eigen as eigen

    L, mass = op4
    evals, evecs, (residual, ortho) = ef.measured_solver(L, mass, 150)
    want_residual, want_ortho = quality(L, mass, evals, evecs)
    assert residual == pytest.approx(want_residual, rel=1e-3)
    assert abs(ortho - want_ortho) <= 1e-13 and ortho <= ef.ORTHO_TOL
    assert np.array_equal(evals, ef.fast_solver(L, mass, 150)[0])

    def not_again(*args):
        raise AssertionError("quality computed again")

    monkeypatch.setattr(eigen, "quality", not_again)
    res = eigen.eigenpairs(L, mass, k=150, solver="fast")
    assert (res.residual, res.orthogonality) == (residual, ortho)
    with pytest.raises(AssertionError, match="again"):  # the reference solver measures nothing itself
        eigen.eigenpairs(L, mass, k=20, solver="reference")


def test_the_refinement_selection_changes_the_work_not_the_pairs(op4, fast4, monkeypatch):
    """Only the Ritz pairs above REFINE_ABOVE take the inverse-iteration step: stepping every pair (the bound at 0)
    gives the same eigenvalues and equally certified pairs, with more solves."""
    L, mass = op4
    calls = []
    real = ef._block_solve
    monkeypatch.setattr(ef, "_block_solve", lambda solve, R: calls.append(R.shape[1]) or real(solve, R))
    selective = ef.measured_solver(L, mass, 150)
    monkeypatch.setattr(ef, "REFINE_ABOVE", 0.0)
    everything = ef.measured_solver(L, mass, 150)
    assert len(calls) == 2 and calls[0] < calls[1] and calls[1] >= 151  # pairs stepped: 1 of 169 here, then all
    np.testing.assert_array_equal(selective[0], fast4[0])
    assert _rel(selective[0], everything[0]) <= 1e-12
    for _, _, (residual, ortho) in (selective, everything):
        assert residual <= ef.RESIDUAL_TOL and ortho <= ef.ORTHO_TOL


def test_the_second_pass_skips_the_old_basis_only_while_the_sketch_allows(op4, fast4, monkeypatch):
    """Every pass over the whole basis (ORTHO_SKIP = 0) gives the same pairs; never one (the sketch ignored) loses the
    orthogonality that the Krylov recurrence assumes, and the solver refuses rather than return wrong pairs."""
    L, mass = op4
    monkeypatch.setattr(ef, "ORTHO_SKIP", 0.0)
    evals, evecs = ef.fast_solver(L, mass, 150)
    assert _rel(fast4[0], evals) <= 1e-12
    residual, ortho = quality(L, mass, *fast4)
    assert residual <= 1e-9 and ortho <= 1e-10
    monkeypatch.setattr(ef, "ORTHO_SKIP", np.inf)
    with pytest.raises(NumericalError):
        ef.fast_solver(L, mass, 150)


@pytest.mark.parametrize("rank", [8, 5])
def test_block_orthonormalisation_spans_the_block_with_orthonormal_rows(rank):
    """Cholesky QR (full rank) and its Householder fallback (a block of rank 5 in 8 rows: Cholesky's pivots vanish)
    both give orthonormal rows with ``W = R^T Qt``, R upper triangular; at full rank the same rows as Householder QR
    up to signs."""
    rng = np.random.default_rng(3)
    W = rng.standard_normal((rank, 2000)) * np.geomspace(1, 1e-3, rank)[:, None]  # rows of unequal length
    W = rng.standard_normal((8, rank)) @ W
    Qt, R = ef._orthonormal_rows(W)
    assert Qt.shape == (8, 2000) and R.shape == (8, 8)
    assert np.abs(Qt @ Qt.T - np.eye(8)).max() <= 1e-14
    assert np.abs(R.T @ Qt - W).max() <= 1e-13 * np.abs(W).max()
    assert np.array_equal(R, np.triu(R))
    if rank == 8:
        Q, _ = np.linalg.qr(W.T)
        signs = np.sign(np.sum(Q.T * Qt, axis=1))
        assert np.abs(Q.T * signs[:, None] - Qt).max() <= 1e-10


def test_residuals_are_the_plain_formulas():
    """The compiled one-pass residuals against numpy's expressions of docs/method.md §3's residual and of
    ``||M^{-1/2} (L phi - lambda M phi)||``; a shape mismatch is refused before the loop (it checks no bounds)."""
    rng = np.random.default_rng(5)
    n, p = 300, 7
    Phi, LPhi = rng.standard_normal((n, p)), rng.standard_normal((n, p))
    evals, mass = rng.uniform(-0.5, 40.0, p), rng.uniform(0.1, 2.0, n)
    R = LPhi - mass[:, None] * Phi * evals
    expected = np.linalg.norm(R, axis=0) / (np.maximum(np.abs(evals), 1.0)
                                           * np.linalg.norm(mass[:, None] * Phi, axis=0))
    residual, rnorm = ef._residuals(mass, evals, Phi, LPhi)
    np.testing.assert_allclose(residual, expected, rtol=1e-13)
    np.testing.assert_allclose(rnorm, np.linalg.norm(R / np.sqrt(mass)[:, None], axis=0), rtol=1e-13)
    with pytest.raises(ParameterError, match="residuals"):
        ef._residuals(mass[:-1], evals, Phi, LPhi)
