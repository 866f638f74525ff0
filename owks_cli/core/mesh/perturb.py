"""Seeded perturbations of a clean mesh, in the manner of the SHREC'11 robustness track: what scanners deliver.

Each family takes the vertices ``V`` (n, 3) float and triangles ``F`` (m, 3) int of a clean mesh, a strength 1 to 5
and a seeded generator, and returns a new ``(V, F)``; :func:`perturb` dispatches by name. Lengths are in units of the
mesh's mean edge length (the scale a scanner's noise lives at), areas in fractions of its surface area.

- ``noise``: every vertex moved along its normal by Gaussian noise of sigma ``0.1 * strength`` mean edge lengths;
- ``shot-noise``: ``0.5 * strength`` % of the vertices moved along their normal by ``+-3`` mean edge lengths;
- ``decimation``: quadric edge collapse (libigl's qslim) down to ``1 - 0.15 * strength`` of the faces;
- ``holes``: ``strength`` holes, each the faces within ``3`` mean edge lengths of a seed vertex, the seeds spread
  by farthest-point sampling so that the holes do not merge;
- ``partial``: a planar cut through a random direction removing ``5 * strength`` % of the area (a missing part);
- ``scale``: a uniform scale by ``2 ** (+-0.25 * strength)`` (the descriptors normalise to unit area);
- ``micro-holes``: ``0.4 * strength`` % of the faces removed one by one at random (a scan's dropouts);
- ``shortcuts``: ``strength`` topological shortcuts, each a vertex glued to the nearest vertex at least 10 edges away
  along the surface (of 64 seeded candidates, the closest pair): parts that touch fused, as in a scan of a pose;
- ``extra-components``: ``strength`` small octahedra (8 faces, 2 mean edge lengths across) floating 3 mean edge
  lengths off the surface (a scan's specks);
- ``anisotropic``: an anisotropic remeshing at the same face count: the surface subdivided twice on itself (libigl's
  upsample, 16 times the faces) and decimated back by shortest-edge collapse (libigl's decimate) in a space stretched
  by ``1 + strength`` along a seeded direction, each vertex then moved to its closest point on the input: the
  triangles come out about ``1 + strength`` times longer across that direction than along it, every vertex a new
  one on the input surface (a scanner's anisotropic sampling).

The two families that collapse edges, ``decimation`` and ``anisotropic``, need an edge-manifold mesh (no edge in
more than two triangles), as libigl's decimators do; they refuse another with a :class:`ParameterError`.
"""

from __future__ import annotations

import numpy as np

from owks_cli.errors import ParameterError, check_array, check_int

FAMILIES = ("noise", "shot-noise", "decimation", "holes", "partial", "scale", "micro-holes", "shortcuts",
            "extra-components", "anisotropic")
STRENGTHS = range(1, 6)


def mean_edge_length(V: np.ndarray, F: np.ndarray) -> float:
    """The mean length of the triangles' edges (each interior edge counted from both of its faces)."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def _normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, unit length (zero where a vertex has no area)."""
    face = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], face)
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, length, out=np.zeros_like(N), where=length > 0)


def _compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh without the vertices no triangle references, indices renumbered in order."""
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    index = np.cumsum(used) - 1
    return V[used], index[F]


def noise(V, F, strength, rng):
    sigma = 0.1 * strength * mean_edge_length(V, F)
    return V + _normals(V, F) * rng.normal(0.0, sigma, (len(V), 1)), F.copy()


def shot_noise(V, F, strength, rng):
    count = max(1, round(0.005 * strength * len(V)))
    picked = rng.choice(len(V), count, replace=False)
    out = V.copy()
    out[picked] += _normals(V, F)[picked] * (3.0 * mean_edge_length(V, F) * rng.choice([-1.0, 1.0], (count, 1)))
    return out, F.copy()


def _edge_manifold(V: np.ndarray, F: np.ndarray, family: str) -> None:
    from owks_cli.core.mesh.validate import edge_use  # here: config imports FAMILIES, before any scipy

    _, counts = edge_use(F, len(V))
    if (counts > 2).any():
        raise ParameterError(f"F: {family} expected an edge-manifold mesh, got {int((counts > 2).sum())} edges in "
                             "more than two triangles")


def decimation(V, F, strength, rng):
    import igl  # here: the other families need no libigl

    _edge_manifold(V, F, "decimation")
    target = max(4, int((1.0 - 0.15 * strength) * len(F)))
    Vd, Fd, _, _ = igl.qslim(np.asfortranarray(V, dtype=float), np.asfortranarray(F, dtype=np.int32), target)
    return np.ascontiguousarray(Vd), np.ascontiguousarray(Fd, dtype=F.dtype)


def micro_holes(V, F, strength, rng):
    drop = rng.choice(len(F), max(1, round(0.004 * strength * len(F))), replace=False)
    keep = np.ones(len(F), bool)
    keep[drop] = False
    return _compact(V, F[keep])


#: A shortcut joins vertices at least this many edges apart along the surface.
SHORTCUT_HOPS = 10


def shortcuts(V, F, strength, rng):
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    F = F.copy()
    for _ in range(strength):
        E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        graph = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V))).tocsr()
        used = np.unique(F)
        best = None
        for a in rng.choice(used, min(64, len(used)), replace=False):
            hops = dijkstra(graph, directed=False, indices=int(a), unweighted=True, limit=SHORTCUT_HOPS)
            far = used[~(hops[used] < SHORTCUT_HOPS)]
            if far.size:
                d = np.linalg.norm(V[far] - V[a], axis=1)
                if best is None or d.min() < best[0]:
                    best = (float(d.min()), int(a), int(far[np.argmin(d)]))
        if best is None:
            break
        _, a, b = best
        F[F == b] = a  # b glued onto a: one vertex where two parts touch
        F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    return _compact(V, F)


#: A regular octahedron with unit circumradius: its vertices and outward-facing triangles.
_OCTAHEDRON = (np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], float),
               np.array([(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]))


def extra_components(V, F, strength, rng):
    h = mean_edge_length(V, F)
    normals = _normals(V, F)
    used = np.unique(F)
    pieces_V, pieces_F = [V], [F]
    offset = len(V)
    for a in rng.choice(used, strength, replace=False):
        pieces_V.append(V[a] + 3.0 * h * normals[a] + h * _OCTAHEDRON[0])
        pieces_F.append(_OCTAHEDRON[1].astype(F.dtype) + offset)
        offset += len(_OCTAHEDRON[0])
    return np.concatenate(pieces_V), np.concatenate(pieces_F)


def holes(V, F, strength, rng):
    radius = 3.0 * mean_edge_length(V, F)
    seeds = [int(rng.integers(len(V)))]
    nearest = np.linalg.norm(V - V[seeds[0]], axis=1)
    for _ in range(strength - 1):  # farthest-point sampling: the holes stay apart
        seeds.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, np.linalg.norm(V - V[seeds[-1]], axis=1))
    centroids = V[F].mean(axis=1)
    inside = np.zeros(len(F), bool)
    for s in seeds:
        inside |= np.linalg.norm(centroids - V[s], axis=1) < radius
    return _compact(V, F[~inside])


def partial(V, F, strength, rng):
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    height = V[F].mean(axis=1) @ direction
    order = np.argsort(height)[::-1]  # the faces farthest along the direction go first
    cut = np.searchsorted(np.cumsum(area[order]), 0.05 * strength * area.sum())
    keep = np.ones(len(F), bool)
    keep[order[:cut]] = False
    return _compact(V, F[keep])


def scale(V, F, strength, rng):
    return V * 2.0 ** (rng.choice([-1.0, 1.0]) * 0.25 * strength), F.copy()


def anisotropic(V, F, strength, rng):
    import igl

    _edge_manifold(V, F, "anisotropic")
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    stretch = np.eye(3) + strength * np.outer(direction, direction)
    # Subdividing first leaves the collapses, not the input's edges, to decide every triangle's shape.
    Vu, Fu = igl.upsample(np.asfortranarray(V), np.asfortranarray(F, dtype=np.int32), 2)
    Vd, Fd, _, _ = igl.decimate(np.asfortranarray(Vu @ stretch), np.asfortranarray(Fu, dtype=np.int32), len(F))
    # A collapse puts its vertex at the edge's midpoint, inside the surface where it bends: each vertex goes back to
    # its closest point on the input, so that the triangulation changes and the shape does not.
    _, _, Vs = igl.point_mesh_squared_distance(np.asfortranarray(Vd @ np.linalg.inv(stretch)), np.asfortranarray(V),
                                               np.asfortranarray(F, dtype=np.int32))
    return np.ascontiguousarray(Vs), np.ascontiguousarray(Fd, dtype=F.dtype)


_FAMILY = {"noise": noise, "shot-noise": shot_noise, "decimation": decimation, "holes": holes, "partial": partial,
           "scale": scale, "micro-holes": micro_holes, "shortcuts": shortcuts, "extra-components": extra_components,
           "anisotropic": anisotropic}


def perturb(V: np.ndarray, F: np.ndarray, family: str, strength: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` perturbed by ``family`` (one of :data:`FAMILIES`) at ``strength`` 1 to 5, seeded.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array, indices into V
    family : str
    strength : int, 1 (slight) to 5 (severe)
    seed : int, the generator's seed: equal seeds give equal meshes

    Returns
    -------
    V2 : (n2, 3) float array
    F2 : (m2, 3) int array, indices into V2
    """
    V = np.asarray(check_array("V", V, shape=(None, 3)), dtype=float)
    F = check_array("F", F, shape=(None, 3))
    if F.dtype.kind not in "iu":
        raise ParameterError(f"F: expected integer vertex indices, got {F.dtype}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ParameterError(f"F: expected indices in 0..{len(V) - 1}, got {F.min()}..{F.max()}")
    if family not in _FAMILY:
        raise ParameterError(f"family: expected one of {', '.join(FAMILIES)}, got {family!r}")
    strength = check_int("strength", strength, STRENGTHS[0], STRENGTHS[-1])
    return _FAMILY[family](V, F, strength, np.random.default_rng(seed))
