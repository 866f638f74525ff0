"""owks_cli.core.mesh.perturb: each family is deterministic for a seed and does what it says (face counts, hole
counts, noise level, removed area, scale), checked by independent computations on an icosphere."""

from __future__ import annotations

import numpy as np
import pytest

from owks_cli.core.mesh.perturb import FAMILIES, mean_edge_length, perturb
from owks_cli.errors import ParameterError

from conftest import icosphere

V0, F0 = icosphere(4)  # 2562 vertices on the unit sphere: the normal at a vertex is the vertex itself


def _area(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()


def _boundary_loops(F) -> int:
    """Connected loops of the edges that belong to one triangle only (union-find over their vertices)."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    edges, counts = np.unique(E, axis=0, return_counts=True)
    boundary = edges[counts == 1]
    parent = {v: v for v in boundary.ravel()}

    def find(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b in boundary:
        parent[find(a)] = find(b)
    return len({find(v) for v in parent})


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_is_deterministic_for_a_seed(family):
    a, b = perturb(V0, F0, family, 2, seed=7), perturb(V0, F0, family, 2, seed=7)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[1].min() >= 0 and a[1].max() < len(a[0])
    if family not in ("decimation", "scale"):  # no random choice; one of two signs (tested below)
        other = perturb(V0, F0, family, 2, seed=8)
        assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(other, a))


@pytest.mark.parametrize("strength", [1, 3, 5])
def test_noise_moves_along_the_normals_by_its_sigma(strength):
    V, F = perturb(V0, F0, "noise", strength, seed=1)
    np.testing.assert_array_equal(F, F0)
    d = V - V0
    radial = np.einsum("ij,ij->i", d, V0)  # the unit sphere's normal at a vertex is the vertex
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), np.abs(radial), rtol=0.02, atol=1e-12)
    sigma = 0.1 * strength * mean_edge_length(V0, F0)
    assert np.std(radial) == pytest.approx(sigma, rel=0.06)


def test_shot_noise_moves_its_share_of_vertices_by_three_edge_lengths():
    V, _ = perturb(V0, F0, "shot-noise", 4, seed=2)
    moved = np.linalg.norm(V - V0, axis=1)
    assert np.count_nonzero(moved) == round(0.02 * len(V0))
    np.testing.assert_allclose(moved[moved > 0], 3 * mean_edge_length(V0, F0), rtol=0.02)


@pytest.mark.parametrize("strength", [1, 4])
def test_decimation_keeps_its_share_of_the_faces_on_the_surface(strength):
    V, F = perturb(V0, F0, "decimation", strength, seed=0)
    assert len(F) <= int((1 - 0.15 * strength) * len(F0)) and len(F) > 0.9 * (1 - 0.15 * strength) * len(F0)
    assert np.abs(np.linalg.norm(V, axis=1) - 1).max() < 0.05  # still the unit sphere
    assert _boundary_loops(F) == 0  # a closed mesh stays closed


@pytest.mark.parametrize("strength", [1, 3, 5])
def test_holes_are_as_many_as_the_strength(strength):
    V, F = perturb(V0, F0, "holes", strength, seed=3)
    assert _boundary_loops(F) == strength
    assert len(V) < len(V0) and len(F) < len(F0)


@pytest.mark.parametrize("strength", [1, 4])
def test_a_partial_cut_removes_its_share_of_the_area(strength):
    V, F = perturb(V0, F0, "partial", strength, seed=4)
    removed = 1 - _area(V, F) / _area(V0, F0)
    face = _area(V0, F0) / len(F0)
    assert abs(removed - 0.05 * strength) < 2 * face / _area(V0, F0)
    assert _boundary_loops(F) == 1  # one cut, one boundary


def test_scale_multiplies_every_coordinate_by_its_factor():
    factors = set()
    for seed in range(8):
        V, F = perturb(V0, F0, "scale", 2, seed=seed)
        factor = np.linalg.norm(V[0]) / np.linalg.norm(V0[0])
        np.testing.assert_allclose(V, factor * V0)
        np.testing.assert_array_equal(F, F0)
        factors.add(round(factor, 12))
    assert factors == {round(2 ** 0.5, 12), round(2 ** -0.5, 12)}


@pytest.mark.parametrize("args, match", [
    (("wobble", 1), "family: expected one of noise"),
    (("noise", 0), "strength"),
    (("noise", 6), "strength"),
    (("noise", 2.0), "strength"),
])
def test_bad_arguments_are_refused(args, match):
    with pytest.raises(ParameterError, match=match):
        perturb(V0, F0, *args)


def test_bad_meshes_are_refused():
    with pytest.raises(ParameterError, match="F: expected indices"):
        perturb(V0, F0 + len(V0), "noise", 1)
    with pytest.raises(ParameterError, match="F: expected integer"):
        perturb(V0, F0.astype(float), "noise", 1)


def _components(V, F) -> int:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    return connected_components(A, directed=False)[0]


@pytest.mark.parametrize("strength", [1, 3, 5])
def test_micro_holes_remove_their_share_of_single_faces(strength):
    V, F = perturb(V0, F0, "micro-holes", strength, seed=1)
    assert len(F) == len(F0) - round(0.004 * strength * len(F0))
    assert len(V) == len(V0)  # a single face's vertices keep their other faces
    rows = {tuple(sorted(f)) for f in F0.tolist()}
    assert {tuple(sorted(f)) for f in F.tolist()} <= rows  # nothing added or moved
    assert _boundary_loops(F) <= len(F0) - len(F)  # each removed face a small hole (neighbours may merge)


@pytest.mark.parametrize("strength", [1, 3])
def test_shortcuts_glue_vertices_far_apart_along_the_surface(strength):
    V, F = perturb(V0, F0, "shortcuts", strength, seed=2)
    assert len(V) == len(V0) - strength  # each shortcut glues one vertex onto another
    # gluing two vertices of a sphere makes a pinch: the Euler characteristic V - E + F drops by one each
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    assert len(V) - len(E) + len(F) == 2 - strength
    assert _components(V, F) == 1


@pytest.mark.parametrize("strength", [1, 4])
def test_extra_components_are_small_pieces_off_the_surface(strength):
    V, F = perturb(V0, F0, "extra-components", strength, seed=3)
    assert _components(V, F) == 1 + strength and len(F) == len(F0) + 8 * strength
    extra = V[len(V0):]
    h = mean_edge_length(V0, F0)
    assert np.all(np.abs(np.linalg.norm(extra, axis=1) - 1.0) > 1.5 * h)  # off the unit sphere
    np.testing.assert_array_equal(V[:len(V0)], V0)


def _elongation(V, F):
    """Per triangle, how much farther its edges spread one way than the other in its plane: the square root of the
    ratio of the two nonzero eigenvalues of the sum of its edges' outer products (1 for an equilateral triangle)."""
    E = np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 1]], V[F[:, 0]] - V[F[:, 2]]], axis=1)
    w = np.linalg.eigvalsh(np.einsum("tki,tkj->tij", E, E))
    return np.sqrt(w[:, 2] / w[:, 1])


@pytest.mark.parametrize("strength", [1, 3])
def test_anisotropic_remeshing_elongates_new_triangles_on_the_surface(strength):
    V, F = perturb(V0, F0, "anisotropic", strength, seed=4)
    assert len(F) == len(F0) and _boundary_loops(F) == 0
    assert np.abs(np.linalg.norm(V, axis=1) - 1).max() < 0.005  # on the (inscribed) unit sphere
    assert _area(V, F) == pytest.approx(_area(V0, F0), rel=0.01)
    nearest = np.min(np.linalg.norm(V[:, None] - V0[None], axis=2), axis=1)
    assert nearest.min() > 1e-6  # every vertex a new one
    assert np.median(_elongation(V0, F0)) < 1.05
    assert 0.75 * (1 + strength) < np.median(_elongation(V, F)) < 1.1 * (1 + strength)


@pytest.mark.parametrize("family", ["decimation", "anisotropic"])
def test_edge_collapses_refuse_a_non_manifold_mesh(family):
    a, b = F0[0, :2]
    V = np.vstack([V0, [[0.0, 0.0, 0.0]]])
    F = np.vstack([F0, [[a, b, len(V0)]]])  # a third triangle on the edge (a, b)
    with pytest.raises(ParameterError, match=f"{family} expected an edge-manifold mesh, got 1 edges"):
        perturb(V, F, family, 1)
