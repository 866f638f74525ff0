"""A generated corpus of defective inputs: each gives its one-line error or recorded repair, no traceback,
and in a batch the good meshes still complete."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import icosphere

SPHERE_V, SPHERE_F = icosphere(2)


def off(V, F, header=None):
    head = header or f"OFF\n{len(V)} {len(F)} 0\n"
    return head + "".join(" ".join(map(repr, map(float, v))) + "\n" for v in V) + "".join(
        f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in F)


def two_spheres():
    return off(np.vstack([SPHERE_V, SPHERE_V + 3]), np.vstack([SPHERE_F, SPHERE_F + len(SPHERE_V)]))


def with_extra(V_extra=(), F_extra=(), drop_faces=0):
    V = np.vstack([SPHERE_V, np.array(V_extra).reshape(-1, 3)])
    F = SPHERE_F[drop_faces:]
    return off(V, np.vstack([F, np.array(F_extra, dtype=int).reshape(-1, 3)]) if len(F_extra) else F)


# name -> (file content, suffix, expected outcome: ("error", text) or ("note", text))
CORPUS = {
    "empty": ("", ".off", ("error", "empty file")),
    "truncated": (off(SPHERE_V, SPHERE_F)[:3000], ".off", ("error", "truncated")),
    "garbage": (bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8)), ".off", ("error", "binary")),
    "garbage_ply": (b"ply\nformat binary_little_endian 1.0\n\x00\x13garbage", ".ply", ("error", "not a PLY file")),
    "garbage_stl": (b"solid x\nfacet nonsense\n", ".stl", ("error", "garbage_stl.stl")),
    "header_too_few": (off(SPHERE_V, SPHERE_F, f"OFF\n{len(SPHERE_V)} {len(SPHERE_F) - 5} 0\n"), ".off",
                       ("error", "more data than the header declares")),
    "header_too_many": (off(SPHERE_V, SPHERE_F, f"OFF\n{len(SPHERE_V) + 5} {len(SPHERE_F)} 0\n"), ".off",
                        ("error", f"truncated: header declares {len(SPHERE_V) + 5} vertices")),
    "missing_vertex": (with_extra(F_extra=[[0, 1, 500]]), ".off", ("error", "references vertex 500")),
    "negative_index": (with_extra(F_extra=[[0, -2, 5]]), ".off", ("error", "references vertex -2")),
    "nan": (off(np.where(np.arange(len(SPHERE_V))[:, None] == 7, np.nan, SPHERE_V), SPHERE_F), ".off",
            ("error", "NaN or inf coordinates")),
    "inf": (off(np.where(np.arange(len(SPHERE_V))[:, None] == 3, np.inf, SPHERE_V), SPHERE_F), ".off",
            ("error", "NaN or inf coordinates")),
    "collinear": (off(np.outer(np.arange(5.0), [1, 2, 3]), [[0, 1, 2], [1, 2, 3], [2, 3, 4]]), ".off",
                  ("error", "zero total surface area")),
    "zero_area_and_duplicate": (with_extra(F_extra=[[0, 0, 1], list(SPHERE_F[3])]), ".off",
                                ("note", "dropped 1 zero-area faces; dropped 1 duplicate faces")),
    "unreferenced": (with_extra(V_extra=[[9, 9, 9], [8, 8, 8]]), ".off", ("note", "dropped 2 unreferenced vertices")),
    "nonmanifold": (with_extra(V_extra=[[2, 2, 2]], F_extra=[[*SPHERE_F[0][:2], len(SPHERE_V)]]), ".off",
                    ("note", "1 non-manifold edges")),
    "components": (two_spheres(), ".off", ("note", "2 connected components")),
    "open": (with_extra(drop_faces=1), ".off", ("note", "open surface: 3 boundary edges")),
    "single_triangle": (off([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), ".off",
                        ("error", "too small: 3 vertices, spectral descriptors need at least 4")),
    "quads": ("OFF\n8 6 0\n" + "".join(f"{x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1))
              + "4 0 1 3 2\n4 4 6 7 5\n4 0 4 5 1\n4 2 3 7 6\n4 0 2 6 4\n4 1 5 7 3\n", ".off",
              ("note", "triangulated 6 polygons")),
    "tiny_for_k": (off(*icosphere(0)), ".off", ("note", "k clamped to 11 (mesh has 12 vertices)")),
    "huge_header": ("OFF\n1000000 1999996 0\n0 0 0\n", ".off",
                    ("error", "1000000 vertices exceed the configured limit")),
}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    data = root / "data"
    data.mkdir()
    for name, (content, suffix, _) in CORPUS.items():
        (data / f"{name}{suffix}").write_bytes(content if isinstance(content, bytes) else content.encode())
    (data / "good.off").write_text(off(SPHERE_V, SPHERE_F))
    r = subprocess.run([sys.executable, "-c", "from owks_cli.cli import main; main()", "describe", str(data),
                        "-w", str(root / "w"), "--set", "eigen.k=20", "--set", "baselines.gps_pairs=500"],
                       capture_output=True, text=True, timeout=600)
    return root, r


def test_batch_exits_nonzero_without_traceback(batch):
    _, r = batch
    assert r.returncode == 1
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_each_case_is_reported_on_one_line(batch, name):
    root, r = batch
    kind, text = CORPUS[name][2]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip().startswith(f"{name}:") or f"note {name}:" in ln]
    if kind == "error":
        assert any(text in ln for ln in lines if not ln.strip().startswith("note")), (text, lines)
        assert not (root / "w/meshes" / name / "describe.h5").exists()
    else:
        for part in text.split("; "):
            assert any(part in ln for ln in lines), (part, lines)
        assert (root / "w/meshes" / name / "describe.h5").exists(), r.stderr


def test_good_mesh_completes_and_repairs_are_recorded(batch):
    root, _ = batch
    assert (root / "w/meshes/good/describe.h5").exists()
    with h5py.File(root / "w/meshes/unreferenced/laplacian.h5") as h5:
        assert json.loads(h5.attrs["info"])["repairs"] == ["dropped 2 unreferenced vertices"]
