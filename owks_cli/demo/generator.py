"""Articulated demo shapes: smooth unions of round cones posed by forward kinematics, meshed by marching cubes.

Classes come in close pairs so that retrieval has to discriminate: ``biped`` and ``raptor`` (the same body
with and without a tail), ``quadruped`` and ``hound`` (a hound has shorter, thicker legs, a short neck and a
long thin tail), ``centaur`` (a quadruped's body with a biped's torso), and ``star``, ``snake``, ``hand``.
Every pose is meshed on its own grid, so two poses of a class differ in connectivity as well as in vertex
positions. Meshes are closed, oriented with outward normals (positive signed volume) and have one component;
all units are model units (height ~2).

Each shape is an individual (``generate_shape(..., variation=True)``, the default; every draw seeded by
(seed, class, pose)). Sizes below were measured on the ``make demo`` set (8 classes x 6 poses, resolution 48):

* size: an overall factor log-uniform in [1/1.2, 1.2] (SCALE_RANGE), so the area of a class's shapes
  spreads by a factor 1.3 to 1.8 (max / min over its 6 shapes); twin classes differ in area by < 25 %;
* proportions: every bone's length and radii times exp(N(0, 0.03)) (PROPORTION_SD, clipped at 2 sd),
  which moves the noise-free area by -3 % to +7 % (sd 2 %) beyond the size factor;
* anisotropic remeshing: grid step per axis times a log-uniform factor in [1/1.35, 1.35] (ANISOTROPY,
  geometric mean kept 1, so the vertex count does not drift), the grid in a random orientation: the
  largest over the smallest step is 1.07 to 1.76 (median 1.36);
* topological noise: half the shapes (DEFECT_RATE) are drawn with one defect, kept only when the mesh comes
  out exactly one genus up: a tiny handle (an arch of bars one grid step thick standing on the thickest
  bone) or a merged contact (a bridge >= 0.04 thick across a 0.05 to 0.6 gap between a limb tip and a
  part 3+ bones away); 19 of the 48 shapes carry one (10 handles, 9 contacts);
* vertex noise: gaussian per coordinate, sd a per-shape level uniform in 0.2 to 0.3 mean edge lengths of
  the noise-free mesh (NOISE; measured 0.198 to 0.300), which roughens the surface and inflates its area by
  19 to 43 % (mean 30 %).

``variation=False`` gives the canonical shape: the class's own skeleton at size 1 on an axis-aligned cubic
grid, noise-free and of genus 0 (poses near-isometric, as before the individuals were introduced).
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, shortest_path

from owks_cli.core.mesh.laplacian import face_areas
from owks_cli.errors import MeshError, NumericalError, ParameterError, check_int
from owks_cli.io.atomic import write_text
from owks_cli.io.labels import write_cla

CLASSES: tuple[str, ...] = ("biped", "raptor", "quadruped", "hound", "centaur", "star", "snake", "hand")

BLEND = 0.04  # polynomial smooth-min width: fillets at joints, bridges gaps narrower than ~1.5 * BLEND
MIN_RESOLUTION = 16
#: Largest grid: its voxel fields take ~8 * resolution^3 bytes each (0.5 GB at 400, ~140k vertices a mesh); 3000
#: would ask for 97 GiB.
MAX_RESOLUTION = 400
VERTEX_SPACING = 1.3  # grid step = VERTEX_SPACING * sqrt(rest area) / resolution: ~0.75 * resolution**2 vertices
_AREA_STEP = 0.02  # grid step that measures a class's rest area
POSE_GAP = 0.15  # loop-closing gaps kept in a pose: past the smooth-min's reach, ~1 cell at resolution 20
FORMATS = ("off", "obj")
_SAMPLES = 17  # points per bone in the self-contact test
# Individual variation and perturbations (generate_shape's ``variation``); the module docstring has their sizes.
SCALE_RANGE = 0.2  # overall size factor log-uniform in [1 / 1.2, 1.2]
PROPORTION_SD = 0.03  # every bone's length and radii times exp(N(0, sd)), clipped at 2 sd
ANISOTROPY = 0.35  # grid step per axis times log-uniform [1 / 1.35, 1.35], geometric mean 1, random orientation
DEFECT_RATE = 0.5  # share of individuals drawn with one topological defect (a handle or a contact)
HANDLE_SIZE = 1.0  # handle bar radius in grid steps (span and height 4 times that)
CONTACT_REACH = 0.6  # a contact bridges the narrowest gap only when it is narrower than this (model units)
CONTACT_MIN = 0.05  # ... and wider than this (narrower gaps sit in the smooth union's fillets)
CONTACT_RADIUS = 0.04  # bridge radius (model units; at least 1.2 grid steps)
_DEFECT_TRIES = 4
NOISE = (0.2, 0.3)  # gaussian vertex noise per coordinate, in mean edge lengths: uniform in this range per shape
_MAX_TRIES = 64


@dataclass(frozen=True)
class _Bone:
    parent: int  # -1 for the root
    t: float  # where on the parent's axis the bone starts (0: its start, 1: its tip)
    direction: np.ndarray  # rest direction, unit, world frame
    length: float
    r0: float  # radius at the start
    r1: float  # radius at the tip
    limit: float  # largest swing (rad) of the joint away from its rest direction


class _Skeleton:
    def __init__(self, origin):
        self.origin = np.asarray(origin, dtype=float)
        self.bones: list[_Bone] = []
        self.names: dict[str, int] = {}

    def add(self, name, parent, t, direction, length, r0, r1, limit):
        d = np.asarray(direction, dtype=float)
        self.names[name] = len(self.bones)
        self.bones.append(_Bone(self.names.get(parent, -1), t, d / np.linalg.norm(d), length, r0, r1, limit))
        return name

    def chain(self, name, parent, t, direction, lengths, radii, limits):
        """Bones along one rest direction; ``radii`` has one more entry than ``lengths``."""
        for i, (L, lim) in enumerate(zip(lengths, limits)):
            parent = self.add(f"{name}{i}", parent, t if i == 0 else 1.0, direction, L, radii[i], radii[i + 1], lim)
        return parent


def _biped(tail: bool = False) -> _Skeleton:
    s = _Skeleton((0, 0, 0))
    s.add("torso", None, 0, (0, 0, 1), 0.65, 0.19, 0.21, 0.0)
    s.add("head", "torso", 1.0, (0, 0, 1), 0.42, 0.07, 0.15, 0.35)
    for side in (-1, 1):
        s.chain(f"arm{side}", "torso", 0.85, (side, 0, -0.15), (0.5, 0.4), (0.08, 0.07, 0.06), (0.6, 0.8))
        s.chain(f"leg{side}", "torso", 0.0, (0.45 * side, 0, -1), (0.5, 0.5), (0.1, 0.08, 0.065), (0.45, 0.6))
    if tail:  # the biped's twin: the same body and a tail (a raptor, a kangaroo)
        s.chain("tail", "torso", 0.05, (0, -1, -0.35), (0.35, 0.3), (0.1, 0.075, 0.05), (0.35, 0.5))
    return s


def _raptor() -> _Skeleton:
    return _biped(tail=True)


def _four_legs(s: _Skeleton, body: str, legs=(0.42, 0.4), tail=(0.3, 0.3), leg_r=(0.085, 0.075, 0.068)) -> None:
    for t in (0.92, 0.08):
        for side in (-1, 1):
            s.chain(f"leg{t}{side}", body, t, (0, 0.5 * side, -1), legs, leg_r, (0.45, 0.55))
    radii = np.linspace(0.08, 0.05, len(tail) + 1)
    s.chain("tail", body, 0.0, (-1, 0, 0.5), tail, radii, (0.5,) + (0.6,) * (len(tail) - 1))


def _quadruped() -> _Skeleton:
    s = _Skeleton((-0.55, 0, 0))
    s.add("body", None, 0, (1, 0, 0), 1.1, 0.2, 0.21, 0.0)
    s.add("neck", "body", 1.0, (0.4, 0, 1), 0.5, 0.1, 0.09, 0.35)
    s.add("head", "neck", 1.0, (1, 0, -0.2), 0.3, 0.13, 0.08, 0.5)
    _four_legs(s, "body")
    return s


def _hound() -> _Skeleton:
    """The quadruped's close cousin: shorter, thicker legs, a short neck, a long thin tail."""
    s = _Skeleton((-0.55, 0, 0))
    s.add("body", None, 0, (1, 0, 0), 1.1, 0.2, 0.21, 0.0)
    s.add("neck", "body", 1.0, (0.7, 0, 1), 0.3, 0.11, 0.1, 0.35)
    s.add("head", "neck", 1.0, (1, 0, -0.2), 0.32, 0.13, 0.08, 0.5)
    _four_legs(s, "body", legs=(0.3, 0.28), tail=(0.3, 0.28, 0.25), leg_r=(0.095, 0.085, 0.075))
    return s


def _centaur() -> _Skeleton:
    s = _Skeleton((-0.5, 0, 0))
    s.add("body", None, 0, (1, 0, 0), 1.0, 0.19, 0.2, 0.0)
    s.add("torso", "body", 1.0, (0.2, 0, 1), 0.5, 0.15, 0.16, 0.25)
    s.add("head", "torso", 1.0, (0, 0, 1), 0.38, 0.06, 0.12, 0.35)
    for side in (-1, 1):
        s.chain(f"arm{side}", "torso", 0.85, (0.1, side, -0.1), (0.4, 0.35), (0.08, 0.074, 0.068), (0.5, 0.7))
    _four_legs(s, "body")
    return s


def _star() -> _Skeleton:
    s = _Skeleton((0, 0, -0.06))
    s.add("body", None, 0, (0, 0, 1), 0.12, 0.3, 0.3, 0.0)
    for i in range(5):
        a = 2 * np.pi * i / 5
        radii = (0.13, 0.11, 0.09, 0.065)
        s.chain(f"arm{i}", "body", 0.5, (np.cos(a), np.sin(a), 0), (0.5, 0.35, 0.3), radii, (0.25, 0.5, 0.6))
    return s


def _snake() -> _Skeleton:
    s = _Skeleton((0, 0, 0))
    n = 10
    radii = np.concatenate([np.linspace(0.065, 0.1, n), [0.12]])  # tail tip ... head
    parent = None
    for i in range(n):
        phi = 0.5 * np.sin(2 * np.pi * i / (n - 1))  # an S-curve at rest
        limit = 0.0 if i == 0 else 0.35
        parent = s.add(f"s{i}", parent, 1.0, (np.cos(phi), np.sin(phi), 0), 0.26, radii[i], radii[i + 1], limit)
    return s


def _hand() -> _Skeleton:
    s = _Skeleton((-0.25, 0, 0.5))
    s.add("knuckles", None, 0, (1, 0, 0), 0.5, 0.12, 0.12, 0.0)
    s.add("palm", "knuckles", 0.5, (0, 0, -1), 0.45, 0.15, 0.13, 0.0)
    s.add("wrist", "palm", 1.0, (0, 0, -1), 0.3, 0.11, 0.11, 0.2)
    for i, a in enumerate((-0.45, -0.15, 0.15, 0.45)):
        radii = (0.06, 0.056, 0.052, 0.048)
        s.chain(f"finger{i}", "knuckles", i / 3, (np.sin(a), 0, np.cos(a)), (0.34, 0.2, 0.16), radii, (0.3, 0.6, 0.6))
    s.chain("thumb", "palm", 0.75, (1, -0.6, 0), (0.3, 0.2, 0.15), (0.07, 0.065, 0.055, 0.048), (0.3, 0.5, 0.5))
    return s


_BUILDERS = {
    "biped": _biped, "raptor": _raptor, "quadruped": _quadruped, "hound": _hound, "centaur": _centaur,
    "star": _star, "snake": _snake, "hand": _hand,
}


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (rad, right-handed) about the unit ``axis``."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _forward_kinematics(sk: _Skeleton, swings: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Bone start and tip points, (b, 3) each, for per-joint rotations ``swings`` (parents first)."""
    b = len(sk.bones)
    W = np.zeros((b, 3, 3))
    A = np.zeros((b, 3))
    B = np.zeros((b, 3))
    for i, bone in enumerate(sk.bones):
        if bone.parent < 0:
            W[i], A[i] = swings[i], sk.origin
        else:
            p = bone.parent
            W[i], A[i] = W[p] @ swings[i], A[p] + bone.t * (B[p] - A[p])
        B[i] = A[i] + bone.length * (W[i] @ bone.direction)
    return A, B


def _tree_distance(sk: _Skeleton) -> np.ndarray:
    """(b, b) number of edges between two bones in the skeleton tree."""
    b = len(sk.bones)
    child = [i for i, x in enumerate(sk.bones) if x.parent >= 0]
    adj = sp.coo_matrix((np.ones(len(child)), (child, [sk.bones[i].parent for i in child])), shape=(b, b))
    return shortest_path(adj, directed=False, unweighted=True).astype(int)


def _contact_gap(sk: _Skeleton, A: np.ndarray, B: np.ndarray, hops: np.ndarray, margin: float) -> float:
    """Smallest gap between bones where a contact would close a loop (a gap > 0 keeps the solid a ball).

    Parent and child always touch and are skipped. Two bones two hops apart (siblings, or a bone and
    its grandparent) may touch within ``margin`` of the bone between them, where the contact is a
    triple one and closes no loop; only their samples further out count. Other pairs count in full.
    """
    s = np.linspace(0.0, 1.0, _SAMPLES)
    P = A[:, None, :] + s[None, :, None] * (B - A)[:, None, :]  # (b, S, 3)
    r0 = np.array([x.r0 for x in sk.bones])
    r1 = np.array([x.r1 for x in sk.bones])
    R = r0[:, None] + s[None, :] * (r1 - r0)[:, None]  # (b, S)
    nb = len(sk.bones)
    best = np.inf
    for i in range(nb):
        for j in range(i + 1, nb):
            if hops[i, j] < 2:
                continue
            gap = np.linalg.norm(P[i][:, None] - P[j][None], axis=-1) - R[i][:, None] - R[j][None]
            if hops[i, j] == 2:
                q = int(np.flatnonzero((hops[i] == 1) & (hops[j] == 1))[0])
                far_i = _clearance(P[i], A[q], B[q], sk.bones[q]) > R[i] + margin
                far_j = _clearance(P[j], A[q], B[q], sk.bones[q]) > R[j] + margin
                gap = gap[np.ix_(far_i, far_j)]
            if gap.size:
                best = min(best, float(gap.min()))
    return best


def _clearance(X: np.ndarray, a: np.ndarray, b: np.ndarray, bone: _Bone) -> np.ndarray:
    """Distance from points X (k, 3) to the axis of a bone minus its radius there (sampled taper)."""
    ab = b - a
    t = np.clip((X - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(X - (a + t[:, None] * ab), axis=1) - (bone.r0 + t * (bone.r1 - bone.r0))


def _pose(sk: _Skeleton, cls: str, pose: int, seed: int, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Bone endpoints of one pose; pose 0 is the rest pose.

    Joint swings are rejection-sampled until every loop-closing gap exceeds ``margin``, capped at 90 %
    of the rest pose's gap so that draws shrunk towards rest always end the search.
    """
    nb = len(sk.bones)
    A, B = _forward_kinematics(sk, [np.eye(3)] * nb)
    if pose == 0:
        return A, B
    hops = _tree_distance(sk)
    margin = min(margin, 0.9 * _contact_gap(sk, A, B, hops, margin))
    # crc32, not hash(): the stream must not depend on PYTHONHASHSEED
    rng = np.random.default_rng([seed, zlib.crc32(cls.encode()), pose])
    for attempt in range(_MAX_TRIES):
        u = rng.uniform(-1.0, 1.0, nb) * 0.95**attempt  # shrink towards rest when contacts persist
        g = rng.standard_normal((nb, 3))
        swings = []
        for bone, ui, gi in zip(sk.bones, u, g):
            axis = np.cross(bone.direction, gi)  # a swing: bending, no twist about the bone
            swings.append(_rotation(axis / np.linalg.norm(axis), bone.limit * ui))
        A, B = _forward_kinematics(sk, swings)
        if _contact_gap(sk, A, B, hops, margin) > margin:
            return A, B
    raise NumericalError(f"pose {pose} of {cls!r}: no contact-free pose in {_MAX_TRIES} draws (seed {seed})")


def _round_cone_sdf(X: np.ndarray, a: np.ndarray, b: np.ndarray, r0: float, r1: float) -> np.ndarray:
    """Exact signed distance (negative inside) from X (k, 3) to the hull of two balls (a, r0), (b, r1)."""
    ba = b - a
    l2 = ba @ ba
    rr = r0 - r1
    a2 = l2 - rr * rr
    pa = X - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    tip = np.sqrt(x2 + z2) / l2 - r1
    start = np.sqrt(x2 + y2) / l2 - r0
    side = (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - r0
    return np.where(np.sign(z) * a2 * z2 > k, tip, np.where(np.sign(y) * a2 * y2 < k, start, side))


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: equals min(a, b) where |a - b| >= k, lies below it by <= k / 4."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


@functools.lru_cache(maxsize=None)
def _rest_area(cls: str) -> float:
    """Surface area of the canonical rest pose, meshed at a fixed fine step (sets the class's grid step)."""
    sk = _BUILDERS[cls]()
    A, B = _forward_kinematics(sk, [np.eye(3)] * len(sk.bones))
    V, F = _mesh(_capsules(sk, A, B), np.full(3, _AREA_STEP))
    return float(face_areas(V, F).sum())


def _closed_and_oriented(F: np.ndarray, n: int) -> bool:
    """Every directed edge occurs once and so does its reverse: closed, edge-manifold, consistently oriented."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.unique(e[:, 0] * n + e[:, 1])
    return key.size == e.shape[0] and np.array_equal(key, np.unique(e[:, 1] * n + e[:, 0]))


def _euler(V: np.ndarray, F: np.ndarray) -> int:
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return len(V) - len(np.unique(e[:, 0] * len(V) + e[:, 1])) + len(F)


def _check_args(cls, pose, resolution) -> None:
    if cls not in _BUILDERS:
        raise ParameterError(f"cls: expected one of {', '.join(CLASSES)}, got {cls!r}")
    check_int("pose", pose, 0)
    check_int("resolution", resolution, MIN_RESOLUTION, MAX_RESOLUTION)


def _rng(seed: int, cls: str, pose: int, stream: int) -> np.random.Generator:
    # crc32, not hash(): the stream must not depend on PYTHONHASHSEED
    return np.random.default_rng([seed, zlib.crc32(cls.encode()), pose, stream])


def _vary(sk: _Skeleton, rng: np.random.Generator) -> _Skeleton:
    """The individual: every bone's length and radii scaled by its own factor exp(N(0, PROPORTION_SD))."""
    out = _Skeleton(sk.origin)
    out.names = dict(sk.names)
    z = np.clip(rng.standard_normal((len(sk.bones), 2)), -2.0, 2.0) * PROPORTION_SD
    for bone, (zl, zr) in zip(sk.bones, np.exp(z)):
        out.bones.append(_Bone(bone.parent, bone.t, bone.direction, bone.length * zl, bone.r0 * zr, bone.r1 * zr,
                               bone.limit))
    return out


def _capsules(sk: _Skeleton, A: np.ndarray, B: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    return [(a, b, bone.r0, bone.r1) for a, b, bone in zip(A, B, sk.bones)]


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _handles(sk, A, B, rng, h, tries):
    """Tiny handles: arches of two thin round cones standing on the thickest bone (genus + 1), ``tries`` draws."""
    i = int(np.argmax([min(x.r0, x.r1) * x.length for x in sk.bones]))
    a, b, bone = A[i], B[i], sk.bones[i]
    L = np.linalg.norm(b - a)
    u = (b - a) / L
    rho = HANDLE_SIZE * h
    out = []
    for _ in range(tries):
        n = np.cross(u, rng.standard_normal(3))
        n /= np.linalg.norm(n)
        t = rng.uniform(0.35, 0.65)
        apex = a + t * (b - a) + (bone.r0 + t * (bone.r1 - bone.r0) + 4.0 * rho) * n
        caps = []
        for s in (-1.0, 1.0):
            tf = t + s * 4.0 * rho / L
            foot = a + tf * (b - a) + (bone.r0 + tf * (bone.r1 - bone.r0) - rho) * n
            caps.append((foot, apex, rho, rho))
        out.append(caps)
    return out


def _contacts(sk, A, B, rng, h, tries):
    """Merged contacts: a thin bridge from the outer half of a limb's last bone to a part 3+ bones away,
    across one of the narrowest gaps (genus + 1); up to ``tries`` candidates, narrowest first."""
    hops = _tree_distance(sk)
    leaf = set(range(len(sk.bones))) - {x.parent for x in sk.bones}
    s = np.linspace(0.0, 1.0, _SAMPLES)
    P = A[:, None, :] + s[None, :, None] * (B - A)[:, None, :]
    R = np.array([[x.r0 + si * (x.r1 - x.r0) for si in s] for x in sk.bones])
    outer = s >= 0.5
    found = []
    for i in sorted(leaf):
        for j in np.flatnonzero(hops[i] >= 3):
            gap = np.linalg.norm(P[i][outer][:, None] - P[j][None], axis=-1) - R[i][outer][:, None] - R[j][None]
            k = np.unravel_index(np.argmin(gap), gap.shape)
            if CONTACT_MIN < gap[k] < CONTACT_REACH:
                found.append((float(gap[k]), int(i), int(j), P[i][outer][k[0]], P[j][k[1]]))
    found.sort(key=lambda x: x[:3])
    rho = max(CONTACT_RADIUS, 1.2 * h)
    out, used = [], set()
    for _, i, j, p, q in found:
        if (min(i, j), max(i, j)) not in used:
            used.add((min(i, j), max(i, j)))
            out.append([(p, q, rho, rho)])
    return out[:tries]


def _instance(cls: str, pose: int, seed: int) -> dict:
    """The seeded draws of one individual: size, proportions, grid, defect and noise (not the joint angles)."""
    r = _rng(seed, cls, pose, 1)
    scale = float(np.exp(r.uniform(-np.log1p(SCALE_RANGE), np.log1p(SCALE_RANGE))))
    sk = _vary(_BUILDERS[cls](), r)
    g = _rng(seed, cls, pose, 2)
    steps = np.exp(g.uniform(-np.log1p(ANISOTROPY), np.log1p(ANISOTROPY), 3))
    steps /= np.exp(np.log(steps).mean())  # geometric mean 1: the vertex count does not drift
    rotation = _random_rotation(g)
    d = _rng(seed, cls, pose, 3)
    defect = None
    if d.random() < DEFECT_RATE:
        defect = ("handle", "contact")[int(d.integers(2))]
    nr = _rng(seed, cls, pose, 4)
    return dict(scale=scale, skeleton=sk, steps=steps, rotation=rotation, defect=defect, defect_rng=d,
                noise=float(nr.uniform(*NOISE)), noise_rng=nr)


def generate_shape(
    cls: str, pose: int, resolution: int = 64, seed: int = 0, *, variation: bool = True, noise: float | None = None,
    details: bool = False,
):
    """Mesh of pose ``pose`` of class ``cls``: closed, one component, outward normals (positive signed volume).

    Deterministic in (cls, pose, resolution, seed); pose 0 is the rest pose (its joint angles ignore ``seed``),
    and the joint angles do not depend on ``resolution``. With ``variation`` (the default) each (pose, seed)
    is an individual of its class, every draw seeded by (seed, cls, pose): an overall size factor, its own
    bone lengths and radii, an anisotropic grid in a random orientation, sometimes one topological defect
    (a tiny handle or a merged contact, each adding one to the genus) and gaussian vertex noise (see the
    module docstring for the sizes). Without it the shape is the class's canonical skeleton at size 1,
    meshed on an axis-aligned cubic grid, noise-free and of genus 0.

    The grid step, ``VERTEX_SPACING * sqrt(rest area) / resolution`` (geometric mean over the axes), is shared
    by all poses of a class, so every mesh has about ``0.75 * resolution**2`` vertices whatever its class and
    size. Genus 0 (without a defect) from resolution 20 up; from 30 up no limb tip is lost (coarser grids may
    fuse fingers or drop thin tips, as the largest component is kept).

    Parameters
    ----------
    cls : str
        One of :data:`CLASSES`.
    pose : int
        >= 0.
    resolution : int
        >= 16.
    seed : int
        Seeds the joint angles of poses >= 1 and every individual draw.
    variation : bool
        Individual variation and perturbations (True) or the canonical shape (False).
    noise : float, optional
        Standard deviation of the vertex noise per coordinate, in mean edge lengths of the noise-free mesh;
        default: with ``variation`` a level drawn per shape uniformly in :data:`NOISE`, without it 0.
    details : bool
        Also return a dict: ``scale``, ``steps`` (grid steps per axis, before ``scale``), ``rotation`` (Q: the
        grid's axes are the columns of Q), ``defect`` (None, "handle" or
        "contact"; the one kept, see below), ``noise_sigma`` (model units), ``mean_edge`` (noise-free mesh).
        A defect whose mesh does not come out exactly one genus up is dropped (the mesh is remeshed without).

    Returns
    -------
    V : (n, 3) float array
    F : (m, 3) int64 array
        Counter-clockwise seen from outside.

    Raises
    ------
    ParameterError
        Unknown class, negative pose, resolution < 16 or a negative noise.
    MeshError
        When the cleaned marching-cubes surface is not closed and oriented (too coarse a grid).
    """
    _check_args(cls, pose, resolution)
    if noise is not None and not (isinstance(noise, (int, float)) and noise >= 0):
        raise ParameterError(f"noise: expected a number >= 0, got {noise!r}")
    h = VERTEX_SPACING * np.sqrt(_rest_area(cls)) / resolution
    if variation:
        inst = _instance(cls, int(pose), int(seed))
        sk, steps, Q, scale = inst["skeleton"], h * inst["steps"], inst["rotation"], inst["scale"]
    else:
        inst, sk, steps, Q, scale = None, _BUILDERS[cls](), np.full(3, h), np.eye(3), 1.0
    A, B = _pose(sk, cls, int(pose), int(seed), margin=POSE_GAP)
    caps = _capsules(sk, A, B)
    def mesh(extra):
        return _mesh([(Q.T @ a, Q.T @ b, r0, r1) for a, b, r0, r1 in caps + extra], steps)

    defect = None
    if inst is not None and inst["defect"] is not None:
        make = _handles if inst["defect"] == "handle" else _contacts
        # the first candidate whose mesh comes out exactly one genus up (a bridge may fuse with a third part,
        # an arch may close up or be missed by the grid); none: no defect
        for extra in make(sk, A, B, inst["defect_rng"], h, _DEFECT_TRIES):
            V, F = mesh(extra)
            if _closed_and_oriented(F, len(V)) and _euler(V, F) == 0:
                defect = inst["defect"]
                break
    if defect is None:
        V, F = mesh([])
    if not _closed_and_oriented(F, len(V)):
        raise MeshError(f"<demo {cls}{pose} resolution {resolution}>", "marching cubes surface is not closed")
    V = scale * (V @ Q.T)
    e = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    mean_edge = float(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1).mean())
    frac = (inst["noise"] if variation else 0.0) if noise is None else float(noise)
    sigma = frac * mean_edge
    if sigma > 0:
        r = inst["noise_rng"] if inst is not None else _rng(int(seed), cls, int(pose), 4)
        V = V + r.normal(0.0, sigma, V.shape)
    if details:
        return V, F, dict(scale=scale, steps=np.asarray(steps), rotation=Q, defect=defect, noise_sigma=sigma,
                          mean_edge=mean_edge)
    return V, F


def _mesh(caps, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the smooth union of round cones ``caps`` (a, b, r0, r1) on a grid of steps (hx, hy, hz)."""
    steps = np.asarray(steps, dtype=float)
    A = np.array([c[0] for c in caps])
    B = np.array([c[1] for c in caps])
    r = np.array([max(c[2], c[3]) for c in caps])[:, None]
    pad = 1.5 * BLEND + 2 * steps.max()
    lo = np.minimum(A - r, B - r).min(axis=0) - pad
    n = np.ceil((np.maximum(A + r, B + r).max(axis=0) + pad - lo) / steps).astype(int) + 1
    axes = [lo[d] + steps[d] * np.arange(n[d]) for d in range(3)]

    # Each bone is evaluated only on its own box grown by pad: beyond it the bone is further than pad,
    # which leaves every value that marching cubes interpolates (within a cell of the surface) unchanged.
    S = np.full((n[2], n[1], n[0]), 10.0 * pad)  # (z, y, x): raveled, x runs fastest as igl expects
    for a, b, r0, r1 in caps:
        rb = max(r0, r1) + pad
        i0 = [int(np.searchsorted(ax, min(a[d], b[d]) - rb)) for d, ax in enumerate(axes)]
        i1 = [int(np.searchsorted(ax, max(a[d], b[d]) + rb, side="right")) for d, ax in enumerate(axes)]
        block = (slice(i0[2], i1[2]), slice(i0[1], i1[1]), slice(i0[0], i1[0]))
        Z, Y, X = np.meshgrid(axes[2][block[0]], axes[1][block[1]], axes[0][block[2]], indexing="ij")
        d = _round_cone_sdf(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1), a, b, r0, r1)
        S[block] = _smooth_min(S[block], d.reshape(X.shape), BLEND)
    # keep every value off the isovalue so no marching-cubes vertex sits on a grid point (duplicates, slivers)
    eps = 0.02 * steps.min()
    S = np.where(np.abs(S) < eps, np.where(S < 0, -eps, eps), S).ravel()
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    GV = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)

    V, F, _ = igl.marching_cubes(S, GV, int(n[0]), int(n[1]), int(n[2]), 0.0)
    return _clean(np.asarray(V, dtype=float), np.asarray(F, dtype=np.int64), 1e-9 * steps.min())


def _clean(V: np.ndarray, F: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge duplicate vertices, drop collapsed faces, keep the largest component, orient outwards."""
    V, _, _, F = igl.remove_duplicate_vertices(V, F, tol)
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    n = len(V)
    rows = np.repeat(np.arange(len(F)), 3)
    inc = sp.csr_matrix((np.ones(rows.size), (rows, F.ravel())), shape=(len(F), n))
    _, label = connected_components(inc.T @ inc, directed=False)
    F = F[label[F[:, 0]] == np.argmax(np.bincount(label[F[:, 0]]))]
    used = np.unique(F)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    V, F = V[used], remap[F]
    volume = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
    if volume < 0:
        F = F[:, ::-1].copy()
    return V, F


def _mesh_text(V: np.ndarray, F: np.ndarray, fmt: str) -> str:
    if fmt == "off":
        head, vline, fline, base = f"OFF\n{len(V)} {len(F)} 0\n", "%.9g %.9g %.9g", "3 %d %d %d", 0
    else:
        head, vline, fline, base = "", "v %.9g %.9g %.9g", "f %d %d %d", 1  # OBJ counts from 1
    return head + "\n".join([vline % tuple(v) for v in V] + [fline % tuple(f) for f in (F + base)]) + "\n"


def generate_dataset(
    out_dir, classes=None, poses: int = 4, resolution: int = 64, seed: int = 0, fmt: str = "off"
) -> list[Path]:
    """Write ``<out_dir>/<cls><pose>.<fmt>`` for every class and pose, ``demo.cla`` (PSB) and ``README.txt``.

    Files are byte-identical between runs with the same arguments and each is written atomically. The
    class of a mesh is the leading letters of its file name (class names contain no digits).

    Parameters
    ----------
    out_dir : str or Path
        Created when missing.
    classes : sequence of str, optional
        Subset of :data:`CLASSES`, in the order wanted; default all.
    poses : int
        Poses per class, >= 1 (pose 0 is the rest pose).
    resolution, seed
        As in :func:`generate_shape`.
    fmt : {"off", "obj"}

    Returns
    -------
    list of Path
        The mesh files, class by class, pose by pose (not ``demo.cla`` or ``README.txt``).
    """
    classes = list(CLASSES if classes is None else ([classes] if isinstance(classes, str) else classes))
    unknown = [c for c in classes if c not in _BUILDERS]
    if unknown or not classes or len(set(classes)) != len(classes):
        raise ParameterError(f"classes: expected distinct names from {', '.join(CLASSES)}, got {classes!r}")
    check_int("poses", poses)
    if fmt not in FORMATS:
        raise ParameterError(f"fmt: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    _check_args(classes[0], 0, resolution)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths, rows = [], []
    for c in classes:
        for p in range(poses):
            V, F, info = generate_shape(c, p, resolution, seed, details=True)
            path = out / f"{c}{p}.{fmt}"
            write_text(path, _mesh_text(V, F, fmt))
            paths.append(path)
            rows.append(f"{path.name} {len(V)} {len(F)} {info['scale']:.3f} {info['defect'] or '-'}")

    write_cla(out / "demo.cla", {f"{c}{p}": c for c in classes for p in range(poses)})
    readme = [
        "owks demo dataset, written by owks_cli.demo.generator.generate_dataset",
        "Articulated shapes: smooth unions of round cones posed by forward kinematics, meshed by marching cubes;",
        "each shape is an individual of its class (size, proportions), meshed on its own anisotropic grid, with",
        "vertex noise and sometimes a topological defect (module docstring). Pose 0 is the rest pose.",
        f"classes: {' '.join(classes)}",
        f"poses per class: {poses}",
        f"resolution: {resolution}",
        f"seed: {seed}",
        f"format: {fmt}",
        f"blend: {BLEND}",
        "labels: demo.cla (PSB 1)",
        f"size factor: log-uniform in [1/{1 + SCALE_RANGE:g}, {1 + SCALE_RANGE:g}]; proportions sd {PROPORTION_SD}",
        f"grid anisotropy: {ANISOTROPY}; defect rate: {DEFECT_RATE}",
        f"vertex noise: {NOISE[0]}-{NOISE[1]} mean edge lengths",
        "file vertices faces size-factor defect:",
    ]
    write_text(out / "README.txt", "\n".join(readme + rows) + "\n")
    return paths
