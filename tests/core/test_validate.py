import numpy as np
import pytest

from owks_cli.core.mesh.validate import clean_mesh, corner_fans
from owks_cli.errors import MeshError

from conftest import icosphere


def tet():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return V, F


def test_clean_mesh_is_untouched():
    V, F = icosphere(2)
    m = clean_mesh("s.off", V, [F])
    assert m.repairs == [] and m.warnings == []
    np.testing.assert_array_equal(m.F, F)
    assert m.stats == {"n_vertices": len(V), "n_faces": len(F), "boundary_edges": 0, "nonmanifold_edges": 0,
                       "pinch_vertices": 0, "components": 1}


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda V, F: (V[:0], [F]), "no vertices"),
        (lambda V, F: (V, []), "no faces"),
        (lambda V, F: (np.where(np.arange(4)[:, None] == 2, np.nan, V), [F]), "NaN or inf coordinates at 1 vertices"),
        (lambda V, F: (np.where(np.arange(4)[:, None] == 0, np.inf, V), [F]), "NaN or inf"),
        (lambda V, F: (V, [np.vstack([F, [[0, 1, 9]]])]), "face 4 references vertex 9, valid range is 0..3"),
        (lambda V, F: (V, [np.vstack([F, [[0, -1, 2]]])]), "references vertex -1"),
        (lambda V, F: (np.zeros_like(V), [F]), "zero total surface area"),
        (lambda V, F: (np.outer(np.arange(4.0), [1, 2, 3]), [F]), "zero total"),  # collinear
    ],
)
def test_rejections_name_file_and_defect(mutate, message):
    V, polys = mutate(*tet())
    with pytest.raises(MeshError, match=message) as info:
        clean_mesh("dir/bad.off", V, polys)
    assert str(info.value).startswith("dir/bad.off: ")


def test_repairs_are_applied_and_recorded():
    V, F = tet()
    V = np.vstack([V, [[5, 5, 5]]])  # unreferenced vertex 4
    F = np.vstack([F, F[:1], [[0, 0, 1]], [[1, 2, 3][::-1]]])  # duplicate, repeated-index, reversed duplicate
    m = clean_mesh("r.off", V, [F])
    assert m.repairs == ["dropped 1 zero-area faces", "dropped 2 duplicate faces", "dropped 1 unreferenced vertices"]
    assert len(m.V) == 4 and len(m.F) == 4
    assert m.warnings == []


def test_unreferenced_vertex_in_the_middle_reindexes_faces():
    V, F = tet()
    V = np.vstack([V[:2], [[9, 9, 9]], V[2:]])
    F = np.where(F >= 2, F + 1, F)
    m = clean_mesh("u.off", V, [F])
    np.testing.assert_array_equal(m.V, tet()[0])
    np.testing.assert_array_equal(m.F, tet()[1])


def test_warnings_for_open_nonmanifold_and_components():
    V, F = tet()
    m = clean_mesh("open.off", V, [F[:3]])
    assert m.warnings == ["open surface: 3 boundary edges"]
    two = clean_mesh("two.off", np.vstack([V, V + 3]), [np.vstack([F, F + 4])])
    assert two.warnings == ["2 connected components (expect 2 near-zero eigenvalues)"]
    fin = np.vstack([V, [[1, 1, 1.0]]])
    nm = clean_mesh("nm.off", fin, [np.vstack([F, [[1, 2, 4]]])])
    assert "1 non-manifold edges" in nm.warnings


@pytest.mark.parametrize("n", [7, 50_000, 3_000_000])  # the last: n^3 overflows int64, numpy's row unique is used
def test_unique_rows_are_numpy_unique_rows(n):
    from owks_cli.core.mesh.validate import _unique_rows

    rng = np.random.default_rng(n)
    for w in (2, 3):
        rows = np.sort(rng.integers(0, n, (4000, w)), axis=1)
        rows[::7] = rows[3]  # repeats
        rows[:, -1][::11] = n - 1  # the largest index
        for kwargs in ({"return_index": True}, {"return_counts": True}):
            got, want = _unique_rows(rows, n, **kwargs), np.unique(rows, axis=0, **kwargs)
            np.testing.assert_array_equal(got[1], want[1])
            assert len(got[0]) == len(want[0])


def test_small_components_are_dropped_by_their_share_of_the_area_and_said():
    from owks_cli.core.mesh.validate import clean_mesh

    from conftest import icosphere

    V, F = icosphere(2)
    speck = V * 0.05 + [3.0, 0.0, 0.0]  # area 0.25 % of the sphere's
    twin = V + [0.0, 3.0, 0.0]  # a second sphere as large: kept
    V3 = np.vstack([V, speck, twin])
    F3 = np.vstack([F, F + len(V), F + 2 * len(V)])
    whole = clean_mesh("m.off", V3, [F3])
    assert whole.stats["components"] == 3 and not whole.repairs
    kept = clean_mesh("m.off", V3, [F3], min_component_area=0.01)
    assert kept.stats["components"] == 2 and len(kept.F) == 2 * len(F) and len(kept.V) == 2 * len(V)
    assert any("dropped 1 of 3 connected components" in r and "0.12% of the area" in r for r in kept.repairs)
    # the largest component stays whatever the threshold: here the first sphere, 55 % of the area
    V4 = np.vstack([V, 0.9 * V + [0.0, 3.0, 0.0]])
    only = clean_mesh("m.off", V4, [np.vstack([F, F + len(V)])], min_component_area=0.49)
    assert only.stats["components"] == 1 and np.array_equal(only.V, V)


def _glued_spheres():
    """Two unit icospheres 2 apart, the +x pole of the first glued onto the -x pole of the second."""
    V, F = icosphere(3)
    a, b = int(np.argmax(V[:, 0])), len(V) + int(np.argmin(V[:, 0]))
    F2 = np.vstack([F, F + len(V)])
    F2[F2 == b] = a
    return np.vstack([V, V + [2.0, 0, 0]]), F2, a


def test_corner_fans_find_the_vertex_where_two_parts_touch():
    V, F, a = _glued_spheres()
    fans = corner_fans(F, len(V))
    per_vertex = {v: len(set(fans[F == v])) for v in np.unique(F)}
    assert per_vertex[a] == 2 and all(k == 1 for v, k in per_vertex.items() if v != a)
    bowtie = np.array([[0, 1, 2], [0, 3, 4]])  # two triangles sharing vertex 0 only
    f = corner_fans(bowtie, 5)
    assert f[0, 0] != f[1, 0] and len(np.unique(f)) == 6


def test_a_pinch_is_warned_about_and_split_on_request():
    V, F, a = _glued_spheres()
    kept = clean_mesh("g.off", V, [F])
    assert kept.stats["pinch_vertices"] == 1 and kept.stats["components"] == 1
    assert any(w.startswith("1 pinch vertices") and "mesh.split_pinches" in w for w in kept.warnings)
    split = clean_mesh("g.off", V, [F], split_pinches=True)
    assert "split 1 pinch vertices (faces meeting in a single point) into 2" in split.repairs
    assert split.stats["pinch_vertices"] == 0 and split.stats["components"] == 2
    assert len(split.F) == len(F) and len(split.V) == len(kept.V) + 1
    # the copy sits where the pinch was, and each sphere is whole again (Euler characteristic 2 each)
    np.testing.assert_array_equal(split.V[-1], V[a])
    E = np.unique(np.sort(np.concatenate([split.F[:, [0, 1]], split.F[:, [1, 2]], split.F[:, [2, 0]]]), axis=1),
                  axis=0)
    assert len(split.V) - len(E) + len(split.F) == 4


def test_splitting_a_mesh_without_pinches_changes_nothing():
    V, F = icosphere(3)
    plain, split = clean_mesh("s.off", V, [F]), clean_mesh("s.off", V, [F], split_pinches=True)
    np.testing.assert_array_equal(plain.V, split.V)
    np.testing.assert_array_equal(plain.F, split.F)
    assert split.repairs == []


def test_a_pinch_gives_an_eigenvalue_near_zero_that_the_split_removes():
    from owks_cli.core.mesh.laplacian import cotangent_laplacian
    from owks_cli.core.spectral.eigen import eigenpairs

    V, F, _ = _glued_spheres()
    one = eigenpairs(*cotangent_laplacian(*icosphere(3)), k=10).evals  # a single unit sphere: 0, then l (l + 1)
    glued = eigenpairs(*cotangent_laplacian(*(lambda m: (m.V, m.F))(clean_mesh("g", V, [F]))), k=10).evals
    split = clean_mesh("g", V, [F], split_pinches=True)
    apart = eigenpairs(*cotangent_laplacian(split.V, split.F), k=9).evals
    assert 1e-6 < glued[1] < 0.1 * one[1]  # the pinch's own: neither zero nor the sphere's 2
    # split, two whole spheres: their spectra's union, each eigenvalue twice
    np.testing.assert_allclose(apart[:2], 0, atol=1e-8)
    np.testing.assert_allclose(apart[2:8], one[1:4].repeat(2), rtol=1e-5)  # a 6-fold eigenvalue, to the solver tol
