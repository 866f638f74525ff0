"""Fast certified solver for the k smallest pairs of ``L phi = lambda M phi`` (docs/method.md §3).

Method: block Lanczos, its basis kept within ~1e-8 of orthogonal (a second Gram-Schmidt pass over the whole basis
where a random sketch shows it needed, docs/method.md §3), on the shift-inverted operator
``S = M^{1/2} (L - sigma M)^{-1} M^{1/2}`` (symmetric, so Euclidean BLAS-3 Gram-Schmidt suffices), using one
sparse LDL^T-type factorisation at an interior shift ``sigma = SHIFT_FRACTION * 4 pi k / area`` (Weyl's
estimate of lambda_k; moved by 2 % where that factor's solves are inaccurate, :func:`_shift_factor`). An interior
shift maps both ends of [0, lambda_k] to the largest ``|theta|``, which converges in a smaller basis than the
reference's shift near 0, where lambda_k's neighbours crowd at theta ~ 0. The Ritz vectors whose residual is not
already well inside the bound (at 9.5k vertices a tenth of them, mostly the lowest; at n = 1e5 nearly all) then get
one block inverse-iteration step with a second, positive-definite factor near 0 (it removes the high-frequency
solve errors that dominate the residual of pairs far from sigma), followed by a Rayleigh-Ritz on the pencil; a
third factorisation at the cut certifies completeness. Should some pairs still miss the residual bound, a
Rayleigh-Ritz on the basis enlarged by their inverse-iteration corrections refines them before the certification.
Not spectrum slicing (two shifts, two half-size bases): each slice needs a basis of ~3x its pairs
instead of ~1.9x (9.6k vertices, k = 300: 1000 basis vectors in all instead of 592, Lanczos 2.4 s
instead of 1.6 s).

Certification (the result is returned only if all of these hold, otherwise NumericalError):

1. Completeness below sigma: the factor of ``L - sigma M`` is taken without off-diagonal pivoting, so by
   Sylvester's law of inertia its negative pivots count the eigenvalues below sigma; the Lanczos loop does
   not stop before it holds exactly that many converged Ritz values below sigma.
2. Completeness up to the cut: the returned pairs end at a cut ``tau`` placed in a gap between converged
   Ritz values after the k-th; a second factorisation of ``L - tau M`` must have exactly as many negative
   pivots as there are converged pairs below tau (and a test solve with it must be accurate, so the
   pivots are those of a nearby matrix).
3. Accuracy: the residuals ``||L phi - lambda M phi|| / (max(|lambda|, 1) ||M phi||)`` of every pair below
   tau, computed directly, are <= ``RESIDUAL_TOL`` or at most the rounding error of their own computation
   (:func:`_rounding_floor`: no float64 solver can do better there), and ``|Phi^T M Phi - I| <= ORTHO_TOL``; and the
   Frobenius norm of the residual matrix ``M^{-1/2} (L Phi - M Phi Lambda)`` is below ``tau - lambda_last``,
   so (Kahan's theorem) the pairs below tau match the true eigenvalues below tau one to one, each within
   that norm.

Factorisations (:data:`BACKEND`): CHOLMOD's simplicial LDL^T from scikit-sparse when it is importable, else
SuperLU; both pivot only on the diagonal, which the inertia counts need. CHOLMOD comes first: at n = 1e5, k = 300,
on one core, its solves take ~5.6 ms per column against SuperLU's own ~8.4 ms (the factorisations ~0.7 s either
way), the whole solve ~15.9 s against ~19.3 s. SuperLU's factor is solved by owks's compiled sweep
(:mod:`owks_cli.core.spectral.triangular`, ~1.5x faster than SuperLU's own solve from 9.4k to 164k vertices; not
timed against CHOLMOD). For SuperLU the vertices are first shuffled, once, by a seeded random permutation: SuperLU's
MMD_AT_PLUS_A ordering takes 33-41 s per factor on a 41k-vertex loop-subdivided sphere in its subdivision order and
under a second after a shuffle, and a symmetric permutation changes neither the eigenvalues nor the inertia; the
first factor's elimination order then serves the other factors.

A block method finds at most ``BLOCK`` copies of an exactly multiple eigenvalue; a larger multiplicity
makes check 1 or 2 fail (NumericalError) rather than silently drop a pair.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from owks_cli.core.compiled import compiled
from owks_cli.core.spectral.checks import gram_deviation
from owks_cli.core.spectral.triangular import TriangularSolve
from owks_cli.errors import NumericalError, ParameterError, check_array

try:  # optional: scikit-sparse (CHOLMOD); its solves are ~1.5x faster than SuperLU's own at n = 1e5
    from sksparse.cholmod import CholmodError
    from sksparse.cholmod import cholesky as _cholmod_ldl
except ImportError:
    _cholmod_ldl = None

#: Sparse factorisation used by :func:`fast_solver`: "cholmod" (simplicial LDL^T, when scikit-sparse is
#: importable) or "superlu" (scipy); chosen at import, may be set to "superlu" to force that path.
BACKEND = "cholmod" if _cholmod_ldl is not None else "superlu"

#: Lanczos block size: a multiple of the cache line, at least the icosahedral irreps' largest dimension (5).
BLOCK = 8
#: Stop criterion of a Ritz pair of S: ||S y - theta y|| <= KRYLOV_TOL |theta|.
KRYLOV_TOL = 1e-10
#: The second Gram-Schmidt pass of a Lanczos step covers only the last two blocks when the new block's estimated loss of
#: orthogonality to the basis, ``||Q^T w|| / ||w||`` per column, is at most this (else every basis vector): below
#: semi-orthogonality's sqrt(eps) ~ 1.5e-8, and above the 1.3e-9 that a 41k-vertex operator's rounding alone leaves
#: after a full pass (that mesh takes the full pass on 34 of 72 steps at 1e-8, on 63 at 1e-9; docs/method.md §3).
ORTHO_SKIP = 1e-8
#: Random combinations of the basis vectors that estimate that loss: each gives ``N(0, ||Q^T w||^2)``, so with 8 an
#: estimate below a tenth of the true loss has a chance of 1e-7 (chi-squared with 8 degrees below 0.08).
PROBES = 8
#: Smallest ratio of Cholesky pivots for which a Lanczos block is orthonormalised by Cholesky QR
#: (:func:`_orthonormal_rows`); below it, Householder QR.
CHOLQR_MIN = 1e-5
#: First convergence check at this many basis vectors per wanted pair, later ones at most 1 / CHECK_EVERY apart.
#: A check (a dense eigh of the basis' size) costs about five Lanczos steps at k = 300; 30 SHREC'11 and TOSCA meshes
#: converge at 1.81-2.0 k (with 1.6 and 10 instead: 3.2 checks a mesh, 1.36 s a mesh against 1.29 s on 15 meshes).
CHECK_START = 1.85
CHECK_EVERY = 35
#: Acceptance of the final pairs (the residual of docs/method.md §3, see module docstring).
RESIDUAL_TOL = 1e-9
ORTHO_TOL = 1e-11
#: A cut tau needs a relative gap of at least this between the Ritz values on either side.
MIN_GAP = 1e-6
#: Fraction of Weyl's estimate 4 pi k / area of lambda_k where the shift sits.
SHIFT_FRACTION = 0.6
#: The shift's factor is accepted when a test solve's normwise backward error
#: ``||A x - b|| / (||A||_inf ||x|| + ||b||)`` is at most this (~450 u); else the shift moves by a factor SHIFT_STEP,
#: up to SHIFT_TRIES factors in all (:func:`_shift_factor`). SHREC'11: 2 of 600 meshes above (1.5e-13, 1.0e-13;
#: median 2.2e-16), TOSCA: 1 of 81 (2.2e-13).
SHIFT_BACKWARD = 1e-13
SHIFT_STEP = 1.02
SHIFT_TRIES = 3
#: Ritz pairs of the Lanczos basis with a residual (docs/method.md §3) above this get a step of inverse iteration
#: before the Rayleigh-Ritz step; the others already meet RESIDUAL_TOL with this margin.
REFINE_ABOVE = 0.1 * RESIDUAL_TOL
#: Shift of the refinement factor, in units of -4 pi / area (Weyl's lambda_1): close to 0 for the null space,
#: far enough for a well-conditioned positive-definite factor.
REFINE_SHIFT = 0.05


def fast_solver(L: sp.spmatrix, mass: np.ndarray, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest pairs of ``L phi = lambda M phi``, ascending, M-orthonormal and certified complete.

    Same contract as :func:`owks_cli.core.spectral.eigen.reference_solver`; see the module docstring for the method
    and the certification.

    Parameters
    ----------
    L : (n, n) sparse symmetric positive semi-definite matrix
    mass : (n,) float array, > 0, diagonal of M
    k : int, 1 <= k < n
    seed : int
        Seeds the random start block; the result is deterministic for a seed (and a BLAS thread count).

    Returns
    -------
    evals : (k,) float array, ascending
    evecs : (n, k) float array, ``evecs.T @ (mass[:, None] * evecs) = I``

    Raises
    ------
    ParameterError
        On malformed arguments.
    NumericalError
        When the pairs cannot be certified (the caller may fall back to the reference solver).
    """
    return measured_solver(L, mass, k, seed)[:2]


def measured_solver(L: sp.spmatrix, mass: np.ndarray, k: int,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray, tuple[float, float] | None]:
    """:func:`fast_solver`'s pairs and what its certification measured of them: the largest residual and
    ``max |Phi^T M Phi - I|`` of the k returned pairs, as :func:`owks_cli.core.spectral.checks.quality` defines them
    (None where LAPACK solved a small problem without certification)."""
    L, mass, k = _validated(L, mass, k)
    if 3 * k + 2 * BLOCK >= L.shape[0]:
        return *_dense(L, mass, k), None
    if BACKEND == "cholmod":  # CHOLMOD orders each factor itself (AMD), whatever the vertex order
        return _certified_pairs(L, mass, k, seed)
    # SuperLU's MMD ordering is slow on some vertex orders (a loop-subdivided sphere in subdivision order:
    # 162 s for the whole solve at 41k vertices), fast on a shuffled one whatever the input order was.
    # An ordering of owks's own (nested dissection, kept by all factors) is as robust but slower than the
    # shuffle: TOSCA 4.3k vertices 0.96 s vs 0.78 s per mesh, 10k 1.95 vs 1.86 s, 41k in subdivision order
    # 10.6 vs 9.9 s (one core, k = 300).
    order = np.random.default_rng(seed).permutation(L.shape[0])
    evals, Phi, measured = _certified_pairs(L[order][:, order].tocsc(), mass[order], k, seed)
    evecs = np.empty_like(Phi)
    evecs[order] = Phi
    return evals, evecs, measured


def _certified_pairs(L: sp.csc_matrix, mass: np.ndarray, k: int,
                     seed: int) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """:func:`measured_solver` on validated arguments, in the vertex order the factors get (see :func:`_factor`)."""
    n = L.shape[0]
    d = np.sqrt(mass)
    sigma, solve, below_sigma = _shift_factor(L, mass, SHIFT_FRACTION * 4.0 * np.pi * k / float(mass.sum()))
    # S on a (b, n) block of rows; SuperLU's sweep scales and transposes in its first and last pass.
    op = (functools.partial(solve.scaled_rows, d=d) if isinstance(solve, TriangularSolve)
          else lambda Xt: np.ascontiguousarray((d[:, None] * solve(d[:, None] * Xt.T)).T))
    Y, theta = _lanczos(op, n, k, sigma, below_sigma, seed)
    # The Ritz vectors span the wanted subspace, but some pairs, mostly far from sigma (small |theta|), carry solve
    # errors in high frequencies, which L amplifies in the residual (docs/method.md §3's, floor 1, is strictest for
    # lambda ~ 0). One step of inverse iteration with a positive-definite factor near 0 damps each high frequency
    # lambda_j by |lambda - s| / lambda_j; Rayleigh-Ritz on the pencil then separates the pairs. Only the pairs whose
    # residual is above REFINE_ABOVE take the step: 7 to 79 of 305 on 24 SHREC'11 meshes, 7 to 212 on 21 TOSCA ones.
    order = np.argsort(1.0 / theta)  # lambda = sigma + 1 / theta, ascending
    B = np.ascontiguousarray(Y[:, order] / d[:, None])
    del Y
    LB = L @ B
    rough = np.flatnonzero(_residuals(mass, sigma + 1.0 / theta[order], B, LB)[0] > REFINE_ABOVE)
    elimination = solve.order if isinstance(solve, TriangularSolve) else None  # for the other two factors
    s0 = -REFINE_SHIFT * 4.0 * np.pi / float(mass.sum())
    solve0, _ = _factor(_shifted(L, mass, s0), s0, "refinement", elimination)
    if len(rough):
        X = _block_solve(solve0, mass[:, None] * B[:, rough])
        # Unit M-norm, as the other columns: the step scales pair i by ~1 / (lambda_i - s); on SHREC'11's T258
        # (cotangent weights up to 4e4) the largest residual is 2.2e-9 scaled, 5.3e-9 unscaled.
        X /= np.sqrt(np.einsum("ij,ij,i->j", X, X, mass))
        B[:, rough] = X
        LB[:, rough] = L @ X
    evals, Phi, LPhi = _rayleigh_ritz(L, mass, B, LB)
    del B, LB
    residual, rnorm = _residuals(mass, evals, Phi, LPhi)
    bound = _accepted(L, mass, evals, Phi, residual)
    miss = np.flatnonzero(residual > bound)
    if len(miss):
        # On some real meshes pairs miss the bound by up to 20x (2 of 100 FAUST meshes, 1 of 154 others;
        # 179 pairs of TOSCA's 8_gorilla_03 by up to 7x): their errors lie in frequencies one step barely
        # damps. This costs a fraction of the reference the caller would fall back to.
        evals, Phi, LPhi = _expanded_rayleigh_ritz(L, mass, solve0, evals, Phi, LPhi, miss)
        residual, rnorm = _residuals(mass, evals, Phi, LPhi)
        bound = _accepted(L, mass, evals, Phi, residual)
    count, tau = _cut(evals, k)
    G = _certify(L, mass, evals[:count], Phi[:, :count], residual[:count], bound[:count], rnorm[:count], tau,
                elimination)
    # The caller's check of the k pairs (checks.quality: another L product and Gram matrix, ~55 ms at 9.5k x 300)
    # is this, row permutation aside: the residuals' values and the leading block of the Gram matrix.
    return evals[:k], np.ascontiguousarray(Phi[:, :k]), (float(residual[:k].max()), float(G[:k, :k].max()))


def _block_solve(solve, R: np.ndarray) -> np.ndarray:
    """``solve`` applied to R by blocks of BLOCK columns.

    SuperLU's multi-right-hand-side solve slows down per column beyond a few. The result is row-major
    although CHOLMOD returns column-major blocks: scipy's ``L @ X`` is ~10x slower on those at n = 1e5.
    """
    X = np.empty(R.shape)
    for i in range(0, R.shape[1], BLOCK):
        X[:, i:i + BLOCK] = solve(R[:, i:i + BLOCK])
    return X


def _sym(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + A.T)


def _rayleigh_ritz(L: sp.csc_matrix, mass: np.ndarray, B: np.ndarray, LB: np.ndarray | None = None):
    """Ritz pairs of the pencil (L, M) on span(B): ascending values, M-orthonormal vectors, L @ vectors (``LB``:
    ``L @ B`` where the caller has it)."""
    DB = np.sqrt(mass)[:, None] * B
    evals, Z = la.eigh(_sym(B.T @ (L @ B if LB is None else LB)), DB.T @ DB)  # DB.T @ DB: symmetric rank-k update
    B = B @ Z
    return evals, B, L @ B


def _expanded_rayleigh_ritz(L, mass, solve0, evals, Phi, LPhi, miss):
    """The len(evals) lowest Ritz pairs on span(Phi) enlarged by the corrections ``solve0(r_i)``, i in ``miss``.

    ``r_i = L phi_i - lambda_i M phi_i``; span(phi_i, solve0(r_i)) = span(phi_i, solve0(M phi_i)), so the
    enlarged space holds another inverse-iteration step of those pairs, and Rayleigh-Ritz picks the best
    combination (TOSCA's 8_gorilla_03, k = 300: residual 7.0e-9 -> 2.5e-10; a step replacing each phi_i by
    ``solve0(M phi_i)`` only reaches 8.7e-10, three of them 2.7e-10).

    Returns
    -------
    evals, Phi, LPhi : as :func:`_rayleigh_ritz`, len(evals) pairs
    """
    d = np.sqrt(mass)
    W = _block_solve(solve0, LPhi[:, miss] - mass[:, None] * Phi[:, miss] * evals[miss])
    for _ in range(2):  # M-orthogonal to Phi: classical Gram-Schmidt, twice is enough
        W -= Phi @ (Phi.T @ (mass[:, None] * W))
    # An M-orthonormal basis of what W adds, without directions it (nearly) lacks: a well-conditioned pencil.
    U, s, _ = la.svd(d[:, None] * W, full_matrices=False)
    W = U[:, s > 1e-8 * s[0]] / d[:, None]
    p = len(evals)
    evals, Phi, LPhi = _rayleigh_ritz(L, mass, np.hstack([Phi, W]))
    return evals[:p], Phi[:, :p], LPhi[:, :p]


def _residuals(mass, evals, Phi, LPhi) -> tuple[np.ndarray, np.ndarray]:
    """Per pair, with r = L phi - lambda M phi: ``||r|| / (max(|lambda|, 1) ||M phi||)`` (docs/method.md §3)
    and ``||M^{-1/2} r||``."""
    n, p = np.shape(Phi)
    if np.shape(LPhi) != (n, p) or np.shape(evals) != (p,) or np.shape(mass) != (n,):
        raise ParameterError(f"residuals: expected Phi and L Phi of one shape (n, p), p eigenvalues and n masses, got "
                             f"{np.shape(Phi)}, {np.shape(LPhi)}, {np.shape(evals)} and {np.shape(mass)}")
    evals = np.asarray(evals, float)
    r2, q2, m2 = _residual_sums(np.ascontiguousarray(LPhi, float), np.ascontiguousarray(Phi, float), evals,
                                np.asarray(mass, float), 1.0 / np.sqrt(mass))
    return np.sqrt(r2) / (np.maximum(np.abs(evals), 1.0) * np.sqrt(m2)), np.sqrt(q2)


@compiled(signatures=((("float64", 2, "C"),) * 2 + (("float64", 1, "C"),) * 3,), returns="UniTuple(f8[::1], 3)")
def _residual_sums(LPhi, Phi, evals, mass, inv_sqrt_mass):  # pragma: no cover (compiled; tested through _residuals)
    """Per column j, in one pass over the rows: the sums over i of ``r_ij^2``, ``(r_ij inv_sqrt_mass_i)^2`` and
    ``Phi_ij^2 mass_i^2``, ``r_ij = LPhi_ij - (Phi_ij evals_j) mass_i``.

    numpy's in-place passes over (n, p) temporaries (the same operations in the same order, so the same sums bit for
    bit) take 13 ms at 9.5k x 300 in isolation and ~20 ms inside a solve; this loop 2 ms.
    """
    n, p = Phi.shape
    r2 = np.zeros(p)
    q2 = np.zeros(p)
    m2 = np.zeros(p)
    for i in range(n):
        mi = mass[i]
        mm = mi * mi
        si = inv_sqrt_mass[i]
        for j in range(p):
            phi = Phi[i, j]
            r = LPhi[i, j] - (phi * evals[j]) * mi
            r2[j] += r * r
            q = r * si
            q2[j] += q * q
            m2[j] += phi * phi * mm
    return r2, q2, m2


def _rounding_floor(L: sp.csc_matrix, mass: np.ndarray, evals: np.ndarray, Phi: np.ndarray) -> np.ndarray:
    """Per pair, :func:`_residuals`'s residual that rounding alone leaves in computing ``L phi`` in float64:
    ``gamma_d || |L| |phi| || / (max(|lambda|, 1) ||M phi||)``, ``gamma_d = d u / (1 - d u)`` with d the most
    entries in a row of L (the classical bound on the rounding of d-term inner products).

    Large cotangent weights raise it above RESIDUAL_TOL for the null space: SHREC'11's T132 (diagonal up to
    6.7e4) has 3.0e-8 for lambda_0, whose exact constant eigenvector itself shows 3.1e-10 and the reference
    solver's 5.1e-10; the fast solver's 5.8e-9 there would otherwise fail RESIDUAL_TOL and send the mesh to the
    reference.
    """
    d = int(np.diff(L.indptr).max())
    gamma = d * np.finfo(float).eps / 2 / (1 - d * np.finfo(float).eps / 2)
    absL = abs(L)
    return gamma * np.linalg.norm(absL @ np.abs(Phi), axis=0) / (
        np.maximum(np.abs(evals), 1.0) * np.linalg.norm(mass[:, None] * Phi, axis=0))


def _accepted(L, mass, evals, Phi, residual) -> np.ndarray:
    """Per pair, the largest residual certification accepts: RESIDUAL_TOL, or the pair's rounding floor where that is
    larger (computed only for the pairs above RESIDUAL_TOL)."""
    bound = np.full(len(evals), RESIDUAL_TOL)
    over = np.flatnonzero(residual > RESIDUAL_TOL)
    if len(over):
        bound[over] = np.maximum(RESIDUAL_TOL, _rounding_floor(L, mass, evals[over], Phi[:, over]))
    return bound


def _validated(L, mass, k) -> tuple[sp.csc_matrix, np.ndarray, int]:
    if not sp.issparse(L) or L.ndim != 2 or L.shape[0] != L.shape[1]:
        got = f"{type(L).__name__} {getattr(L, 'shape', '')}"
        raise ParameterError(f"L: expected a square sparse matrix, got {got}")
    n = L.shape[0]
    mass = check_array("mass", mass, shape=(n,)).astype(float)
    if np.any(mass <= 0):
        raise ParameterError(f"mass: expected entries > 0, {int(np.sum(mass <= 0))} are not")
    if not isinstance(k, (int, np.integer)) or not 1 <= k < n:
        raise ParameterError(f"k: expected an int in [1, {n - 1}], got {k!r}")
    return sp.csc_matrix(L, dtype=float), mass, int(k)


def _dense(L: sp.csc_matrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Small problems (a Krylov basis would not be smaller than n): LAPACK on the symmetric form."""
    dinv = 1.0 / np.sqrt(mass)
    A = L.toarray() * dinv[:, None] * dinv[None, :]
    evals, Y = la.eigh(A, subset_by_index=[0, k - 1])
    return evals, np.ascontiguousarray(Y * dinv[:, None])


def _shifted(L: sp.csc_matrix, mass: np.ndarray, shift: float) -> sp.csc_matrix:
    """``L - shift M``, the matrix :func:`_factor` takes."""
    return (L - shift * sp.diags(mass)).tocsc()


def _factor(A: sp.csc_matrix, shift: float, what: str, order: np.ndarray | None = None):
    """Solver for ``A = L - shift M`` (:func:`_shifted`) from a sparse factor without off-diagonal pivots, and its
    count of negative pivots.

    Both backends factor ``P A P^T`` with a symmetric ordering and only diagonal pivots, so by Sylvester's law
    the signs of the pivots are the inertia of A. CHOLMOD's simplicial ``L D L^T`` never pivots (a zero pivot
    is an error) and chooses P (AMD). SuperLU chooses P by MMD on ``A + A^T``, or takes ``order`` (an earlier
    factor's :attr:`TriangularSolve.order`: the pattern of L - shift M is the same for every shift, so is MMD's
    order; reused, the two later factors take 0.31 / 0.31 s at 41k vertices, against 0.36 / 0.38 s) and, with
    ``diag_pivot_thresh=0``, computes ``L_u U``, ``U = D L_u^T``; if it had to pivot off the diagonal (an
    exactly zero pivot) we refuse to certify.

    Returns
    -------
    solve : callable, (n,) or (n, c) float array -> the solution of ``(L - shift M) x = b``
    negatives : int
    """
    failed = f"fast eigensolver: {what} factorisation of L - {shift:.6g} M"
    if BACKEND == "cholmod":
        try:
            f = _cholmod_ldl(A, mode="simplicial", ordering_method="amd")
        except CholmodError as exc:  # a zero pivot
            raise NumericalError(f"{failed} failed: {exc}") from exc
        D = f.D()
        if not np.all(np.isfinite(D)) or np.any(D == 0):
            raise NumericalError(f"{failed} has a zero or non-finite pivot")
        return f, int(np.count_nonzero(D < 0))
    if order is not None:
        A = A[order][:, order].tocsc()
    try:
        lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A" if order is None else "NATURAL", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
    except RuntimeError as exc:  # exactly singular
        raise NumericalError(f"{failed} failed: {exc}") from exc
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise NumericalError(f"{failed} needed pivoting")
    solve = TriangularSolve(lu, order)  # its pivots: lu.U converts SuperLU's storage again at each access
    return solve, int(np.count_nonzero(solve.diagonal < 0))


def _shift_factor(L: sp.csc_matrix, mass: np.ndarray, sigma: float):
    """The Lanczos shift and its factor (:func:`_factor`): ``sigma``, or where that factor is inaccurate (see
    SHIFT_BACKWARD), the first accurate one of ``sigma * SHIFT_STEP^i``, i < SHIFT_TRIES, else the most accurate.

    Without off-diagonal pivots, ``L - sigma M`` (indefinite) can have element growth in some elimination orders,
    and then every solve's error, which sets each Lanczos step's loss of orthogonality (docs/method.md §3): on a 40k
    geodesic sphere in random order the backward error 7.4e-13 comes with a loss of 2.2e-8 after each full Gram-Schmidt
    pass (above ORTHO_SKIP: the full pass on 66 of 72 steps, 8.7 s); at 1.02 sigma, 6.7e-15, 3.5e-9 and 34 of 72
    (6.7 s, one core). The test solve costs one sweep and one product with A.

    Returns
    -------
    sigma : float, the shift taken
    solve, negatives : its :func:`_factor`
    """
    best, order = None, None
    rng = np.random.default_rng(0)
    for attempt in range(SHIFT_TRIES):
        shift = sigma * SHIFT_STEP ** attempt
        A = _shifted(L, mass, shift)
        solve, negatives = _factor(A, shift, "shift", order)
        if isinstance(solve, TriangularSolve):
            order = solve.order  # the next shift's factor in the same elimination order
        b = rng.standard_normal(L.shape[0])
        x = solve(b)
        error = np.linalg.norm(A @ x - b) / (abs(A).sum(axis=1).max() * np.linalg.norm(x) + np.linalg.norm(b))
        if best is None or error < best[0]:
            best = (error, shift, solve, negatives)
        if error <= SHIFT_BACKWARD:
            break
    return best[1:]


def _lanczos(op, n: int, k: int, sigma: float, below_sigma: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Block Lanczos on the symmetric operator ``op`` until the wanted Ritz pairs have converged.

    Wanted: ``below_sigma`` converged pairs with lambda = sigma + 1/theta < sigma (all that exist) and,
    above sigma, an unbroken run of converged pairs long enough to reach k + 1 in total. ``op`` maps a
    (b, n) block of row vectors to the (b, n) block of their images.

    Returns
    -------
    Y : (n, p) float array, orthonormal Ritz vectors of the converged pairs (p >= k + 1)
    theta : (p,) float array, their Ritz values of ``op``
    """
    b = BLOCK
    m_max = min(n - b, 4 * k + 12 * b)
    # Basis vectors as rows: OpenBLAS runs the (b, n) x (n, j) products about 1.5x faster than (j, n) x (n, b).
    Qt = np.empty((m_max + b, n))
    T = np.zeros((m_max + b, m_max + b))
    rng = np.random.default_rng(seed)
    Qt[:b] = np.linalg.qr(rng.standard_normal((n, b)))[0].T
    # Random combinations of the basis vectors so far: sketch @ w estimates ||Q^T w|| (docs/method.md §3).
    sketch = rng.standard_normal((PROBES, b)) @ Qt[:b]
    j = 0
    next_check = int(CHECK_START * k)
    last = None
    while j + b <= m_max:
        W = op(Qt[j:j + b])
        # Three-term recurrence, then a second classical Gram-Schmidt pass ("twice is enough"): over every basis vector
        # unless the sketch shows W already within ORTHO_SKIP of orthogonal to them, then over the last two blocks.
        lo = max(j - b, 0)
        C = W @ Qt[lo:j + b].T
        W -= C @ Qt[lo:j + b]
        loss = np.linalg.norm(sketch @ W.T, axis=0) / (np.sqrt(PROBES) * np.linalg.norm(W, axis=1))
        first = lo if loss.max() <= ORTHO_SKIP else 0
        C2 = W @ Qt[first:j + b].T
        W -= C2 @ Qt[first:j + b]
        T[j:j + b, j:j + b] = (C[:, j - lo:] + C2[:, j - first:]).T
        Qt[j + b:j + 2 * b], R = _orthonormal_rows(W)
        sketch += rng.standard_normal((PROBES, b)) @ Qt[j + b:j + 2 * b]
        T[j + b:j + 2 * b, j:j + b] = R
        T[j:j + b, j + b:j + 2 * b] = R.T
        j += b
        if j >= next_check or j + b > m_max:
            # Divide and conquer: ~20 % quicker than the default MRRR at j ~ 600, as accurate.
            theta, Z = la.eigh(_sym(T[:j, :j]), driver="evd")
            beta = np.linalg.norm(T[j:j + b, j - b:j] @ Z[j - b:j], axis=0)
            sel, done = _wanted(theta, beta <= KRYLOV_TOL * np.abs(theta), sigma, below_sigma, k)
            if sel is not None:
                # Ericsson-Ruhe purification: S y / theta = y + Q_next B z_last / theta, one free
                # inverse-iteration step that removes the high-frequency error L would amplify.
                Zs = Z[:, sel]
                # As (p, n) rows: OpenBLAS forms Z^T Q about 1.25x faster than Q^T Z.
                Yt = Zs.T @ Qt[:j]
                Yt += ((T[j:j + b, j - b:j] @ Zs[j - b:]) / theta[sel]).T @ Qt[j:j + b]
                return Yt.T, theta[sel]
            # The converged count grows about linearly with j: check next where its trend reaches k + 1
            # (a check costs a dense eigh, a step costs solves and Gram-Schmidt over n).
            rate = (done - last[1]) / (j - last[0]) if last is not None else 0.0
            ahead = (k + 1 - done) / rate if rate > 0 else j / CHECK_EVERY
            last = (j, done)
            next_check = j + int(np.clip(ahead, b, j / CHECK_EVERY))
    raise NumericalError(
        f"fast eigensolver: block Lanczos did not converge {k} pairs within a basis of {m_max} vectors"
    )


def _orthonormal_rows(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal rows Qt spanning those of W (b, n), and the upper-triangular R with ``W = R^T Qt`` (``W^T = Q R``).

    Cholesky QR twice (``W W^T = L L^T``, rows ``L^{-1} W``, then once more on those): its orthogonality is that of
    Householder QR while W's rows are far from dependent, and it costs two (b, n) x (n, b) products and two
    (b, b) x (b, n) ones: 0.22 ms against numpy's Householder QR's 1.2 ms at n = 9.5k, b = 8. Where Cholesky's
    pivots show W nearly rank-deficient (a ratio below CHOLQR_MIN, so cond(W) > 1e5), Householder QR.
    """
    try:
        L1 = np.linalg.cholesky(W @ W.T)
    except np.linalg.LinAlgError:
        L1 = None
    if L1 is not None and np.diag(L1).min() > CHOLQR_MIN * np.diag(L1).max():
        Q1 = np.linalg.inv(L1) @ W
        L2 = np.linalg.cholesky(Q1 @ Q1.T)
        return np.linalg.inv(L2) @ Q1, (L1 @ L2).T
    Q, R = np.linalg.qr(W.T)
    return Q.T, R


def _wanted(theta: np.ndarray, converged: np.ndarray, sigma: float, below_sigma: int, k: int):
    """Indices of the Ritz pairs to keep (None while the wanted set is incomplete), and how many have converged."""
    with np.errstate(divide="ignore"):
        lam = sigma + 1.0 / theta
    below = np.flatnonzero(theta < 0)
    above = np.flatnonzero(theta > 0)
    above = above[np.argsort(lam[above])]
    run = np.argmin(converged[above]) if not converged[above].all() else len(above)
    done = min(int(np.count_nonzero(converged[below])), below_sigma) + int(run)
    if np.count_nonzero(converged[below]) != below_sigma or not converged[below].all():
        return None, done
    if below_sigma + run < k + 1:
        return None, done
    sel = np.concatenate([below, above[:run]])
    # The run must not end inside a cluster: the cut needs a gap after the k-th pair among the converged ones.
    if _gap_count(np.sort(lam[sel]), k) is None:
        return None, done
    return sel, done


def _gap_count(values: np.ndarray, k: int) -> int | None:
    """The first count >= k with a gap of MIN_GAP after ``values[count - 1]`` (ascending values), or None."""
    gaps = np.diff(values) > MIN_GAP * np.maximum(np.abs(values[1:]), 1.0)
    ok = np.flatnonzero(gaps[k - 1:])
    return k + int(ok[0]) if len(ok) else None


def _cut(evals: np.ndarray, k: int) -> tuple[int, float]:
    """The first count >= k with a gap after evals[count - 1], and the cut tau in the middle of that gap."""
    count = _gap_count(evals, k)
    if count is None:
        raise NumericalError(f"fast eigensolver: no gap after the {k}-th converged eigenvalue to certify at")
    return count, 0.5 * (evals[count - 1] + evals[count])


def _certify(L, mass, evals, Phi, residual, bound, rnorm, tau, order=None) -> np.ndarray:
    """Checks 2 and 3 of the module docstring (``residual``, ``rnorm``: :func:`_residuals`, ``bound``:
    :func:`_accepted`, ``order``: :func:`_factor`'s); raises NumericalError. Returns ``|Phi^T M Phi - I|``
    (:func:`gram_deviation`)."""
    G = gram_deviation(Phi, mass)
    ortho = float(G.max())
    if not (np.all(residual <= bound) and ortho <= ORTHO_TOL):
        i = int(np.argmax(residual / bound))
        raise NumericalError(
            f"fast eigensolver: residual {residual[i]:.2e} (pair {i}; accepted {bound[i]:.1e}) / orthogonality "
            f"{ortho:.2e} (accepted {ORTHO_TOL:.0e})"
        )
    # Kahan: each Ritz value is within ||R||_2 <= ||R||_F (symmetric form) of a distinct eigenvalue, so
    # if that is below tau's distance to the last one, all matched eigenvalues lie below tau.
    bound = float(np.linalg.norm(rnorm))
    if not bound < tau - evals[-1]:
        raise NumericalError(
            f"fast eigensolver: residual norm {bound:.2e} not below the margin {tau - evals[-1]:.2e} at the cut"
        )
    A = _shifted(L, mass, tau)
    solve, below_tau = _factor(A, tau, "certification", order)
    x = np.random.default_rng(0).standard_normal(L.shape[0])
    xs = solve(A @ x)
    err = np.linalg.norm(xs - x) / np.linalg.norm(x)
    if not err <= 1e-6:
        raise NumericalError(f"fast eigensolver: factor of L - {tau:.6g} M is inaccurate ({err:.1e})")
    if below_tau != len(evals):
        raise NumericalError(
            f"fast eigensolver: {below_tau} eigenvalues lie below {tau:.6g} but {len(evals)} were found"
        )
    return G
