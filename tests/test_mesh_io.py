import numpy as np
import pytest

from owks_cli.core.mesh.validate import triangulate
from owks_cli.errors import MeshError
from owks_cli.io.mesh_io import discover, read_mesh, write_ply

from conftest import icosphere, write_off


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


def test_obj_with_slashes_negative_indices_and_polygons(tmp_path):
    p = tmp_path / "o.obj"
    p.write_text("# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf -4 -2 -1\n")
    V, polys = read_mesh(p)
    assert V.shape == (4, 3)
    assert [g.tolist() for g in polys] == [[[0, 2, 3]], [[0, 1, 2, 3]]]
    for bad, msg in [("v 0 0\n", "line 1: expected 'v x y z'"), ("v 0 0 0\nf 1 a 2\n", "line 2: expected integer"),
                     ("f 1 2 3\n", "no vertices"), ("v 0 0 0\nf 1 0 1\n", "nonzero 1-based")]:
        p.write_text(bad)
        with pytest.raises(MeshError, match=msg):
            read_mesh(p)


def test_stl_ascii_and_binary_merge_shared_corners(tmp_path, sphere3):
    V, F = sphere3
    V = V.astype(np.float32).astype(float)  # STL stores float32
    facets = "".join("facet normal 0 0 0\nouter loop\n"
                     + "".join(f"vertex {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in V[f])
                     + "endloop\nendfacet\n" for f in F)
    (tmp_path / "a.stl").write_text("solid s\n" + facets + "endsolid s\n")
    rec = np.zeros(len(F), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["v"] = V[F]
    (tmp_path / "b.stl").write_bytes(b"\0" * 80 + np.uint32(len(F)).tobytes() + rec.tobytes())
    for name in ("a.stl", "b.stl"):
        W, polys = read_mesh(tmp_path / name)
        assert len(W) == len(V)
        # Same triangles as the input, up to the vertex renumbering.
        np.testing.assert_allclose(np.sort(W[polys[0]].reshape(-1, 9), axis=0), np.sort(V[F].reshape(-1, 9), axis=0))
    (tmp_path / "c.stl").write_text("solid s\nvertex 0 0 0\nvertex 1 0 0\n")
    with pytest.raises(MeshError, match="3 vertices per facet"):
        read_mesh(tmp_path / "c.stl")
    (tmp_path / "d.stl").write_bytes(b"\x01" * 100)
    with pytest.raises(MeshError, match="not an STL file"):
        read_mesh(tmp_path / "d.stl")


def test_binary_ply_big_and_little_endian(tmp_path, sphere3):
    V, F = sphere3
    for order, name in (("<", "binary_little_endian"), (">", "binary_big_endian")):
        head = (f"ply\nformat {name} 1.0\ncomment hand-written\nelement vertex {len(V)}\nproperty float x\n"
                f"property float y\nproperty float z\nproperty uchar red\nelement face {len(F)}\n"
                "property list uchar int vertex_indices\nend_header\n").encode()
        verts = np.zeros(len(V), np.dtype([("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"), ("r", "u1")]))
        verts["x"], verts["y"], verts["z"] = V.T
        faces = np.zeros(len(F), np.dtype([("n", "u1"), ("i", order + "i4", 3)]))
        faces["n"], faces["i"] = 3, F
        (tmp_path / "b.ply").write_bytes(head + verts.tobytes() + faces.tobytes())
        W, polys = read_mesh(tmp_path / "b.ply")
        np.testing.assert_allclose(W, V.astype(np.float32))
        np.testing.assert_array_equal(polys[0], F)
        (tmp_path / "t.ply").write_bytes(head + verts.tobytes() + faces.tobytes()[:-5])
        with pytest.raises(MeshError, match="truncated PLY body"):
            read_mesh(tmp_path / "t.ply")


def test_broken_link_is_reported_not_skipped(tmp_path):
    (tmp_path / "gone.off").symlink_to(tmp_path / "nowhere.off")
    (mid, path), = discover([tmp_path])
    assert mid == "gone"
    with pytest.raises(MeshError, match="gone.off: cannot read file"):
        read_mesh(path)


def _off_variants():
    """OFF texts the fast path reads, ones it hands on, and broken ones (name, text)."""
    rng = np.random.default_rng(3)
    V = rng.normal(size=(6, 3)) * 10.0 ** rng.integers(-8, 8, size=(6, 1))
    F = [[0, 1, 2], [2, 1, 3], [3, 4, 5], [5, 0, 3]]
    head = "OFF\n6 4 0\n"

    def body(vfmt="{!r} {!r} {!r}", sep=" ", end="\n", faces=F):
        verts = [vfmt.format(*map(float, v)).replace(" ", sep) for v in V]
        return end.join(verts + [sep.join(map(str, [len(f), *f])) for f in faces]) + end

    yield "repr floats", head + body()
    yield "printf floats", head + body("{:.6f} {:.6e} {:+.3g}")
    yield "tabs and spaces", head + body(sep=" \t  ")
    yield "CRLF", head.replace("\n", "\r\n") + body(end="\r\n")
    yield "no final newline", (head + body()).rstrip("\n")
    yield "colour columns on vertices", head + body("{!r} {!r} {!r} 255 0 0")
    yield "short and dotted floats", (head + "\n".join([".5 5. +1.5", "-0 1e-3 1E+3", "nan inf -inf", "1_0 2 3",
                                                       "0 0 0", "1 1 1"])
                                      + "\n3 0 1 2\n3 2 1 3\n3 3 4 5\n3 5 0 3\n")
    yield "colour columns on faces", head + body(faces=[f + [9, 9, 9] for f in F])
    yield "a quad", "OFF\n6 3 0\n" + body(faces=[[0, 1, 2, 3], [3, 4, 5], [5, 0, 3]])
    yield "counts without edges", "OFF\n6 4\n" + body()
    yield "counts on the keyword's line", "OFF 6 4 0\n" + body()
    yield "a blank line", head + body().replace("\n", "\n\n", 1)
    yield "a comment", head + "# made by hand\n" + body()
    yield "underscored index", head + body(faces=[[0, 1, 2], [2, 1, 3], [3, 4, 5], [5, 0, "0_3"]])
    yield "index past int64", head + body(faces=F[:3] + [[5, 0, 2 ** 63]])
    yield "index at -2^63", head + body(faces=F[:3] + [[5, 0, -2 ** 63]])
    yield "index out of the mesh", head + body(faces=F[:3] + [[5, 0, 60]])
    yield "float index", head + body(faces=F[:3] + [[5, 0, "3.0"]])
    yield "a short vertex line", head + body().replace(f"{float(V[2, 2])!r}\n", "\n", 1)
    yield "a word for a coordinate", head + body().replace(repr(float(V[1, 0])), "one", 1)
    yield "more lines than declared", head + body() + "3 0 1 2\n"
    yield "fewer lines than declared", "OFF\n7 4 0\n" + body()
    yield "a face of 3 listing 2", head + body(faces=F[:3] + [[5, 0]]).replace("2 5 0", "3 5 0")


@pytest.mark.parametrize("name, text", list(_off_variants()))
def test_fast_off_path_reads_as_the_line_parser(tmp_path, monkeypatch, name, text):
    """The numpy path for plain OFF files gives the line-by-line parser's arrays bit for bit, or hands the file on."""
    import owks_cli.io.mesh_io as mesh_io

    p = tmp_path / "m.off"
    p.write_bytes(text.encode())

    def outcome():
        try:
            V, polys = read_mesh(p)
            return V, polys
        except MeshError as exc:
            return str(exc)

    fast = outcome()
    monkeypatch.setattr(mesh_io, "_parse_plain_off", lambda text, max_vertices: None)
    slow = outcome()
    if isinstance(slow, str):
        assert fast == slow
        return
    np.testing.assert_array_equal(fast[0], slow[0])
    assert fast[0].dtype == slow[0].dtype == float
    assert [P.tolist() for P in fast[1]] == [P.tolist() for P in slow[1]]
    assert all(P.dtype == np.int64 for P in fast[1])
    monkeypatch.undo()
    plain = mesh_io._parse_plain_off(text, None) is not None
    assert plain == (name in {"repr floats", "printf floats", "tabs and spaces", "CRLF", "no final newline",
                              "colour columns on vertices", "index out of the mesh"})


def test_fast_off_path_honours_the_vertex_limit(tmp_path, sphere3):
    V, F = sphere3
    path = write_off(tmp_path / "s.off", V, F)
    with pytest.raises(MeshError, match=f"{len(V)} vertices exceed the configured limit of 10"):
        read_mesh(path, max_vertices=10)


def test_obj_negative_indices_past_the_first_vertex_name_the_line_and_the_index(tmp_path):
    path = tmp_path / "neg.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -5 -6 -7\n")
    with pytest.raises(MeshError, match="line 4: face index -5 counts back past the first vertex \\(3 vertices"):
        read_mesh(path)
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n")  # the three vertices, counted back: fine
    V, polygons = read_mesh(path)
    assert polygons[0].tolist() == [[0, 1, 2]]


def test_a_truncated_binary_stl_whose_header_says_solid_is_named_so(tmp_path):
    import struct

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
    data = (b"solid made by a binary exporter".ljust(80) + struct.pack("<I", len(faces))
            + b"".join(struct.pack("<3f", 0, 0, 0) + V[list(f)].tobytes() + b"\0\0" for f in faces))
    (tmp_path / "whole.stl").write_bytes(data)
    assert read_mesh(tmp_path / "whole.stl")[0].shape == (4, 3)
    (tmp_path / "cut.stl").write_bytes(data[:-1])
    with pytest.raises(MeshError, match="a binary STL .* of 4 triangles should have 284 bytes, has 283: truncated"):
        read_mesh(tmp_path / "cut.stl")
