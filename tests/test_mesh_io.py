import numpy as np
import pytest

from conftest import icosphere, write_off
from owks_cli.errors import MeshError
from owks_cli.mesh_io import discover, read_mesh, write_ply
from owks_cli.validate import triangulate


def test_off_roundtrip_matches_written_arrays(tmp_path, sphere3):
    V, F = sphere3
    path = write_off(tmp_path / "s.off", V, F)
    W, polys = read_mesh(path)
    np.testing.assert_array_equal(W, V)
    assert len(polys) == 1
    np.testing.assert_array_equal(polys[0], F)


def test_off_with_comments_counts_on_header_line_and_colours(tmp_path):
    p = tmp_path / "c.off"
    p.write_text("COFF 4 2 0 # header with counts\n# a comment\n0 0 0 255 0 0 255\n1 0 0 1 2 3 4\n"
                 "0 1 0 1 2 3 4\n\n1 1 0 1 2 3 4\n3 0 1 2\n3 1 3 2 200 10 10\n")
    V, polys = read_mesh(p)
    assert V.shape == (4, 3) and polys[0].tolist() == [[0, 1, 2], [1, 3, 2]]


def test_polygons_are_grouped_and_fan_triangulated(tmp_path):
    p = tmp_path / "q.off"
    p.write_text("OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 2 0\n4 0 1 2 3\n3 3 2 4\n")
    _, polys = read_mesh(p)
    F, split = triangulate(polys)
    assert split == 1
    assert sorted(map(tuple, F.tolist())) == [(0, 1, 2), (0, 2, 3), (3, 2, 4)]


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "empty file"),
        ("   \n\n", "empty file"),
        ("PLY\n3 1 0\n", "expected the keyword OFF"),
        ("OFF\n", "truncated"),
        ("OFF\nthree 1 0\n", "expected 'n_vertices"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n", "truncated: header declares 3 vertices and 1 faces"),
        ("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", "line 4: expected 3 vertex coordinates"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 x\n", "line 6: expected integer face indices"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n", "face declares 4 vertices, has 3"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n", "more data than the header declares"),
        ("OFF\n-3 1 0\n", "negative counts"),
        ("4OFF\n3 1 0\n", "unsupported OFF variant"),
    ],
)
def test_malformed_off_names_file_and_defect(tmp_path, content, message):
    p = tmp_path / "bad.off"
    p.write_text(content)
    with pytest.raises(MeshError, match=message) as info:
        read_mesh(p)
    assert str(p) in str(info.value) and "\n" not in str(info.value)


def test_binary_garbage_and_unknown_suffix(tmp_path):
    p = tmp_path / "g.off"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(MeshError, match="binary"):
        read_mesh(p)
    q = tmp_path / "g.obj"
    q.write_bytes(b"\x00\x01garbage")
    with pytest.raises(MeshError, match="g.obj"):
        read_mesh(q)
    with pytest.raises(MeshError, match="unsupported suffix"):
        read_mesh(tmp_path / "x.vtk")
    with pytest.raises(MeshError, match="cannot read"):
        read_mesh(tmp_path / "missing.off")


def test_obj_and_ply_through_libigl(tmp_path, sphere3):
    V, F = sphere3
    write_ply(tmp_path / "s.ply", V, F)
    W, polys = read_mesh(tmp_path / "s.ply")
    np.testing.assert_allclose(W, V, atol=1e-6)
    np.testing.assert_array_equal(polys[0], F)
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    (tmp_path / "s.obj").write_text("\n".join(lines) + "\n")
    W, polys = read_mesh(tmp_path / "s.obj")
    np.testing.assert_allclose(W, V)
    np.testing.assert_array_equal(polys[0], F)


def test_discover_ids_are_relative_paths_without_suffix(tmp_path):
    V, F = icosphere(0)
    for name in ["a.off", "sub/b.OFF", "sub/deeper/c.off", ".hidden/d.off", "notes.txt"]:
        write_off(tmp_path / name, V, F) if name.lower().endswith(".off") else (tmp_path / name).write_text("x")
    ids = [mid for mid, _ in discover([tmp_path])]
    assert ids == ["a", "sub/b", "sub/deeper/c"]
    assert [mid for mid, _ in discover([tmp_path / "a.off"])] == ["a"]
    with pytest.raises(MeshError, match="no such file"):
        discover([tmp_path / "nope"])
    with pytest.raises(MeshError, match="no OFF/OBJ/PLY/STL"):
        discover([_empty(tmp_path)])
    with pytest.raises(MeshError, match="also used by"):
        write_off(tmp_path / "other" / "a.off", V, F)
        discover([tmp_path / "a.off", tmp_path / "other" / "a.off"])


def _empty(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    return d
