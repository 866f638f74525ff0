"""Hostile inputs: each ends in seconds with bounded memory, as a one-line MeshError naming the file and the
defect (or a correct result) -- never a hang, a traceback or a mesh that silently vanishes."""

import os
import signal
import socket
import stat
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from owks_cli.errors import MeshError
from owks_cli.io import mesh_io
from owks_cli.io.mesh_io import discover, read_mesh

TETRA_V = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
TETRA_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
TETRA_OFF = "OFF\n4 4 0\n" + TETRA_V + "".join(f"3 {a} {b} {c}\n" for a, b, c in TETRA_F)
TETRA_OBJ = "".join(f"v {ln}\n" for ln in TETRA_V.splitlines()) + "".join(
    f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in TETRA_F)
TETRA_STL = "solid t\n" + "".join(
    "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {TETRA_V.splitlines()[i]}\n" for i in f)
    + "endloop\nendfacet\n" for f in TETRA_F) + "endsolid t\n"
XYZ = "property float x\nproperty float y\nproperty float z\n"
INDICES = "element face 4\nproperty list uchar int vertex_indices\n"


def ply(middle: str = "", body: str = TETRA_V + "".join(f"3 {a} {b} {c}\n" for a, b, c in TETRA_F),
        fmt: str = "ascii", faces: str = INDICES) -> bytes:
    return f"ply\nformat {fmt} 1.0\nelement vertex 4\n{XYZ}{middle}{faces}end_header\n{body}".encode()


def bin_ply(middle: str = "", faces: str = INDICES, face_records: bytes | None = None) -> bytes:
    verts = np.array([[float(t) for t in ln.split()] for ln in TETRA_V.splitlines()], "<f4").tobytes()
    if face_records is None:
        face_records = b"".join(b"\x03" + np.array(f, "<i4").tobytes() for f in TETRA_F)
    return ply(middle, "", "binary_little_endian", faces) + verts + face_records


def write(path: Path, content) -> Path:
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def refused(path, message: str) -> None:
    with pytest.raises(MeshError, match=message) as info:
        read_mesh(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def owks_laplacian(path: Path, tmp_path: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    args = [str(Path(sys.executable).parent / "owks"), "laplacian", str(path), "-w", str(tmp_path / "w")]
    # A session of its own: when a regression hangs, its pool workers are killed with it, not left blocked.
    with subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


@pytest.fixture
def alarm():
    """Fail, rather than hang, when a read blocks (the FIFO regression)."""
    def expired(*_):
        raise TimeoutError("read_mesh blocked")
    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture
def small_memory():
    """Peak Python allocation of the block: a 20M-entry row list would take about 1 GB."""
    tracemalloc.start()
    yield lambda: tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()


# --- 1. element and list counts bounded by what the file holds -------------------------------------------------

def test_element_without_properties_is_skipped_whatever_its_count(tmp_path, small_memory):
    for name, data in [("a.ply", ply("element junk 20000000\n")),
                       ("b.ply", bin_ply("element junk 2000000000\n"))]:
        V, polys = read_mesh(write(tmp_path / name, data))
        assert V.shape == (4, 3) and sorted(map(tuple, polys[0].tolist())) == sorted(TETRA_F)
    assert small_memory() < 10 * 2**20


@pytest.mark.parametrize("data, message", [
    (ply("element junk 20000000\nproperty int a\n"), "20000000 junk records need at least 20000000 numbers"),
    (ply("element junk 20000000\nproperty list uchar int a\n"), "20000000 junk records need at least"),
    (ply(faces="element face 99999999999999999999\nproperty list uchar int vertex_indices\n"), "face records"),
    (bin_ply("element junk 2000000000\nproperty int a\n"), "2000000000 junk records need at least 8000000000 bytes"),
    (bin_ply("element junk 2000000000\nproperty list uchar int a\n"), "need at least 2000000000 bytes"),
    (ply(body=TETRA_V + "4000000000 0 1 2\n" * 4, faces="element face 4\nproperty list uint int vertex_indices\n"),
     "list length 4000000000 out of range"),
    (bin_ply(faces="element face 4\nproperty list char int vertex_indices\n", face_records=b"\xfd" + b"\0" * 60),
     "list length -3 out of range"),
    (bin_ply(faces="element face 4\nproperty list uint int vertex_indices\n", face_records=b"\xff" * 4 + b"\0" * 60),
     "truncated PLY body"),
])
def test_counts_beyond_the_file_are_refused_before_allocating(tmp_path, small_memory, data, message):
    refused(write(tmp_path / "c.ply", data), message)
    assert small_memory() < 10 * 2**20


def test_ply_junk_element_through_the_cli(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    write(data / "skipped.ply", ply("element junk 20000000\n"))
    write(data / "junk.ply", ply("element junk 20000000\nproperty int a\n"))
    r = owks_laplacian(data, tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert any("junk.ply" in ln and "20000000 junk records need at least" in ln for ln in r.stderr.splitlines())
    assert (tmp_path / "w/meshes/skipped/laplacian.h5").exists(), r.stderr


# --- 2. FIFOs, devices, sockets, folders: refused before they are opened -------------------------------------

def test_fifo_in_a_folder_is_reported_not_read(tmp_path, alarm):
    os.mkfifo(tmp_path / "pipe.off")
    (tmp_path / "link.off").symlink_to(tmp_path / "pipe.off")
    assert [mid for mid, _ in discover([tmp_path])] == ["link", "pipe"]
    assert discover([tmp_path / "pipe.off"]) == [("pipe", tmp_path / "pipe.off")]
    refused(tmp_path / "pipe.off", r"pipe.off: not a regular file \(FIFO\)")
    refused(tmp_path / "link.off", r"link.off: not a regular file \(FIFO\)")


def test_fifo_link_through_the_cli_does_not_hang(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    write(data / "good.off", TETRA_OFF)
    os.mkfifo(tmp_path / "pipe")
    (data / "stuck.off").symlink_to(tmp_path / "pipe")
    (data / "loop.off").symlink_to("loop.off")
    (data / "gone.off").symlink_to("nowhere.off")
    r = owks_laplacian(data, tmp_path, timeout=30)
    assert r.returncode == 1 and "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = r.stderr.splitlines()
    for name, defect in [("stuck.off", "not a regular file (FIFO)"), ("gone.off", "cannot read file (No such file"),
                         ("loop.off", "cannot read file (Too many levels of symbolic links)")]:
        assert any(name in ln and defect in ln for ln in lines), (name, r.stderr)
    assert (tmp_path / "w/meshes/good/laplacian.h5").exists()


def test_devices_sockets_and_folders_are_refused(tmp_path, alarm):
    # /dev/null, not /dev/zero: a regression must fail, not read until memory runs out.
    (tmp_path / "null.stl").symlink_to("/dev/null")
    refused(tmp_path / "null.stl", r"not a regular file \(character device\)")
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s.obj"))
        refused(tmp_path / "s.obj", r"not a regular file \(socket\)")
    finally:
        sock.close()
    (tmp_path / "dir.off").mkdir()
    refused(tmp_path / "dir.off", r"not a regular file \(directory\)")
    (tmp_path / "dirlink.off").symlink_to(tmp_path / "dir.off")
    # A real folder named x.off is searched, not read; a link to one is a mesh that fails.
    write(tmp_path / "dir.off" / "inner.off", TETRA_OFF)
    assert [mid for mid, _ in discover([tmp_path])] == ["dir.off/inner", "dirlink", "null", "s"]
    refused(tmp_path / "dirlink.off", r"not a regular file \(directory\)")


# --- 3. symlink loops -------------------------------------------------------------------------------------------

def test_symlink_loop_next_to_a_mesh_of_the_same_stem(tmp_path):
    (tmp_path / "a.off").symlink_to("a.off")
    write(tmp_path / "a.ply", ply())
    with pytest.raises(MeshError, match="mesh id 'a' also used by"):
        discover([tmp_path])
    (tmp_path / "a.ply").unlink()
    assert discover([tmp_path]) == [("a", tmp_path / "a.off")]
    assert discover([tmp_path / "a.off", tmp_path]) == [("a", tmp_path / "a.off")]
    refused(tmp_path / "a.off", r"cannot read file \(Too many levels of symbolic links\)")


# --- 4. giant face indices and non-integer PLY lists --------------------------------------------------------------

BIG = "99999999999999999999"


@pytest.mark.parametrize("name, data, message", [
    ("a.off", TETRA_OFF.replace("3 0 1 3", f"3 0 1 {BIG}"), f"line 8: face index {BIG} out of range"),
    ("b.off", TETRA_OFF.replace("3 0 1 3", "3 0 1 -" + "9" * 4000), rf"face index -{BIG}\.\.\. out of range"),
    ("c.obj", TETRA_OBJ.replace("f 1 2 4", f"f 1 2 {BIG}"), f"line 6: face index {BIG} out of range"),
    ("d.obj", TETRA_OBJ.replace("f 1 2 4", f"f 1 2/1/1 -{BIG}"), f"line 6: face index -{BIG} out of range"),
    ("e.obj", TETRA_OBJ.replace("f 1 2 4", "f 1 2 " + "9" * 5000), "line 6: expected integer face indices"),
    ("f.ply", ply(body=TETRA_V + f"3 0 2 1\n3 0 1 {BIG}\n3 0 3 2\n3 1 2 3\n"), f"PLY face 1: face index {BIG} out"),
    ("g.ply", ply(faces="element face 4\nproperty list uchar float vertex_indices\n"),
     "PLY face index list 'vertex_indices' has float items"),
    ("h.ply", bin_ply(faces="element face 4\nproperty list uchar float vertex_indices\n"), "has float items"),
    ("i.ply", ply(faces="element face 4\nproperty list float int vertex_indices\n"),
     "header line 8: PLY list count type must be an integer type, got 'float'"),
    ("j.ply", ply(faces="element face 4\nproperty list double int vertex_indices\n"), "count type must be an integer"),
])
def test_giant_indices_and_float_lists(tmp_path, name, data, message):
    refused(write(tmp_path / name, data), message)


def test_ply_index_list_found_by_name_next_to_a_float_list(tmp_path):
    body = TETRA_V + "".join(f"2 0.5 0.5 3 {a} {b} {c}\n" for a, b, c in TETRA_F)
    faces = "element face 4\nproperty list uchar float texcoord\nproperty list uchar int vertex_indices\n"
    _, polys = read_mesh(write(tmp_path / "t.ply", ply(body=body, faces=faces)))
    assert polys[0].tolist() == [list(f) for f in TETRA_F]


# --- 5. unreadable files ----------------------------------------------------------------------------------------

@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a chmod 000 file")
def test_unreadable_file(tmp_path):
    p = write(tmp_path / "locked.off", TETRA_OFF)
    p.chmod(0)
    refused(p, r"locked.off: cannot read file \(Permission denied\)")


def test_unreadable_file_simulated(tmp_path, monkeypatch):
    p = write(tmp_path / "locked.off", TETRA_OFF)

    def denied(*_):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(mesh_io.os, "open", denied)
    refused(p, r"locked.off: cannot read file \(Permission denied\)")


# --- 6. a UTF-8 byte-order mark ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name, text", [("a.off", TETRA_OFF), ("b.obj", TETRA_OBJ), ("c.stl", TETRA_STL),
                                        ("d.ply", ply().decode())])
def test_byte_order_mark_is_accepted(tmp_path, name, text):
    V, polys = read_mesh(write(tmp_path / name, b"\xef\xbb\xbf" + text.encode()))
    assert V.shape == (4, 3) and polys[0].shape == (4, 3)
    refused(write(tmp_path / name, b"\xef\xbb\xbf\n"), "empty file" if name.endswith(".off") else name)


def test_binary_stl_header_may_start_like_a_byte_order_mark(tmp_path):
    rec = np.zeros(1, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["v"] = np.eye(3)
    p = write(tmp_path / "b.stl", b"\xef\xbb\xbf" + b"\0" * 77 + np.uint32(1).tobytes() + rec.tobytes())
    V, polys = read_mesh(p)
    assert V.shape == (3, 3) and polys[0].shape == (1, 3)


# --- other variants -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, data, message", [
    ("a.ply", ply().replace(b"vertex 4", b"vertex -1"), "header line 3: negative element count -1"),
    ("b.ply", bin_ply().replace(b"vertex 4", b"vertex -1"), "negative element count -1"),
    ("c.ply", ply("element vertex 4\n" + XYZ), "header line 7: element 'vertex' declared twice"),
    ("d.ply", ply(faces=INDICES + INDICES), "element 'face' declared twice"),
    ("e.ply", ply().replace(b"vertex 4", b"vertex 4\0"), "header line 3: cannot parse"),
    ("f.ply", ply(body=TETRA_V.replace("1 0 0", "1 \0 0")), "PLY body: expected a number"),
    ("g.ply", ply().replace(b"vertex 4", b"vertex 1e30"), "header line 3: cannot parse"),
    ("h.ply", b"ply\nformat ascii 1.0\ncomment " + b"x" * 20_000_000 + b"\nend_header\n", "needs 'vertex' and 'face'"),
    ("i.off", "OFF\n1e30 1 0\n", "line 2: expected 'n_vertices n_faces n_edges'"),
    ("j.off", "OFF\n99999999999999999999 1 0\n", "truncated: header declares 99999999999999999999 vertices"),
    ("k.off", TETRA_OFF.replace("1 0 0", "1 \0 0"), "line 4: expected 3 vertex coordinates"),
    ("l.off", "OFF 4 4 0 " + "7 " * 5_000_000 + "\n", "truncated: header declares 4 vertices"),
    ("m.obj", TETRA_OBJ.replace("v 1 0 0", "v 1 \0 0"), "line 2: expected 'v x y z'"),
])
def test_other_variants(tmp_path, name, data, message):
    refused(write(tmp_path / name, data), message)


def test_discover_keeps_a_fifo_given_explicitly(tmp_path):
    os.mkfifo(tmp_path / "p.obj")
    assert stat.S_ISFIFO(os.stat(tmp_path / "p.obj").st_mode)
    assert discover([tmp_path / "p.obj"]) == [("p", tmp_path / "p.obj")]
    with pytest.raises(MeshError, match="no such file or folder"):
        discover([tmp_path / "nothing.obj"])
