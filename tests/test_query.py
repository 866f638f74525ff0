"""Asking a collection about new shapes (owks query, owks add, evaluate --queries, the Python API) and the work
folder that nothing overwrites: every hostile sequence of the query issue is run and W is hashed before and after."""

import hashlib
import json
import os
import shutil
import time

import h5py
import numpy as np
import pytest

from owks_cli.demo.generator import generate_dataset

from conftest import run_owks as owks

CLASSES = ["biped", "star", "snake"]


@pytest.fixture(scope="module")
def coll(tmp_path_factory):
    root = tmp_path_factory.mktemp("coll")
    generate_dataset(root / "data", classes=CLASSES, poses=4, resolution=30)
    cfg = root / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: work\njobs: 2\neigen: {k: 40}\nkeypoints: {pictures: false}\n"
                   "mpso: {swarm_size: 6, iterations: 8, runs: 2}\nbaselines: {gps_pairs: 2000}\n")
    r = owks("run", cfg)
    assert r.returncode == 0, r.stderr
    return root, cfg


def digest(w, skip=("queries",)):
    """sha256 of every file of W by its relative path, W/queries (where queries write) left out."""
    return {str(f.relative_to(w)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(w.rglob("*")) if f.is_file() and f.relative_to(w).parts[0] not in skip}


def distance_rows(w, mesh_id):
    with h5py.File(w / "retrieval" / "distances.h5", "r") as h5:
        ids = [i.decode() for i in h5["ids"][()]]
        return {name: h5["D"][name][ids.index(mesh_id)] for name in h5["D"]}, json.loads(h5.attrs["info"])


def test_renamed_byte_copies_are_found_first_with_their_rows_of_the_distance_matrices(coll, tmp_path):
    import owks_cli

    root, _ = coll
    w = root / "work"
    before = digest(w)
    for i, mid in enumerate(["star1", "snake3"]):
        shutil.copy(root / "data" / f"{mid}.off", tmp_path / f"scan{i}.off")
    r = owks("query", tmp_path / "scan0.off", tmp_path / "scan1.off", "-w", w, "--format", "json", "--top", "4")
    assert r.returncode == 0, r.stderr
    answers = [json.loads(line) for line in r.stdout.splitlines()]
    assert [a["query"] for a in answers] == [str(tmp_path / "scan0.off"), str(tmp_path / "scan1.off")]
    for answer, mid in zip(answers, ["star1", "snake3"]):
        assert set(answer) == {"query", "descriptor", "results"} and answer["descriptor"] == "owks-fused"
        assert [x["rank"] for x in answer["results"]] == [1, 2, 3, 4]
        first = answer["results"][0]
        # 0 to the float32 rounding of the index's rows
        assert first["id"] == mid and first["class"] == mid.rstrip("0123456789") and abs(first["distance"]) < 1e-5
    # every descriptor a query can have: the copy's distances are its original's row of distances.h5
    coll_api = owks_cli.open_collection(w)
    hit = coll_api.query(tmp_path / "scan0.off", descriptor="shapedna")
    rows, info = distance_rows(w, "star1")
    assert "owks-paper" not in coll_api.descriptors and "owks-paper" in rows
    for name in coll_api.descriptors:
        got = coll_api.query(tmp_path / "scan0.off", descriptor=name).distances
        want = rows[info["aliases"].get(name, name)]
        # the index keeps its rows in float32: equal to that rounding
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-6 * max(1.0, np.abs(want).max()), err_msg=name)
    assert hit.predicted == "star" and hit.results[0]["id"] == "star1"
    assert digest(w) == before  # only W/queries was written


def test_query_output_formats_and_its_refusals(coll, tmp_path):
    root, _ = coll
    w = root / "work"
    table = owks("query", root / "data" / "biped2.off", "-w", w, "--top", "2")
    assert table.returncode == 0, table.stderr
    assert "predicted class biped" in table.stdout and "rank  id" in table.stdout
    [picture] = [line.split(": ", 1)[1] for line in table.stderr.splitlines() if line.startswith("  picture: ")]
    assert picture.startswith(str(w / "queries")) and picture.endswith(".png")
    assert open(picture, "rb").read(8) == b"\x89PNG\r\n\x1a\n"  # a table for people comes with the picture
    tsv = owks("query", root / "data" / "biped2.off", "-w", w, "--top", "2", "--format", "tsv", "-d", "hks")
    lines = tsv.stdout.splitlines()
    assert lines[0] == "query\tdescriptor\trank\tid\tclass\tdistance" and len(lines) == 3
    assert "picture" not in tsv.stderr  # scripts do not pay for it
    assert lines[1].split("\t")[1:5] == ["hks", "1", "biped2", "biped"]
    paper = owks("query", root / "data" / "biped2.off", "-w", w, "-d", "owks-paper")
    assert paper.returncode == 2 and "not offered for queries" in paper.stderr
    unknown = owks("query", root / "data" / "biped2.off", "-w", w, "-d", "nosuch")
    assert unknown.returncode == 2 and "owks-fused" in unknown.stderr
    bad_format = owks("query", root / "data" / "biped2.off", "-w", w, "--format", "xml")
    assert bad_format.returncode == 2 and "--format: expected one of table, tsv, json" in bad_format.stderr
    no_index = owks("query", root / "data" / "biped2.off", "-w", tmp_path / "empty")
    assert no_index.returncode == 2 and "no index of a collection here" in no_index.stderr
    (tmp_path / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    broken = owks("query", tmp_path / "broken.off", root / "data" / "star2.off", "-w", w, "--no-picture")
    assert broken.returncode == 1 and "broken.off" in broken.stderr  # one bad query does not stop the others
    assert "predicted class star" in broken.stdout


def test_no_command_replaces_the_collections_artefacts(coll, tmp_path):
    root, cfg = coll
    w = root / "work"
    other = tmp_path / "other"  # another dataset whose files have the same names
    generate_dataset(other, classes=CLASSES, poses=4, resolution=26, seed=5)
    before = digest(w)
    # a subset of the collection, one file: described as the collection was, nothing collection-level rewritten
    sub = owks("retrieve", root / "data" / "star0.off", "-w", w, "--query", "star0")
    assert sub.returncode == 0, sub.stderr
    assert "1 of the 12 shapes of W's collection" in sub.stderr and "query star0" in sub.stdout
    after = digest(w)
    assert {f: h for f, h in after.items() if f in before} == before  # files for people added, nothing replaced
    assert set(after) - set(before) <= {"retrieval/query_star0.tsv", "keypoints/star0.png"}
    before = after
    refusals = [
        (("describe", "star0", "-w", w, "--alpha", "7"), "is described at alpha"),
        (("describe", root / "data" / "star0.off", "-w", w, "--alpha", "7"), "is described at alpha"),
        (("describe", other / "star0.off", "-w", w), "holds the artefacts of another star0"),
        (("eigen", root / "data" / "star0.off", "-w", w, "--k", "20"), "eigen.k 40 -> 20"),
        (("laplacian", other, "-w", w), "holds the artefacts of another"),
        (("retrieve", other, "-w", w, "-c", cfg), "is another collection (no shape in common)"),
        (("run", cfg, "--set", f"dataset={other}"), "is another collection"),
        (("optimize", root / "data" / "star0.off", "--class", "star", "-w", w, "-c", cfg), "given 1 of its shapes"),
        (("run", cfg, "--set", "histogram.bins=12"), "parameters histogram.bins 10 -> 12"),
        (("retrieve", root / "data", "-c", cfg, "--query", other / "star0.off"), "not a shape of this collection"),
        (("retrieve", root / "data", "-c", cfg, "--query", ""), "expected a mesh id or a mesh file"),
        (("describe", tmp_path / "new.off", "-w", w), "not a shape of"),
        (("retrieve", root / "data" / "star0.off", "-w", w, "--set", "eigen.k=20", "--retune"),
         "asked with other parameters (eigen.k 40 -> 20)"),  # a few files never rebind W, even with --retune
    ]
    shutil.copy(other / "biped1.off", tmp_path / "new.off")
    for args, message in refusals:
        r = owks(*args)
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
        assert digest(w) == before, args
    # a file is matched by its content, never by its stem: a renamed copy is its original
    r = owks("retrieve", root / "data", "-c", cfg, "--query", shutil.copy(root / "data" / "snake1.off",
                                                                         tmp_path / "hand1.off"))
    assert r.returncode == 0 and "query snake1 (class snake)" in r.stdout, r.stderr
    r = owks("evaluate", "-w", w)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow  # two whole runs of a collection of its own
def test_a_work_folder_inside_the_dataset_is_never_read_as_data(tmp_path):
    data = tmp_path / "data"
    generate_dataset(data, classes=["biped", "star"], poses=3, resolution=24)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: data/work\njobs: 1\neigen: {k: 30}\nbaselines: {gps_pairs: 500}\n"
                   "mpso: {swarm_size: 4, iterations: 3, runs: 1}\nfusion: {components: [shapedna, hks]}\n")
    for _ in range(2):
        r = owks("run", cfg)
        assert r.returncode == 0, r.stderr
        assert r.stderr.startswith("6 meshes"), r.stderr  # W/keypoints/*.ply never joins the collection
    assert sorted((data / "work" / "keypoints").glob("*.ply"))


def test_add_appends_to_the_index_and_query_finds_the_new_shapes(coll, tmp_path):
    root, cfg = coll
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    new = tmp_path / "new"
    generate_dataset(new, classes=["star"], poses=2, resolution=28, seed=9)
    (tmp_path / "labels.tsv").write_text("star0\tstar\n")
    with h5py.File(w / "index.h5", "r") as h5:
        old = {name: h5["X"][name][()] for name in h5["X"]}
    before = digest(w, skip=("queries", "index.h5"))
    r = owks("add", new / "star0.off", new / "star1.off", "-w", w, "--labels", tmp_path / "labels.tsv")
    assert r.returncode == 2 and "mesh id 'star0' is taken" in r.stderr  # the collection has a star0
    for i in range(2):
        shutil.copy(new / f"star{i}.off", tmp_path / f"fresh{i}.off")
    (tmp_path / "labels.tsv").write_text("fresh0.off\tstar\n")
    r = owks("add", tmp_path / "fresh0.off", tmp_path / "fresh1.off", "-w", w, "--labels", tmp_path / "labels.tsv")
    assert r.returncode == 0, r.stderr
    with h5py.File(w / "index.h5", "r") as h5:
        assert [i.decode() for i in h5["ids"][-2:]] == ["fresh0", "fresh1"]
        assert [c.decode() for c in h5["labels"][-2:]] == ["star", ""] and list(h5["added"][-3:]) == [0, 1, 1]
        for name, rows in old.items():
            assert np.array_equal(h5["X"][name][:len(rows)], rows), name  # the earlier entries are unchanged
    assert digest(w, skip=("queries", "index.h5")) == before  # nothing re-tuned
    shutil.copy(new / "star1.off", tmp_path / "again.off")
    q = owks("query", tmp_path / "again.off", "-w", w, "--format", "json", "--no-picture")
    assert json.loads(q.stdout)["results"][0]["id"] == "fresh1"
    twice = owks("add", tmp_path / "again.off", "-w", w)
    assert twice.returncode == 0 and "already in the index as fresh1" in twice.stderr
    # a re-tuned collection places the added shapes again, from the copies add kept
    r = owks("run", cfg, "-w", w, "--set", "histogram.bins=12", "--retune")
    assert r.returncode == 0, r.stderr
    assert "2 shapes added by `owks add` placed again" in r.stderr
    q = owks("query", tmp_path / "again.off", "-w", w, "--format", "json", "--no-picture", "-d", "wks-multiscale")
    assert json.loads(q.stdout)["results"][0]["id"] == "fresh1"


def test_evaluate_queries_scores_outside_meshes_against_the_collection(coll, tmp_path):
    root, _ = coll
    w = root / "work"
    queries = tmp_path / "scans"
    queries.mkdir()
    for c in CLASSES:
        shutil.copy(root / "data" / f"{c}2.off", queries / f"{c}9.off")  # labels from the names: biped, star, snake
    before = digest(w)
    r = owks("evaluate", "-w", w, "--queries", queries)
    assert r.returncode == 0, r.stderr
    assert digest(w) == before  # W's own evaluation is left as it is
    [out] = (w / "queries" / "evaluation").glob("scans-*")
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    # each query is a copy of a collection shape: its original first, 4 relevant shapes (the whole class) each
    assert metrics["shapedna"]["NN"] == 1.0 and metrics["shapedna"]["n_queries"] == 3
    assert metrics["shapedna"]["E"] == pytest.approx(2 * 4 / (32 + 4))
    assert (out / "report.md").exists() and (out / "pr.png").exists()


def test_evaluate_refuses_distances_of_other_shapes(coll, tmp_path):
    root, _ = coll
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    record = json.loads((w / "collection.json").read_text())
    record["meshes"]["star0"]["label"] = "snake"  # as if distances.h5 were of another labelling
    (w / "collection.json").write_text(json.dumps(record))
    r = owks("evaluate", "-w", w)
    assert r.returncode == 2 and "of other shapes or labels than" in r.stderr


def test_the_python_api_takes_arrays_and_refuses_bad_ones(coll):
    import owks_cli
    from owks_cli.errors import ConfigError, ParameterError
    from owks_cli.io.mesh_io import read_mesh

    root, _ = coll
    coll_api = owks_cli.open_collection(root / "work")
    V, polygons = read_mesh(root / "data" / "snake2.off")
    hit = coll_api.query((V, polygons[0]), top=3)
    assert hit.results[0]["id"] == "snake2" and hit.predicted == "snake"
    assert hit.distances.shape == (len(coll_api.ids),) and hit.results[0]["distance"] < 1e-5
    assert (root / "work" / "queries" / "arrays").is_dir()
    with pytest.raises(ParameterError, match="V: expected shape"):
        coll_api.query((V[:, :2], polygons[0]))
    with pytest.raises(ConfigError, match="not offered for queries"):
        coll_api.query((V, polygons[0]), descriptor="owks-paper")


def test_nearest_is_the_head_of_the_stable_sort():
    from owks_cli.stages.query import nearest

    rng = np.random.default_rng(1)
    for _ in range(50):
        d = rng.integers(0, 6, size=rng.integers(1, 40)).astype(float)  # many ties
        top = int(rng.integers(1, 45))
        assert nearest(d, top).tolist() == np.argsort(d, kind="stable")[:top].tolist()


@pytest.mark.slow  # a whole run of a collection of its own
def test_a_collection_without_fusion_is_queried_by_owks(tmp_path):
    generate_dataset(tmp_path / "data", classes=["biped", "star"], poses=3, resolution=22)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: w\njobs: 1\neigen: {k: 30}\nbaselines: {gps_pairs: 500}\n"
                   "mpso: {swarm_size: 4, iterations: 3, runs: 1}\nfusion: {components: [shapedna]}\n")
    assert owks("run", cfg).returncode == 0
    r = owks("query", tmp_path / "data" / "star1.off", "-w", tmp_path / "w", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert "has no owks-fused" in r.stderr and json.loads(r.stdout)["descriptor"] == "owks"
    assert json.loads(r.stdout)["results"][0]["id"] == "star1"


def test_a_record_of_an_older_owks_is_read_with_what_its_missing_parameters_meant(coll, tmp_path):
    root, cfg = coll
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    record = json.loads((w / "collection.json").read_text())
    for key in ("laplacian.operator", "mesh.min_component_area", "selection.spectrum", "selection.learned",
                "selection.folds", "selection.seed"):
        del record["parameters"][key]  # as 0.3.0 wrote it
    (w / "collection.json").write_text(json.dumps(record))
    r = owks("run", cfg, "--set", f"workdir={w}")
    # the folds' choices did not exist (off): a change to re-tune for; the cotangent operator and keeping every
    # component are what 0.3.0 did: no change
    assert r.returncode == 2 and "which has changed" in r.stderr
    assert "selection.learned False -> True" in r.stderr and "selection.spectrum False -> True" in r.stderr
    assert "laplacian.operator" not in r.stderr and "min_component_area" not in r.stderr
    assert owks("run", cfg, "--set", f"workdir={w}", "--set", "selection.learned=false",
                "--set", "selection.spectrum=false").returncode == 0


def _age(folder, seconds_ago):
    t = time.time() - seconds_ago
    os.utime(folder, (t, t))


def test_prune_removes_the_least_recently_used_queries_and_nothing_else(coll, tmp_path):
    from owks_cli.io.keys import content_key

    root, _ = coll
    w = tmp_path / "w"
    shutil.copytree(root / "work", w, ignore=shutil.ignore_patterns("queries"))  # other tests' queries left out
    new = tmp_path / "new"
    generate_dataset(new, classes=["star"], poses=1, resolution=28, seed=9)
    assert owks("add", new / "star0.off", "-w", w).returncode == 2  # the collection has a star0: taken
    shutil.copy(new / "star0.off", tmp_path / "appended.off")
    assert owks("add", tmp_path / "appended.off", "-w", w).returncode == 0
    scans = []
    for i, mid in enumerate(["star1", "snake3"]):
        scans.append(tmp_path / f"scan{i}.off")
        shutil.copy(root / "data" / f"{mid}.off", scans[-1])
    first = owks("query", *scans, "-w", w, "--format", "json", "--no-picture")
    assert first.returncode == 0, first.stderr
    meshes = w / "queries" / "meshes"
    key = {p.name: content_key(p.read_bytes())[1] for p in [*scans, tmp_path / "appended.off"]}
    assert all((meshes / k / "eigen.h5").exists() for k in key.values())
    _age(meshes / key["scan0.off"], 2 * 3600)
    _age(meshes / key["scan1.off"], 3 * 3600)  # the least recently used
    _age(meshes / key["appended.off"], 4 * 3600)
    before, results = digest(w), sorted((w / "queries").glob("*.json"))
    keep_mb = sum(f.stat().st_size for f in (meshes / key["scan0.off"]).iterdir()) / 1e6 + 0.01
    r = owks("prune", "-w", w, "--keep-mb", keep_mb)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"removed {meshes / key['scan1.off']} (")
    assert "removed the artefacts of 1 queries" in r.stderr and "kept 1 (" in r.stderr
    assert not (meshes / key["scan1.off"]).exists() and (meshes / key["scan0.off"]).exists()
    dry = owks("prune", "-w", w, "--dry-run")
    assert dry.returncode == 0 and dry.stdout.startswith(f"would remove {meshes / key['scan0.off']} (")
    assert (meshes / key["scan0.off"]).exists()
    assert owks("prune", "-w", w).returncode == 0
    # the shape owks add appended keeps its artefacts; ranked lists stay; the collection is untouched
    assert sorted(p.name for p in meshes.iterdir()) == [key["appended.off"]]
    assert sorted((w / "queries").glob("*.json")) == results and results
    assert digest(w) == before
    again = owks("query", *scans, "-w", w, "--format", "json", "--no-picture")
    assert again.returncode == 0 and again.stdout == first.stdout  # described again: the same answers


def test_prune_keeps_a_query_in_use_and_finishes_an_interrupted_one(coll, tmp_path):
    root, _ = coll
    w = tmp_path / "w"
    shutil.copytree(root / "work", w, ignore=shutil.ignore_patterns("queries"))
    shutil.copy(root / "data" / "biped2.off", tmp_path / "scan.off")
    assert owks("query", tmp_path / "scan.off", "-w", w, "--format", "tsv", "--no-picture").returncode == 0
    left = w / "queries" / "meshes" / ".removing-0123456789ab-77"
    left.mkdir()
    (left / "eigen.h5").write_bytes(b"x" * 1000)
    _age(left, 10)
    r = owks("prune", "-w", w)
    assert r.returncode == 0, r.stderr
    assert not left.exists() and "kept 1 (" in r.stderr and "1 of them in use" in r.stderr
    assert len(list((w / "queries" / "meshes").iterdir())) == 1
