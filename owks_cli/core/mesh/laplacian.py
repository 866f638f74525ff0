"""Unit-area normalisation, cotangent stiffness (positive semi-definite) and lumped mass."""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from owks_cli.errors import NumericalError, ParameterError, check_array

MASS_TYPES = {"voronoi": igl.MASSMATRIX_TYPE_VORONOI, "barycentric": igl.MASSMATRIX_TYPE_BARYCENTRIC}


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
