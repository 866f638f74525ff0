"""Unit-area normalisation and the Laplacian: stiffness (positive semi-definite) and lumped mass, cotangent or
intrinsic Delaunay (docs/method.md §2)."""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from owks_cli.errors import NumericalError, ParameterError, check_array

MASS_TYPES = {"voronoi": igl.MASSMATRIX_TYPE_VORONOI, "barycentric": igl.MASSMATRIX_TYPE_BARYCENTRIC}
#: ``cotangent``: libigl's cotangent stiffness on the mesh as given; ``robust``: the intrinsic Delaunay Laplacian of
#: the mesh's tufted cover (Sharp and Crane 2020), whose weights stay non-negative on poor and non-manifold meshes.
OPERATORS = ("cotangent", "robust")
#: The robust Laplacian's mollification (its package's default): every edge lengthened by this fraction of the mean
#: edge length so that no intrinsic triangle is degenerate.
MOLLIFY = 1e-5


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area of each triangle, always >= 0.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    (m,) float array
    """
    # One coordinate at a time: the same products and sums as np.cross and np.linalg.norm, in the same order (the same
    # areas bit for bit: 120 SHREC'11 meshes), without their (m, 3) temporaries (~19k faces: 1.1 ms against 4.1).
    X, Y, Z = (np.ascontiguousarray(V[:, c]) for c in range(3))
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ux, uy, uz = X[b] - X[a], Y[b] - Y[a], Z[b] - Z[a]
    vx, vy, vz = X[c] - X[a], Y[c] - Y[a], Z[c] - Z[a]
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def coordinates_out_of_range(V: np.ndarray) -> bool:
    """Whether the extent of ``V`` (n, 3) is so small or large (outside 1e-145..1e145) that its squares, and so face
    areas, under- or overflow float64: only then is a zero or infinite area a matter of units, not of the shape."""
    extent = float(np.abs(V - V.mean(axis=0)).max())
    return np.isfinite(extent) and extent > 0 and not 1e-145 < extent < 1e145


def normalize_unit_area(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Translate to the area-weighted centroid and scale to total surface area 1 (Aubry's convention).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    Vn : (n, 3) float array
        Normalised vertices.
    centroid : (3,) float array
        Area-weighted centroid of the input surface (before scaling).
    scale : float
        Factor applied after translation, ``1 / sqrt(total area)``.
    """
    V = check_array("V", V, shape=(None, 3)).astype(float)
    F = check_array("F", F, shape=(None, 3))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        A = face_areas(V, F)
    total = float(A.sum())
    if not (np.isfinite(total) and total > 0):
        # Coordinates so small or so large that the area under- or overflows (a sphere scaled by 1e-160): the same
        # normalisation in units of the extent. Other meshes never take this path: their values are the plain formula's.
        if coordinates_out_of_range(V):
            middle = V.mean(axis=0)
            extent = float(np.abs(V - middle).max())
            Vn, centroid, scale = normalize_unit_area((V - middle) / extent, F)
            return Vn, middle + centroid * extent, scale / extent
        raise ParameterError(f"V, F: expected a positive total area, got {total}")
    centroid = (A[:, None] * V[F].mean(axis=1)).sum(axis=0) / total
    scale = 1.0 / np.sqrt(total)
    return (V - centroid) * scale, centroid, scale


def cotangent_laplacian(
    V: np.ndarray, F: np.ndarray, mass: str = "voronoi"
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Cotangent stiffness ``L = -igl.cotmatrix`` (PSD, rows sum to 0) and lumped mass diagonal.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    mass : {"voronoi", "barycentric"}

    Returns
    -------
    L : (n, n) sparse symmetric positive semi-definite csc matrix
    mass : (n,) float array, > 0
        Diagonal of the mass matrix M.

    Raises
    ------
    NumericalError
        When L is not symmetric, a row does not sum to 0, a mass is not positive or a value is not finite.
    """
    if mass not in MASS_TYPES:
        raise ParameterError(f"mass: expected one of {sorted(MASS_TYPES)}, got {mass!r}")
    V = check_array("V", V, shape=(None, 3)).astype(float)
    F = check_array("F", F, shape=(None, 3)).astype(np.int64)
    L = (-igl.cotmatrix(V, F)).tocsc()
    L.sum_duplicates()
    M = igl.massmatrix(V, F, MASS_TYPES[mass])
    m = np.asarray(M.diagonal(), dtype=float)
    check_operator(L, m)
    return L, m


def robust_laplacian(V: np.ndarray, F: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """The intrinsic Delaunay Laplacian of the tufted cover of ``(V, F)`` (the ``robust-laplacian`` package): PSD
    stiffness with rows summing to 0 and its lumped mass, a third of each intrinsic triangle's area at its corners.

    On a mesh whose every edge is already locally Delaunay it is the cotangent Laplacian with barycentric mass (up
    to the mollification, :data:`MOLLIFY`); elsewhere it stays positive semi-definite where cotangent weights turn
    negative (obtuse, sliver and non-manifold triangles).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    L : (n, n) sparse symmetric positive semi-definite csc matrix
    mass : (n,) float array, > 0
    """
    import robust_laplacian as package  # only this operator needs it

    V = np.ascontiguousarray(check_array("V", V, shape=(None, 3)), dtype=float)
    F = np.ascontiguousarray(check_array("F", F, shape=(None, 3)), dtype=np.int64)
    L, M = package.mesh_laplacian(V, F, mollify_factor=MOLLIFY)
    L = sp.csc_matrix(L)
    L.sum_duplicates()
    m = np.asarray(M.diagonal(), dtype=float)
    check_operator(L, m)
    return L, m


def laplacian(V: np.ndarray, F: np.ndarray, operator: str = "cotangent",
              mass: str = "voronoi") -> tuple[sp.csc_matrix, np.ndarray]:
    """The stiffness and lumped mass of ``operator`` (:data:`OPERATORS`); ``mass`` is the cotangent operator's
    (the robust one has its own)."""
    if operator not in OPERATORS:
        raise ParameterError(f"operator: expected one of {OPERATORS}, got {operator!r}")
    return robust_laplacian(V, F) if operator == "robust" else cotangent_laplacian(V, F, mass=mass)


def check_operator(L: sp.spmatrix, m: np.ndarray, rtol: float = 1e-8) -> None:
    """Raise NumericalError unless L is finite, symmetric with zero row sums and m is finite and > 0."""
    if not np.all(np.isfinite(L.data)):
        raise NumericalError("stiffness: NaN or inf entries (degenerate triangles?)")
    scale = max(abs(L).max(), 1e-300)
    asym = abs(L - L.T).max() if L.nnz else 0.0
    if asym > rtol * scale:
        raise NumericalError(f"stiffness: expected symmetric, max |L - L^T| = {asym:.3g}")
    rows = np.abs(np.asarray(L.sum(axis=1))).max() if L.nnz else 0.0
    if rows > 1e-8 * scale:
        raise NumericalError(f"stiffness: expected zero row sums, max |row sum| = {rows:.3g}")
    if not np.all(np.isfinite(m)) or np.any(m <= 0):
        bad = int(np.sum(~(m > 0)))
        raise NumericalError(f"mass: expected positive finite entries, {bad} are not")
