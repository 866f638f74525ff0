import numpy as np
import pytest

from owks_cli.core.mesh.validate import clean_mesh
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
                       "components": 1}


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
