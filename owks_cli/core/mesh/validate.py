"""Mesh checks and repairs: reject what cannot be fixed, repair what can and say so.

Rejected (``MeshError``): no vertices or faces, NaN/inf coordinates, face indices out of range, zero total
area. Repaired and recorded: polygons fan-triangulated, degenerate (repeated-index or zero-area) faces and
duplicate faces dropped, unreferenced vertices dropped, and on request pinch vertices split and small components
dropped. Warned about, kept: boundary edges, non-manifold edges, pinch vertices, several connected components.

A pinch vertex is one whose faces form several fans that share no edge there: two parts that touch in a single
point, as a scan fuses a hand and a hip or a repair tool leaves a bow tie. A point carries no heat on a surface, yet
the discrete operator passes it through the shared vertex: the pinch gives an eigenvalue near zero that is not the
shape's, and shifts every signature whose scales start at the first eigenvalue.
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
    warnings : defects kept (open boundary, non-manifold edges, pinch vertices, components)
    stats : counts (boundary_edges, nonmanifold_edges, pinch_vertices, components, ...)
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


def corner_fans(F: np.ndarray, n: int) -> np.ndarray:
    """The fan of every corner: corners of one vertex whose faces are joined through edges at that vertex share it.

    Parameters
    ----------
    F : (m, 3) int array, indices into n vertices
    n : int, the number of vertices

    Returns
    -------
    (m, 3) int array, fan labels from 0; a vertex with corners in k > 1 fans is a pinch vertex
    """
    m = len(F)
    corner = np.arange(3 * m, dtype=np.int64).reshape(m, 3)
    # each corner's two edges, keyed (its vertex, the other end): corners with equal keys are neighbours in a fan
    keys = [F[:, j].astype(np.int64) * n + F[:, (j + step) % 3] for j in range(3) for step in (1, 2)]
    owners = [corner[:, j] for j in range(3) for _ in (1, 2)]
    keys, owners = np.concatenate(keys), np.concatenate(owners)
    order = np.argsort(keys, kind="stable")
    keys, owners = keys[order], owners[order]
    same = np.flatnonzero(keys[1:] == keys[:-1])
    links = sp.coo_matrix((np.ones(len(same)), (owners[same], owners[same + 1])), shape=(3 * m, 3 * m))
    return csgraph.connected_components(links, directed=False)[1].reshape(m, 3)


def _fan_vertices(F: np.ndarray, fans: np.ndarray) -> np.ndarray:
    """(k,) int: the vertex of each of the k fans of :func:`corner_fans`."""
    vertex = np.empty(fans.max() + 1, dtype=np.int64)
    vertex[fans.ravel()] = F.ravel()
    return vertex


def _split_pinches(mesh: CleanMesh, V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pinch vertex made one vertex per fan: its first fan keeps it, the others get copies appended in fan
    order, so a mesh without pinches comes back as it was; the repair is recorded on ``mesh``."""
    fans = corner_fans(F, len(V))
    vertex = _fan_vertices(F, fans)
    order = np.lexsort((np.arange(len(vertex)), vertex))  # by vertex, then fan
    first = np.ones(len(vertex), bool)
    first[order[1:]] = vertex[order[1:]] != vertex[order[:-1]]
    extra = np.flatnonzero(~first)
    if not extra.size:
        return V, F
    index = vertex.copy()
    index[extra] = len(V) + np.arange(extra.size)
    pinched = np.unique(vertex[extra]).size
    mesh.repairs.append(f"split {pinched} pinch vertices (faces meeting in a single point) into {pinched + extra.size}")
    return np.concatenate([V, V[vertex[extra]]]), index[fans]


def clean_mesh(path, V: np.ndarray, polygons: list[np.ndarray], min_component_area: float = 0.0,
               split_pinches: bool = False) -> CleanMesh:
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
    if split_pinches:
        V, F = _split_pinches(mesh, V, F)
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


def edge_use(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The triangles' sides and how many triangles use each edge.

    Parameters
    ----------
    F : (m, 3) int array, indices into n vertices
    n : int, the number of vertices

    Returns
    -------
    E : (3m, 2) int array, every triangle's sides as vertex pairs, lower index first
    counts : (e,) int array, for each distinct edge the triangles that use it (1: boundary, > 2: non-manifold)
    """
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return E, _unique_rows(E, n, return_counts=True)[1]


def _topology(mesh: CleanMesh) -> None:
    F, n = mesh.F, len(mesh.V)
    E, counts = edge_use(F, n)
    boundary, nonmanifold = int((counts == 1).sum()), int((counts > 2).sum())
    pinches = int((np.bincount(_fan_vertices(F, corner_fans(F, n)), minlength=n) > 1).sum())
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    ncomp = int(csgraph.connected_components(A, directed=False)[0])
    mesh.stats = {
        "n_vertices": n,
        "n_faces": len(F),
        "boundary_edges": boundary,
        "nonmanifold_edges": nonmanifold,
        "pinch_vertices": pinches,
        "components": ncomp,
    }
    if boundary:
        mesh.warnings.append(f"open surface: {boundary} boundary edges")
    if nonmanifold:
        mesh.warnings.append(f"{nonmanifold} non-manifold edges")
    if pinches:
        mesh.warnings.append(f"{pinches} pinch vertices (faces meeting in a single point: each gives an eigenvalue "
                             "near zero; mesh.split_pinches separates them)")
    if ncomp > 1:
        mesh.warnings.append(f"{ncomp} connected components (expect {ncomp} near-zero eigenvalues)")
