import h5py
import numpy as np
import pytest
import scipy.sparse as sp

from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import artefact_key, read_artefact, write_artefact
from owks_cli.io.keys import SCHEMA_VERSIONS, canonical_json, make_key


def test_canonical_json_is_order_independent():
    assert canonical_json({"b": 1, "a": [1.5, 2]}) == canonical_json({"a": (1.5, 2), "b": 1}) == '{"a":[1.5,2],"b":1}'


def test_key_depends_on_every_ingredient():
    base = make_key("eigen", {"k": 300}, parents=["p"], inputs=["h"])
    assert base == make_key("eigen", {"k": 300}, parents=["p"], inputs=["h"])
    assert len({base, make_key("eigen", {"k": 299}, ["p"], ["h"]), make_key("eigen", {"k": 300}, ["q"], ["h"]),
                make_key("eigen", {"k": 300}, ["p"], ["i"]), make_key("laplacian", {"k": 300}, ["p"], ["h"])}) == 5


def test_roundtrip_with_provenance(tmp_path):
    L = sp.random(20, 20, density=0.2, random_state=0, format="csc")
    path = write_artefact(tmp_path / "m" / "eigen.h5", "eigen", "k1",
                          {"evals": np.arange(3.0), "evecs": np.ones((20, 3)), "L": L, "name": "x",
                           "ids": np.array(["a", "b"])},
                          params={"k": 3}, info={"residual": 1e-12})
    art = read_artefact(path, "eigen", key="k1", require=["evals"])
    np.testing.assert_array_equal(art["evals"], np.arange(3.0))
    assert (art["L"] != L).nnz == 0 and art["name"] == "x" and list(art["ids"]) == ["a", "b"]
    assert art.attrs["params"] == {"k": 3} and art.attrs["info"]["residual"] == 1e-12
    assert set(art.attrs["versions"]) >= {"owks", "numpy", "scipy", "libigl", "h5py", "python"}
    assert artefact_key(path, "eigen") == "k1" and artefact_key(path, "laplacian") is None
    assert [p.name for p in path.parent.iterdir()] == ["eigen.h5"]  # no temporary left behind


def test_verified_read_rejects_every_defect(tmp_path):
    path = write_artefact(tmp_path / "a.h5", "eigen", "k1", {"evals": np.array([1.0, np.nan]),
                                                           "evecs": np.ones((5, 2))})
    with pytest.raises(ArtefactError, match="NaN or inf"):
        read_artefact(path, "eigen")
    with pytest.raises(ArtefactError, match="stale"):
        read_artefact(path, "eigen", key="other")
    with pytest.raises(ArtefactError, match="expected a laplacian artefact"):
        read_artefact(path, "laplacian")
    with pytest.raises(ArtefactError, match="missing datasets other"):
        read_artefact(path, "eigen", require=["other"])
    with pytest.raises(ArtefactError, match="missing datasets evecs"):
        read_artefact(write_artefact(tmp_path / "b.h5", "eigen", "k1", {"evals": np.arange(2.0)}), "eigen")
    with pytest.raises(ArtefactError, match="artefact missing"):
        read_artefact(tmp_path / "none.h5", "eigen")
    with h5py.File(path, "a") as h5:
        h5.attrs["schema_version"] = 99
    with pytest.raises(ArtefactError, match="schema version 99"):
        read_artefact(path, "eigen")
    assert artefact_key(path, "eigen") is None


def test_truncated_file_is_detected(tmp_path):
    path = write_artefact(tmp_path / "a.h5", "eigen", "k1", {"evals": np.arange(1000.0)})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert artefact_key(path, "eigen") is None
    with pytest.raises(ArtefactError, match="unreadable or corrupt"):
        read_artefact(path, "eigen")


def test_failed_write_leaves_previous_artefact(tmp_path):
    path = write_artefact(tmp_path / "a.h5", "eigen", "old", {"evals": np.arange(3.0)})
    with pytest.raises(TypeError):
        write_artefact(path, "eigen", "new", {"evals": object()})
    assert artefact_key(path, "eigen") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.h5"]


def _laplacian(F):
    V = np.zeros((4, 3))
    return {"V": V, "F": np.asarray(F), "stiffness": sp.eye(4, format="csc"), "mass": np.ones(4)}


@pytest.mark.parametrize("F, ok", [([[0, 1, 2], [1, 2, 3]], True), ([[0, 1, 2], [1, 2, 4]], False),
                                   ([[0, 1, 2], [-1, 2, 3]], False), ([[0.0, 1, 2], [1, 2, 3]], False)])
def test_index_datasets_are_range_checked(tmp_path, F, ok):
    path = write_artefact(tmp_path / "l.h5", "laplacian", "k", _laplacian(F))
    if ok:
        assert read_artefact(path, "laplacian")["F"].shape == (2, 3)
    else:
        with pytest.raises(ArtefactError, match="dataset F holds indices outside 0..3"):
            read_artefact(path, "laplacian")


def test_only_some_datasets_are_loaded_and_checked(tmp_path):
    lap = _laplacian([[0, 1, 2], [1, 2, 3]])
    path = write_artefact(tmp_path / "l.h5", "laplacian", "k", lap)
    art = read_artefact(path, "laplacian", only=("mass",))
    assert list(art) == ["mass"] and art.attrs["key"] == "k"
    np.testing.assert_array_equal(art["mass"], lap["mass"])
    with pytest.raises(ArtefactError, match="dataset mass has NaN"):
        read_artefact(write_artefact(tmp_path / "n.h5", "laplacian", "k", dict(lap, mass=np.full(4, np.nan))),
                      "laplacian", only=("mass",))
    without_f = {k: v for k, v in lap.items() if k != "F"}
    with pytest.raises(ArtefactError, match="missing datasets F"):  # the layout's datasets must all be there
        read_artefact(write_artefact(tmp_path / "f.h5", "laplacian", "k", without_f), "laplacian", only=("mass",))


def test_group_members_are_shape_checked(tmp_path):
    good = {"ids": np.array(["a", "b", "c"]), "labels": np.array(["x", "x", "y"]), "train": np.array([0]),
            "test": np.array([1, 2]), "D/wks": np.zeros((3, 3))}
    read_artefact(write_artefact(tmp_path / "d.h5", "retrieve", "k", good), "retrieve")
    bad = dict(good, **{"D/hks": np.zeros((3, 2))})
    with pytest.raises(ArtefactError, match="dataset D/hks has shape"):
        read_artefact(write_artefact(tmp_path / "e.h5", "retrieve", "k", bad), "retrieve")
    with pytest.raises(ArtefactError, match="dataset test holds indices outside 0..2"):
        read_artefact(write_artefact(tmp_path / "f.h5", "retrieve", "k", dict(good, test=np.array([3]))), "retrieve")


def test_the_laplacians_integer_arrays_are_compressed_and_its_floats_raw_and_read_back_whole(tmp_path):
    import scipy.sparse as sp

    from owks_cli.io.artefacts import COMPRESSED

    rng = np.random.default_rng(4)
    stiffness = sp.random(40, 40, density=0.1, random_state=5, format="csc")
    stiffness = (stiffness + stiffness.T).tocsc()
    data = {"V": rng.standard_normal((40, 3)), "F": rng.integers(0, 40, (30, 3)).astype(np.int32),
            "stiffness": stiffness, "mass": rng.uniform(0.5, 1.0, 40)}
    path = write_artefact(tmp_path / "laplacian.h5", "laplacian", "k", data)
    with h5py.File(path) as h5:
        got = {}
        h5.visititems(lambda name, node: got.update({name: node.compression}) if isinstance(node, h5py.Dataset)
                      else None)
    assert got == {"F": "gzip", "V": None, "mass": None, "stiffness/data": None, "stiffness/indices": "gzip",
                   "stiffness/indptr": "gzip"}
    assert set(COMPRESSED["laplacian"]) == {name for name, c in got.items() if c}
    art = read_artefact(path, "laplacian")
    for name in ("V", "F", "mass"):
        np.testing.assert_array_equal(art[name], data[name])
    assert (art["stiffness"] != stiffness).nnz == 0 and art["stiffness"].shape == (40, 40)


@pytest.mark.parametrize("shape", [(257, 33), (4, 1), (1, 1)])
def test_eigenvectors_are_one_plain_float32_dataset(tmp_path, shape):
    """Any HDF5 reader reads eigen.h5: one contiguous little-endian float32 dataset, no filter, the values bit for bit
    (h5py alone reads them here, not owks)."""
    rng = np.random.default_rng(0)
    X = (rng.standard_normal(shape) * 10.0 ** rng.integers(-44, 38, shape)).astype(np.float32)
    k = shape[1]
    path = write_artefact(tmp_path / "eigen.h5", "eigen", "k", {"evals": np.arange(float(k)), "evecs": X})
    with h5py.File(path) as h5:
        ds = h5["evecs"]
        assert isinstance(ds, h5py.Dataset) and ds.dtype == np.dtype("<f4") and ds.shape == shape
        assert ds.compression is None and ds.chunks is None
        np.testing.assert_array_equal(ds[()].view(np.uint32), X.view(np.uint32))
        np.testing.assert_array_equal(ds[:, -1], X[:, -1])  # one column alone
    np.testing.assert_array_equal(read_artefact(path, "eigen")["evecs"].view(np.uint32), X.view(np.uint32))


def test_non_finite_eigenvectors_are_refused_on_reading(tmp_path):
    X = np.ones((6, 3), np.float32)
    X[2, 1] = np.nan
    path = write_artefact(tmp_path / "eigen.h5", "eigen", "k", {"evals": np.arange(3.0), "evecs": X})
    with pytest.raises(ArtefactError, match="evecs has NaN or inf"):
        read_artefact(path, "eigen")


def test_eigenpairs_of_the_byte_plane_layout_are_rebuilt_with_a_note(tmp_path):
    from owks_cli.stages.common import ensure

    path = tmp_path / "eigen.h5"
    with h5py.File(path, "w") as h5:  # eigen schema 4: evecs a group of byte planes, owks-only
        h5.attrs["stage"], h5.attrs["schema_version"], h5.attrs["key"] = "eigen", 4, "k"
        h5.create_dataset("evecs/low", data=np.ones((5, 3), np.uint16))
    assert artefact_key(path, "eigen") is None
    outcomes = []
    ensure(path, "eigen", "k", lambda: ({"evals": np.arange(3.0), "evecs": np.full((5, 3), 0.5, np.float32)}, {}), {},
           outcomes, "m", "m.off")
    assert outcomes[0].notes == ["rebuilt: written by an older owks (eigen schema 4, now 5)"]
    np.testing.assert_array_equal(read_artefact(path, "eigen", key="k")["evecs"], np.full((5, 3), 0.5))


def test_an_artefact_of_an_older_schema_is_rebuilt_with_a_note(tmp_path):
    from owks_cli.stages.common import ensure

    path = tmp_path / "describe.h5"
    with h5py.File(path, "w") as h5:  # what owks 0.2.0 wrote: describe schema 1, no evals or area
        h5.attrs["stage"], h5.attrs["schema_version"], h5.attrs["key"] = "describe", 1, "k"
    outcomes = []
    built = ensure(path, "describe", "k", lambda: ({"x": np.zeros(2)}, {}), {}, outcomes, "m", "m.off")
    assert outcomes[0].status == "built" and "x" in built
    now = SCHEMA_VERSIONS["describe"]
    assert outcomes[0].notes == [f"rebuilt: written by an older owks (describe schema 1, now {now})"]


def test_values_edited_under_a_kept_key_fail_their_checksum(tmp_path):
    """Issue 38, section 5: eigenvalues x3, a reversed signature, a negated matrix were used silently."""
    import h5py
    import scipy.sparse as sp

    path = tmp_path / "a.h5"
    evals = np.linspace(0.0, 5.0, 7)
    write_artefact(path, "eigen", "k1", {"evals": evals, "evecs": np.eye(7, dtype=np.float32)})
    write_artefact(tmp_path / "l.h5", "laplacian", "k2", {"V": np.zeros((3, 3)), "F": np.array([[0, 1, 2]]),
                                                          "stiffness": sp.identity(3, format="csc"),
                                                          "mass": np.full(3, 1 / 3)})
    assert np.array_equal(read_artefact(path, "eigen", key="k1")["evals"], evals)
    with h5py.File(path, "a") as h5:
        h5["evals"][...] = 3 * evals  # in place: the key, the shape and the attributes stay
    with pytest.raises(ArtefactError, match="dataset /evals does not match its checksum"):
        read_artefact(path, "eigen", key="k1")
    with h5py.File(tmp_path / "l.h5", "a") as h5:
        h5["stiffness/data"][...] = -h5["stiffness/data"][()]
    with pytest.raises(ArtefactError, match="stiffness/data does not match its checksum"):
        read_artefact(tmp_path / "l.h5", "laplacian")
