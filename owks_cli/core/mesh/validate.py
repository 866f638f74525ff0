"""Mesh checks and repairs: reject what cannot be fixed, repair what can and say so.

Rejected (``MeshError``): no vertices or faces, NaN/inf coordinates, face indices out of range, zero total
area. Repaired and recorded: polygons fan-triangulated, degenerate (repeated-index or zero-area) faces and
duplicate faces dropped, unreferenced vertices dropped. Warned about, kept: boundary edges, non-manifold
edges, several connected components.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from owks_cli.core.mesh.laplacian import coordinates_out_of_range, face_areas
from owks_cli.errors import MeshError

#: Faces with less than this fraction of the mean face area count as zero-area.
ZERO_AREA_RTOL = 1e-12
#: Fewest vertices with which a WKS exists: it needs at least two nonzero eigenvalues (e_min < e_max).
MIN_VERTICES = 4


@dataclass
class CleanMesh:
    """A validated triangle mesh and what was done to it.

    V : (n, 3) float array
    F : (m, 3) int64 array, 0-based, every vertex referenced
    repairs : human-readable repairs applied (empty when none)
    warnings : defects kept (open boundary, non-manifold edges, components)
    stats : counts (boundary_edges, nonmanifold_edges, components, ...)
    """

    V: np.ndarray
    F: np.ndarray
    repairs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    stats: dict[str, int] = field(default_factory=dict)


def triangulate(polygons: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """Fan-triangulate polygon groups; returns (F (m, 3) int64, number of polygons split)."""
    tris, split = [], 0
    for P in polygons:
        P = np.asarray(P, dtype=np.int64)
        if P.size == 0:
            continue
        d = P.shape[1]
        if d > 3:
            split += len(P)
        for j in range(1, d - 1):
            tris.append(P[:, [0, j, j + 1]])
    return (np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)), split


def clean_mesh(path, V: np.ndarray, polygons: list[np.ndarray], min_component_area: float = 0.0) -> CleanMesh:
    """Validate and repair a mesh read from ``path`` (used only in messages).

    Parameters
    ----------
    path : str or Path, the source file, named in every error
    V : (n, 3) float array
    polygons : list of (m_j, d_j) int arrays, faces grouped by size
    min_component_area : float in [0, 1), connected components with less than this fraction of the surface area are
        dropped (a scanner's specks: each would add a zero eigenvalue and a spectrum of its own), the largest
        component always kept; 0 keeps every component

    Raises
    ------
    MeshError
    """
    V = np.asarray(V, dtype=float)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise MeshError(path, "no vertices")
    F, split = triangulate(polygons)
    if len(F) == 0:
        raise MeshError(path, "no faces")
    bad_v = ~np.isfinite(V).all(axis=1)
    if bad_v.any():
        raise MeshError(path, f"NaN or inf coordinates at {int(bad_v.sum())} vertices (first: {int(np.argmax(bad_v))})")
    out = (F < 0) | (F >= len(V))
    if out.any():
        r = int(np.argmax(out.any(axis=1)))
        raise MeshError(path, f"face {r} references vertex {int(F[r][out[r]][0])}, valid range is 0..{len(V) - 1}")
    mesh = CleanMesh(V, F)
    if split:
        mesh.repairs.append(f"triangulated {split} polygons with more than 3 vertices")

    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        A = face_areas(V, F)
        total = float(A.sum())
        if not (np.isfinite(total) and total > 0) and coordinates_out_of_range(V):
            # an area that under- or overflows in these units is measured in units of the extent (the degenerate
            # faces below are relative to the total, so either unit finds the same)
            middle = V.mean(axis=0)
            A = face_areas((V - middle) / float(np.abs(V - middle).max()), F)
            total = float(A.sum())
    if not np.isfinite(total):
        raise MeshError(path, "coordinates too large: the surface area overflows")
    if not total > 0:
        raise MeshError(path, "zero total surface area (all faces degenerate)")
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    degenerate = repeated | (A <= ZERO_AREA_RTOL * total / len(F))
    if degenerate.any():
        mesh.repairs.append(f"dropped {int(degenerate.sum())} zero-area faces")
        F = F[~degenerate]
    _, first = _unique_rows(np.sort(F, axis=1), len(V), return_index=True)
    if len(first) < len(F):
        mesh.repairs.append(f"dropped {len(F) - len(first)} duplicate faces")
        F = F[np.sort(first)]
    if min_component_area > 0:
        F = _large_components(mesh, V, F, min_component_area)
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    if not used.all():
        mesh.repairs.append(f"dropped {int((~used).sum())} unreferenced vertices")
        remap = np.cumsum(used) - 1
        V, F = V[used], remap[F]
    if len(F) == 0:
        raise MeshError(path, "no faces left after dropping degenerate ones")
    if len(V) < MIN_VERTICES:
        raise MeshError(path, f"too small: {len(V)} vertices, spectral descriptors need at least {MIN_VERTICES}")
    mesh.V, mesh.F = np.ascontiguousarray(V), np.ascontiguousarray(F, dtype=np.int64)
    _topology(mesh)
    return mesh


def _large_components(mesh: CleanMesh, V: np.ndarray, F: np.ndarray, fraction: float) -> np.ndarray:
    """The faces of the components holding at least ``fraction`` of the area (the largest one whatever its share);
    the repair is recorded on ``mesh``."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    ncomp, label = csgraph.connected_components(A, directed=False)
    if ncomp == 1:
        return F
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        share = np.bincount(label[F[:, 0]], weights=face_areas(V, F), minlength=ncomp)
    share = share / share.sum()
    keep = (share >= fraction) | (np.arange(ncomp) == np.argmax(share))
    kept = keep[label[F[:, 0]]]
    if not kept.all():
        mesh.repairs.append(f"dropped {int((~keep).sum())} of {ncomp} connected components, {(~kept).sum()} faces "
                            f"holding {share[~keep].sum():.2%} of the area (each below mesh.min_component_area "
                            f"{fraction:g})")
    return F[kept]


def _unique_rows(rows: np.ndarray, n: int, **kwargs):
    """``np.unique(rows, axis=0, **kwargs)`` of (m, w) vertex indices in [0, n), through one int64 key a row where
    n^w fits (rows sorted lexicographically = keys ascending; first-occurrence indices and counts are the same):
    on a SHREC'11 mesh 0.6 against 30 ms for the edges, 0.7 against 7 ms for the faces."""
    w = rows.shape[1]
    if n ** w >= 2 ** 63:
        return np.unique(rows, axis=0, **kwargs)
    keys = np.zeros(len(rows), dtype=np.int64)
    for j in range(w):
        keys = keys * n + rows[:, j]
    return np.unique(keys, **kwargs)


def _topology(mesh: CleanMesh) -> None:
    F, n = mesh.F, len(mesh.V)
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = _unique_rows(E, n, return_counts=True)
    boundary, nonmanifold = int((counts == 1).sum()), int((counts > 2).sum())
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    ncomp = int(csgraph.connected_components(A, directed=False)[0])
    mesh.stats = {
        "n_vertices": n,
        "n_faces": len(F),
        "boundary_edges": boundary,
        "nonmanifold_edges": nonmanifold,
        "components": ncomp,
    }
    if boundary:
        mesh.warnings.append(f"open surface: {boundary} boundary edges")
    if nonmanifold:
        mesh.warnings.append(f"{nonmanifold} non-manifold edges")
    if ncomp > 1:
        mesh.warnings.append(f"{ncomp} connected components (expect {ncomp} near-zero eigenvalues)")
