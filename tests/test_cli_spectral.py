"""The laplacian and eigen commands, run in-process through main() (exit codes, stderr), and the artefacts."""

import json
import zlib

import h5py
import numpy as np
import pytest

from owks_cli.io.artefacts import read_artefact

from conftest import icosphere, needs_tosca, run_owks, tosca_files, write_off

owks = run_owks  # in-process


@pytest.fixture
def dataset(tmp_path):
    V, F = icosphere(2)
    write_off(tmp_path / "data" / "ball0.off", V, F)
    write_off(tmp_path / "data" / "poses" / "egg1.off", V * [1.0, 1.0, 1.5], F)
    (tmp_path / "data" / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n")
    return tmp_path / "data"


def test_eigen_builds_parents_reports_bad_mesh_and_resumes(dataset, tmp_path):
    w = tmp_path / "w"
    r = owks("eigen", dataset, "--workdir", w, "--k", 20)
    assert r.returncode == 1
    assert "broken: " in r.stderr and "face 0 references vertex 5" in r.stderr
    assert "Traceback" not in r.stderr
    for mid in ["ball0", "poses/egg1"]:
        with h5py.File(w / "meshes" / mid / "eigen.h5") as h5:
            assert h5["evals"].shape == (20,) and h5["evecs"].shape[1] == 20
            assert h5.attrs["stage"] == "eigen" and len(h5.attrs["key"]) == 64
            info = json.loads(h5.attrs["info"])
        phi = read_artefact(w / "meshes" / mid / "eigen.h5", "eigen")["evecs"]
        assert phi.dtype == np.float32 and info["stored"] == "float32"  # half the disk of float64
        with h5py.File(w / "meshes" / mid / "laplacian.h5") as h5:
            m = h5["mass"][()]
        # M-orthonormal to float32 rounding, checked here in float64 from the stored values.
        gram = (phi.astype(float).T * m) @ phi.astype(float)
        assert np.abs(gram - np.eye(20)).max() <= info["float32_orthogonality_bound"] < 1e-6
        with h5py.File(w / "meshes" / mid / "laplacian.h5") as h5:
            m = h5["mass"][()]
            assert m.sum() == pytest.approx(1.0) and h5["V"].shape[1] == 3 and "stiffness" in h5
    assert not (w / "meshes" / "broken" / "laplacian.h5").exists()
    again = owks("eigen", dataset, "--workdir", w, "--k", 20)
    assert again.returncode == 1
    assert "laplacian: 0 built, 2 reused, 1 failed" in again.stderr
    assert "eigen: 0 built, 2 reused, 0 failed" in again.stderr


def test_changed_parameter_rebuilds_only_downstream(dataset, tmp_path):
    w = tmp_path / "w"
    assert owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10).returncode == 0
    lap_mtime = (w / "meshes/ball0/laplacian.h5").stat().st_mtime_ns
    r = owks("eigen", dataset / "ball0.off", "-w", w, "--k", 12)
    assert "laplacian: 0 built, 1 reused" in r.stderr and "eigen: 1 built, 0 reused" in r.stderr
    assert (w / "meshes/ball0/laplacian.h5").stat().st_mtime_ns == lap_mtime
    # Editing the mesh file rebuilds both.
    V, F = icosphere(2)
    write_off(dataset / "ball0.off", V * 1.1, F)
    r = owks("eigen", dataset / "ball0.off", "-w", w, "--k", 12)
    assert "laplacian: 1 built" in r.stderr and "eigen: 1 built" in r.stderr


def test_corrupt_artefact_is_replaced(dataset, tmp_path):
    w = tmp_path / "w"
    assert owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10).returncode == 0
    (w / "meshes/ball0/eigen.h5").write_bytes(b"not hdf5")
    r = owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10)
    assert r.returncode == 0 and "replaced an unreadable artefact" in r.stderr


def test_usage_errors_are_one_line(tmp_path):
    r = owks("eigen", tmp_path / "missing", "-w", tmp_path)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "no such file or folder" in r.stderr
    r = owks("eigen", tmp_path, "-w", tmp_path, "--set", "eigen.k=many")
    assert r.returncode == 2 and "eigen.k expected int" in r.stderr


def test_two_jobs_match_one(dataset, tmp_path):
    good = [dataset / "ball0.off", dataset / "poses"]
    assert owks("eigen", *good, "-w", tmp_path / "a", "--k", 15, "-j", 1).returncode == 0
    assert owks("eigen", *good, "-w", tmp_path / "b", "--k", 15, "-j", 2).returncode == 0
    for mid in ["ball0", "egg1"]:
        with h5py.File(tmp_path / "a/meshes" / mid / "eigen.h5") as a, \
                h5py.File(tmp_path / "b/meshes" / mid / "eigen.h5") as b:
            np.testing.assert_allclose(a["evals"][()], b["evals"][()], rtol=1e-12)


@needs_tosca
def test_tosca_meshes_load_and_solve(tmp_path):
    files = [f for f in tosca_files() if f.name in ("cat0.off", "victoria10.off", "8_gorilla_01.off")]
    r = owks("eigen", *files, "-w", tmp_path, "--k", 40, "-j", 2)
    assert r.returncode == 0, r.stderr
    assert "open surface: 20 boundary edges" in r.stderr  # victoria10's known holes
    with h5py.File(tmp_path / "meshes/cat0/eigen.h5") as h5:
        ev = h5["evals"][()]
        import json

        info = json.loads(h5.attrs["info"])
    assert abs(ev[0]) < 1e-8 and ev[1] > 1 and info["residual"] < 1e-8 and info["orthogonality"] < 1e-8


@pytest.mark.parametrize("damage", ["nan", "shape"])
def test_artefact_with_valid_header_but_bad_data_is_rebuilt(dataset, tmp_path, damage):
    w = tmp_path / "w"
    assert owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10).returncode == 0
    with h5py.File(w / "meshes/ball0/eigen.h5", "a") as h5:
        # nan: every value replaced by NaN, its checksum rewritten to match; shape: 5 columns where the eigenvalues
        # are 10
        values = h5["evecs"][()]
        del h5["evecs"]
        bad = np.full_like(values, np.nan) if damage == "nan" else np.ascontiguousarray(values[:, :5])
        h5["evecs"] = bad
        h5["evecs"].attrs["crc32"] = zlib.crc32(bad.view(np.uint8).ravel())
    # owks eigen decides from the keys alone that there is nothing to do; the stage that reads the arrays verifies
    # them and rebuilds what is damaged, so a damaged artefact is never used
    r = owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10)
    assert r.returncode == 0 and "eigen: 0 built, 1 reused" in r.stderr, r.stderr
    assert "nothing to do: the 1 meshes' artefacts are fresh (decided from their keys" in r.stderr
    r = owks("describe", dataset / "ball0.off", "-w", w, "--set", "eigen.k=10")
    assert r.returncode == 0 and "replaced a corrupt artefact" in r.stderr and "eigen: 1 built" in r.stderr, r.stderr
    evecs = read_artefact(w / "meshes/ball0/eigen.h5", "eigen")["evecs"]
    assert evecs.shape[1] == 10 and np.isfinite(evecs).all()


def test_damaged_eigenpairs_over_a_damaged_stiffness_rebuild_both(dataset, tmp_path):
    """Fresh-looking eigenpairs spare the laplacian's stiffness from being read; when they turn out damaged, the
    stiffness is read then, verified, and a damaged one rebuilt too (not used, not a failure)."""
    w = tmp_path / "w"
    assert owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10).returncode == 0
    before = read_artefact(w / "meshes/ball0/eigen.h5", "eigen")["evals"]
    for name, dataset_ in (("eigen.h5", "evecs"), ("laplacian.h5", "stiffness/data")):
        with h5py.File(w / "meshes/ball0" / name, "a") as h5:
            values = h5[dataset_][()]
            del h5[dataset_]
            h5[dataset_] = values[:-1]  # a valid header over the wrong shape
    r = owks("describe", dataset / "ball0.off", "-w", w, "--set", "eigen.k=10")  # the stage that reads them
    assert r.returncode == 0, r.stderr
    assert "laplacian: 1 built" in r.stderr and "eigen: 1 built" in r.stderr
    np.testing.assert_allclose(read_artefact(w / "meshes/ball0/eigen.h5", "eigen")["evals"], before, rtol=1e-10,
                               atol=1e-12)
    read_artefact(w / "meshes/ball0/laplacian.h5", "laplacian")  # whole again


def test_a_lowered_vertex_limit_holds_for_cached_meshes_too(dataset, tmp_path):
    w = tmp_path / "w"
    assert owks("eigen", dataset / "ball0.off", "-w", w, "--k", 10).returncode == 0
    for command in ("eigen", "describe"):
        r = owks(command, dataset / "ball0.off", "-w", w, "--set", "eigen.k=10", "--set", "mesh.max_vertices=10")
        assert r.returncode == 1 and "vertices, more than mesh.max_vertices = 10" in r.stderr, (command, r.stderr)


def test_the_robust_operator_is_a_laplacian_of_its_own_and_cotangent_keys_stay(dataset, tmp_path):
    from owks_cli.config import load_config
    from owks_cli.io.keys import make_key
    from owks_cli.stages.spectral import laplacian_key

    # a cotangent laplacian keeps the key it had before the operator could be chosen
    assert laplacian_key("d" * 64, load_config()) == make_key("laplacian", {"mass": "voronoi"}, inputs=["d" * 64])
    assert laplacian_key("d" * 64, load_config(overrides=["mesh.split_pinches=true"])) == make_key(
        "laplacian", {"mass": "voronoi", "split_pinches": True}, inputs=["d" * 64])
    cot, rob = tmp_path / "cot", tmp_path / "rob"
    assert owks("eigen", dataset / "ball0.off", "-w", cot, "--k", 12).returncode == 0
    r = owks("eigen", dataset / "ball0.off", "-w", rob, "--k", 12, "--set", "laplacian.operator=robust")
    assert r.returncode == 0, r.stderr
    a = read_artefact(cot / "meshes" / "ball0" / "eigen.h5", "eigen")
    b = read_artefact(rob / "meshes" / "ball0" / "eigen.h5", "eigen")
    assert read_artefact(rob / "meshes" / "ball0" / "laplacian.h5", "laplacian").attrs["params"] == {
        "operator": "robust"}
    assert a.attrs["key"] != b.attrs["key"]
    # the icosphere is Delaunay: the robust spectrum is the cotangent one with barycentric mass, close to Voronoi's
    np.testing.assert_allclose(b["evals"][1:], a["evals"][1:], rtol=2e-2)
    r = owks("eigen", dataset / "ball0.off", "-w", rob, "--k", 12, "--set", "laplacian.operator=intrinsic")
    assert r.returncode == 2 and "laplacian.operator: expected one of cotangent, robust" in r.stderr
