"""Demo dataset generator: mesh invariants checked from first principles, files, labels, determinism, and the
sizes of the individual variation and perturbations (measured on the meshes, not read from the generator)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from owks_cli.core.mesh.laplacian import cotangent_laplacian, normalize_unit_area
from owks_cli.core.spectral.eigen import eigenpairs
from owks_cli.demo.generator import (
    ANISOTROPY,
    CLASSES,
    NOISE,
    SCALE_RANGE,
    _round_cone_sdf,
    generate_dataset,
    generate_shape,
)
from owks_cli.errors import ParameterError

RES = 32
POSES = (0, 1, 2)


@pytest.fixture(scope="module")
def varied():
    """(cls, pose) -> (V, F, details): the individuals the demo dataset is made of."""
    return {(c, p): generate_shape(c, p, RES, details=True) for c in CLASSES for p in POSES}


@pytest.fixture(scope="module")
def meshes():
    """The canonical shapes: every class's own skeleton, size 1, cubic grid, no noise, no defect."""
    return {(c, p): generate_shape(c, p, RES, variation=False) for c in CLASSES for p in POSES}


def _edges(F):
    return np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)


def _mean_edge(V, F):
    e = _edges(F)
    return np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1).mean()


def _area(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()


def _parse_off(text):
    tok = text.split()
    assert tok[0] == "OFF"
    nv, nf = int(tok[1]), int(tok[2])
    V = np.array(tok[4 : 4 + 3 * nv], dtype=float).reshape(nv, 3)
    F = np.array(tok[4 + 3 * nv :], dtype=np.int64).reshape(nf, 4)
    assert np.all(F[:, 0] == 3)
    return V, F[:, 1:]


def _parse_cla(text):
    """PSB 1 classification file -> (model id -> class, declared class count, declared model count)."""
    lines = text.split("\n")
    assert lines[0] == "PSB 1" and lines[2] == ""
    n_classes, n_models = map(int, lines[1].split())
    rest = iter(line for line in lines[3:] if line.strip())
    labels = {}
    for _ in range(n_classes):
        name, parent, count = next(rest).split()
        assert parent == "0"
        for _ in range(int(count)):
            labels[next(rest).strip()] = name
    assert next(rest, None) is None
    return labels, n_classes, n_models


def test_class_names_are_letters_only():
    assert len(CLASSES) >= 5 and len(set(CLASSES)) == len(CLASSES)
    assert all(re.fullmatch("[a-z]+", c) for c in CLASSES)


def _assert_closed_oriented_single_component(V, F, genus):
    n = len(V)
    assert 0.5 * RES**2 < n < 1.2 * RES**2
    assert np.all(F >= 0) and np.all(F < n) and np.unique(F).size == n
    # closed and consistently oriented: each directed edge once, each reversed edge once
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    directed = {tuple(x) for x in e.tolist()}
    assert len(directed) == len(e)
    assert all((b, a) in directed for a, b in directed)
    # edge-manifold: every undirected edge in exactly two faces
    _, counts = np.unique(np.sort(e, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert n - counts.size + len(F) == 2 - 2 * genus  # Euler characteristic
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    assert connected_components(adj, directed=False)[0] == 1
    # outward: positive signed volume, and the cap of faces within 3 mean edges of the +x extreme has a +x
    # area-weighted normal (a cap, not the extreme vertex's fan: vertex noise may tilt a single fan)
    assert np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6 > 0
    cap = F[V[F].mean(axis=1)[:, 0] > V[:, 0].max() - 3 * _mean_edge(V, F)]
    assert np.cross(V[cap[:, 1]] - V[cap[:, 0]], V[cap[:, 2]] - V[cap[:, 0]]).sum(axis=0)[0] > 0


@pytest.mark.parametrize("key", [(c, p) for c in CLASSES for p in POSES], ids=lambda k: f"{k[0]}{k[1]}")
def test_closed_oriented_genus0_single_component(meshes, key):
    _assert_closed_oriented_single_component(*meshes[key], genus=0)


@pytest.mark.parametrize("key", [(c, p) for c in CLASSES for p in POSES], ids=lambda k: f"{k[0]}{k[1]}")
def test_individuals_are_closed_and_one_genus_up_per_defect(varied, key):
    V, F, info = varied[key]
    assert info["defect"] in (None, "handle", "contact")
    _assert_closed_oriented_single_component(V, F, genus=int(info["defect"] is not None))


def test_defects_occur_but_are_not_the_rule(varied):
    kinds = [info["defect"] for _, _, info in varied.values()]
    assert 0.15 * len(kinds) <= sum(k is not None for k in kinds) <= 0.7 * len(kinds)
    assert "handle" in kinds and "contact" in kinds


def test_individual_sizes_vary_as_documented(varied, meshes):
    """A noise-free individual's area over its canonical shape's = size factor squared (up to its proportions);
    the factors, measured as sqrt(area ratio), spread like log-uniform in [1 / (1 + SCALE_RANGE), 1 + SCALE_RANGE].
    Vertex noise then inflates the area further (roughness), by 10 to 50 % at the documented levels."""
    measured, drawn, inflation = [], [], []
    for (c, p), (V, F, info) in varied.items():
        W, G = generate_shape(c, p, RES, noise=0.0)
        measured.append(0.5 * np.log(_area(W, G) / _area(*meshes[c, p])))
        drawn.append(np.log(info["scale"]))
        inflation.append(_area(V, F) / _area(W, G))
    measured, drawn = np.array(measured), np.array(drawn)
    bound = np.log1p(SCALE_RANGE)
    assert np.all(np.abs(drawn) <= bound)
    assert np.abs(measured - drawn).max() < 0.06  # proportions move the area by a few percent only
    assert 0.5 * bound / np.sqrt(3) < measured.std() < 1.5 * bound / np.sqrt(3)  # sd of U(-b, b): b / sqrt(3)
    assert 1.05 < min(inflation) and max(inflation) < 1.6
    for c in CLASSES:  # a class is not one size: the area descriptor cannot be perfect by construction
        a = [_area(*varied[c, p][:2]) for p in POSES]
        assert max(a) / min(a) > 1.05, c


def test_vertex_noise_amplitude_is_as_documented():
    """Noise = the mesh minus its noise-free twin: zero-mean gaussian, sd a per-shape level in NOISE mean edges."""
    levels = []
    for cls, pose in [("biped", 1), ("hound", 2), ("star", 0), ("raptor", 3)]:
        V, F, info = generate_shape(cls, pose, RES, details=True)
        W, G = generate_shape(cls, pose, RES, noise=0.0)
        assert np.array_equal(F, G)  # noise moves vertices only
        d = (V - W).ravel()
        h = _mean_edge(W, G)
        level = d.std() / h
        assert NOISE[0] * 0.9 < level < NOISE[1] * 1.1
        assert abs(d.mean()) < 0.05 * level * h
        assert np.isclose(info["mean_edge"], h) and abs(level - info["noise_sigma"] / h) < 0.05 * level
        z = np.sort(d / d.std())  # gaussian: the quartiles of the standardised noise sit at -+0.674
        assert abs(z[len(z) // 4] + 0.674) < 0.05 and abs(z[3 * len(z) // 4] - 0.674) < 0.05
        levels.append(level)
    assert max(levels) - min(levels) > 0.05  # a level per shape, not one for all
    V, F = generate_shape("star", 0, RES, noise=0.2)
    W, G = generate_shape("star", 0, RES, noise=0.0)
    assert abs((V - W).std() / _mean_edge(W, G) - 0.2) < 0.02  # an explicit level is used as given


def test_grid_is_anisotropic_and_its_steps_are_the_mesh_spacing():
    """Marching-cubes vertices lie on grid edges: in the grid's frame about 2/3 of the coordinates along an axis
    sit on that axis's grid planes, which are ``scale * step`` apart."""
    ratios = []
    for cls, pose in [("biped", 1), ("quadruped", 2), ("hand", 3), ("snake", 4)]:
        V, F, info = generate_shape(cls, pose, RES, noise=0.0, details=True)
        G = (V @ info["rotation"]) / info["scale"]  # grid frame, model size
        steps = info["steps"]
        for d in range(3):
            x = G[:, d]
            vals, counts = np.unique(np.round(x, 9), return_counts=True)
            x0 = vals[np.argmax(counts)]  # the most crowded value is a grid plane
            k = (x - x0) / steps[d]
            on = np.abs(k - np.round(k)) < 1e-6
            assert 0.5 < on.mean() < 0.8, (cls, d)
            kk = np.unique(np.round(k[on]).astype(int))
            assert np.min(np.diff(kk)) == 1  # consecutive planes: the step is not a multiple of the spacing
        ratios.append(steps.max() / steps.min())
    assert max(ratios) > 1.1 and max(ratios) <= (1 + ANISOTROPY) ** 2 * (1 + 1e-9)


def test_close_classes_are_close(meshes):
    """The twin classes differ in a part only: a tail, limb and neck proportions (area within 25 %, while
    individuals of a class vary by up to (1 + SCALE_RANGE)**2 in area)."""
    for a, b in [("biped", "raptor"), ("quadruped", "hound"), ("quadruped", "centaur")]:
        ra = _area(*meshes[a, 0]) / _area(*meshes[b, 0])
        assert 0.8 < ra < 1.25 and max(ra, 1 / ra) < (1 + SCALE_RANGE) ** 2


@pytest.mark.parametrize("cls", CLASSES)
def test_poses_move_and_remesh_but_keep_area(meshes, cls):
    areas = []
    for p in POSES:
        V, F = meshes[cls, p]
        areas.append(_area(V, F))
        for q in POSES[:p]:
            W, G = meshes[cls, q]
            assert F.shape != G.shape or not np.array_equal(F, G)
            assert V.shape != W.shape or np.abs(V - W).max() > 0.05
    areas = np.array(areas)
    assert (areas.max() - areas.min()) / areas.mean() < 0.04  # near-isometric poses


def test_spectra_tell_classes_apart(meshes):
    """Intrinsic fingerprint: the nearest canonical shape by log Laplacian spectrum is always of the same class
    (the individuals, with their variation and defects, are meant to be harder)."""
    keys = list(meshes)
    X = []
    for k in keys:
        Vn, _, _ = normalize_unit_area(*meshes[k])
        L, mass = cotangent_laplacian(Vn, meshes[k][1])
        X.append(np.log(eigenpairs(L, mass, 7).evals[1:]))
    X = np.array(X)
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    assert [keys[j][0] for j in D.argmin(axis=1)] == [k[0] for k in keys]


def test_deterministic_and_seeded():
    V1, F1 = generate_shape("star", 2, 24, seed=3)
    V2, F2 = generate_shape("star", 2, 24, seed=3)
    assert np.array_equal(V1, V2) and np.array_equal(F1, F2)
    V3, _ = generate_shape("star", 2, 24, seed=4)
    assert V3.shape != V1.shape or np.abs(V3 - V1).max() > 0.05
    R0, _ = generate_shape("star", 0, 24, seed=0, variation=False)
    R1, _ = generate_shape("star", 0, 24, seed=9, variation=False)
    assert np.array_equal(R0, R1)  # the canonical rest pose ignores the seed
    I0, _ = generate_shape("star", 0, 24, seed=0)
    I1, _ = generate_shape("star", 0, 24, seed=9)
    assert I0.shape != I1.shape or np.abs(I0 - I1).max() > 0.01  # individuals in the rest pose differ


def test_round_cone_distance_matches_brute_force():
    rng = np.random.default_rng(0)
    a, b, r0, r1 = np.array([0.1, -0.2, 0.3]), np.array([0.9, 0.4, -0.1]), 0.3, 0.12
    X = a + rng.uniform(-0.5, 1.5, (400, 1)) * (b - a) + 0.3 * rng.standard_normal((400, 3))
    t = np.linspace(0.0, 1.0, 5001)
    C = a + t[:, None] * (b - a)
    # the hull of two balls is the union of the interpolated balls: outside, distance = min over t
    brute = (np.linalg.norm(X[:, None] - C[None], axis=-1) - (r0 + t * (r1 - r0))).min(axis=1)
    d = _round_cone_sdf(X, a, b, r0, r1)
    out = brute > 0
    assert out.sum() > 100 and (~out).sum() > 10
    assert np.allclose(d[out], brute[out], atol=1e-5)
    assert np.all(d[~out] <= 1e-9)


def test_dataset_files_labels_and_bytes(tmp_path):
    kw = dict(classes=["snake", "hand"], poses=2, resolution=20, seed=1)
    paths = generate_dataset(tmp_path / "a", **kw)
    generate_dataset(tmp_path / "b", **kw)
    names = ["snake0.off", "snake1.off", "hand0.off", "hand1.off"]
    assert [p.name for p in paths] == names
    assert sorted(x.name for x in (tmp_path / "a").iterdir()) == sorted(names + ["demo.cla", "README.txt"])
    for name in names + ["demo.cla", "README.txt"]:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()

    V, F = _parse_off(paths[3].read_text())
    W, G = generate_shape("hand", 1, 20, seed=1)
    assert np.array_equal(F, G)
    assert np.allclose(V, W, rtol=1e-8, atol=1e-12)

    row = next(line.split() for line in (tmp_path / "a" / "README.txt").read_text().splitlines()
               if line.startswith("hand1.off "))
    info = generate_shape("hand", 1, 20, seed=1, details=True)[2]
    assert row[1:] == [str(len(V)), str(len(F)), f"{info['scale']:.3f}", info["defect"] or "-"]
    labels, n_classes, n_models = _parse_cla((tmp_path / "a" / "demo.cla").read_text())
    assert (n_classes, n_models) == (2, 4)
    assert labels == {p.stem: re.match("[a-z]+", p.stem).group() for p in paths}
    readme = (tmp_path / "a" / "README.txt").read_text()
    assert "resolution: 20" in readme and "seed: 1" in readme and "poses per class: 2" in readme


def test_obj_format(tmp_path):
    (path,) = generate_dataset(tmp_path, classes=["snake"], poses=1, resolution=16, fmt="obj")
    rows = [line.split() for line in path.read_text().splitlines()]
    V = np.array([r[1:] for r in rows if r[0] == "v"], dtype=float)
    F = np.array([r[1:] for r in rows if r[0] == "f"], dtype=np.int64) - 1
    W, G = generate_shape("snake", 0, 16)
    assert np.array_equal(F, G) and np.allclose(V, W, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize(
    "call",
    [
        lambda: generate_shape("dragon", 0),
        lambda: generate_shape("biped", -1),
        lambda: generate_shape("biped", 0, resolution=15),
        lambda: generate_shape("biped", 0, resolution=24.0),
    ],
)
def test_shape_argument_errors(call):
    with pytest.raises(ParameterError):
        call()


@pytest.mark.parametrize(
    "kw",
    [
        dict(classes=["biped", "dragon"]),
        dict(classes=["biped", "biped"]),
        dict(poses=0),
        dict(resolution=8),
        dict(fmt="stl"),
    ],
)
def test_dataset_argument_errors(tmp_path, kw):
    with pytest.raises(ParameterError):
        generate_dataset(tmp_path / "d", **kw)
    assert not (tmp_path / "d").exists()
