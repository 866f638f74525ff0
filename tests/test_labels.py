"""Labels: the name/folder/cla rules, .cla reading and writing, and the per-class split."""

from __future__ import annotations

import csv
from collections import Counter

import numpy as np
import pytest

from owks_cli.errors import ConfigError, ParameterError
from owks_cli.io.labels import infer_labels, label_from_name, read_cla, train_test_split, write_cla

from conftest import TOSCA, needs_tosca

# A hand-written file in the PSB layout: blank lines, a parent class with no models, a child class.
PSB_TEXT = """PSB 1
3 5

animal 0 0
cat animal 2
10
11

hand 0 3
0
1

2
"""


def tosca_manifest() -> list[tuple[str, str]]:
    with open(TOSCA / "MANIFEST.tsv", newline="") as fh:
        return [(row["file"], row["class"]) for row in csv.DictReader(fh, delimiter="\t")]


@needs_tosca
@pytest.mark.tosca
def test_name_rule_matches_tosca_manifest_classes():
    rows = tosca_manifest()
    assert len(rows) == 81
    for file, cls in rows:
        assert label_from_name(file) == cls, file
    stems = [f.rsplit(".", 1)[0] for f, _ in rows]
    labels, rule = infer_labels(stems)
    assert rule == "name"
    assert labels == [c for _, c in rows]


@pytest.mark.parametrize(
    "mesh_id, expected",
    [
        ("cat10", "cat"),
        ("8_gorilla_03", "gorilla"),
        ("centaur0", "centaur"),
        ("David_3", "david"),
        ("cat10.off", "cat"),
        ("shapes/horse7.ply", "horse"),
        ("__12_wolf", "wolf"),
    ],
)
def test_label_from_name(mesh_id, expected):
    assert label_from_name(mesh_id) == expected


def test_label_from_name_without_letters_raises():
    with pytest.raises(ParameterError, match="1234"):
        label_from_name("1234.off")


def test_infer_folder_rule_and_fallback_to_name():
    labels, rule = infer_labels(["cat-poses/0001", "dog-poses/0002", "a/b/cat-poses/0003.off"])
    assert (labels, rule) == (["cat-poses", "dog-poses", "cat-poses"], "folder")
    labels, rule = infer_labels(["cat1", "dog2"])
    assert (labels, rule) == (["cat", "dog"], "name")
    # one stray file beside class folders used to switch every shape to the name rule: refused, named
    with pytest.raises(ConfigError, match="1 meshes are in class folders and 1 are not \\(e.g. dog2\\)"):
        infer_labels(["poses/cat1", "dog2"])


def test_the_name_rule_knows_unicode_letters():
    labels, rule = infer_labels(["café_0", "café_1", "cafè_0", "cafè_1", "日本0", "Ünïcode-3"])
    assert rule == "name" and labels == ["café", "café", "cafè", "cafè", "日本", "ünïcode"]
    with pytest.raises(ParameterError, match="containing letters"):
        label_from_name("0_1-2")


def test_file_names_that_are_not_utf8_are_refused_up_front():
    from owks_cli.io.safe_names import check_mesh_id

    bad = b"caf\xe9_0".decode("utf-8", "surrogateescape")  # a Latin-1 byte in a file name, as Python reads it
    with pytest.raises(ConfigError, match="is not valid UTF-8 text; rename the file"):
        check_mesh_id(bad, f"{bad}.off")


def test_infer_from_cla_matches_stems_and_numbers():
    cla = {"12": "hand", "0003": "bird", "T7": "cat", "7": "not-this"}
    ids = ["T12", "shrec/T3.off", "T7", "12"]
    labels, rule = infer_labels(ids, cla)
    assert rule == "cla"
    assert labels == ["hand", "bird", "cat", "hand"]


def test_infer_from_cla_reports_missing_ids():
    cla = {"0": "a"}
    ids = ["T0"] + [f"T{i}" for i in range(1, 8)]
    with pytest.raises(ConfigError) as exc:
        infer_labels(ids, cla)
    msg = str(exc.value)
    assert "7 of 8" in msg and "T1, T2, T3, T4, T5" in msg and "and 2 more" in msg
    assert "T6" not in msg


def test_read_hand_written_psb_file(tmp_path):
    p = tmp_path / "test.cla"
    p.write_text(PSB_TEXT)
    assert read_cla(p) == {"10": "cat", "11": "cat", "0": "hand", "1": "hand", "2": "hand"}


def test_write_read_round_trip(tmp_path):
    labels = {"T3": "bird", "T0": "hand", "T1": "bird", "T22": "centaur", "T2": "hand"}
    p = write_cla(tmp_path / "x.cla", labels)
    assert read_cla(p) == labels
    lines = p.read_text().splitlines()
    assert lines[:2] == ["PSB 1", "3 5"]
    assert "bird 0 2" in lines and "hand 0 2" in lines and "centaur 0 1" in lines


@pytest.mark.parametrize("labels", [{"a b": "cat"}, {"a": "big cat"}, {"": "cat"}, {"a": ""}])
def test_write_rejects_names_that_break_the_format(tmp_path, labels):
    with pytest.raises(ParameterError):
        write_cla(tmp_path / "x.cla", labels)


@pytest.mark.parametrize(
    "text, line, defect",
    [
        ("", 1, "empty file"),
        ("PSB 2\n1 1\ncat 0 1\n0\n", 1, "header"),
        ("\nPSB 1\n1 x\ncat 0 1\n0\n", 3, "two non-negative integers"),
        ("PSB 1\n1 1\ncat 0\n0\n", 3, "<class name> <parent> <n_models>"),
        ("PSB 1\n1 1\ncat 0 one\n0\n", 3, "<class name> <parent> <n_models>"),
        ("PSB 1\n1 3\ncat 0 3\n0\n1\n", 5, "declares 3 models, reached end of file after 2"),
        ("PSB 1\n2 1\ncat 0 1\n0\n", 4, "expected 2 classes"),
        ("PSB 1\n1 2\ncat 0 2\n0\n0 1\n", 5, "one model id"),
        ("PSB 1\n2 2\ncat 0 1\n0\n\ndog 0 1\n0\n", 7, "listed again"),
        ("PSB 1\n1 1\ncat 0 1\n0\ndog 0 1\n", 5, "unexpected content"),
        ("PSB 1\n1 3\ncat 0 2\n0\n1\n", 2, "declares 3 models, the classes list 2"),
    ],
)
def test_malformed_cla_names_file_and_line(tmp_path, text, line, defect):
    p = tmp_path / "bad.cla"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        read_cla(p)
    assert str(exc.value).startswith(f"{p}:{line}: ")
    assert defect in str(exc.value)


def test_unreadable_cla_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match="missing.cla"):
        read_cla(tmp_path / "missing.cla")


def split_labels():
    # Class sizes 1, 2, 3, 5, 6, 7, interleaved so that indices are not grouped by class.
    sizes = {"a": 1, "b": 2, "c": 3, "d": 5, "e": 6, "f": 7}
    pool = [name for name, n in sizes.items() for _ in range(n)]
    return [pool[i] for i in np.random.default_rng(99).permutation(len(pool))]


def test_split_is_deterministic_disjoint_and_covering():
    labels = split_labels()
    tr, te = train_test_split(labels, 0.5, seed=3)
    tr2, te2 = train_test_split(labels, 0.5, seed=3)
    assert np.array_equal(tr, tr2) and np.array_equal(te, te2)
    assert np.all(np.diff(tr) > 0) and np.all(np.diff(te) > 0)
    assert set(tr.tolist()).isdisjoint(te.tolist())
    assert sorted(tr.tolist() + te.tolist()) == list(range(len(labels)))
    others = [train_test_split(labels, 0.5, seed=s)[0] for s in range(4, 9)]
    assert any(not np.array_equal(tr, o) for o in others)


@pytest.mark.parametrize(
    "fraction, expected_train",
    [
        # Hand-computed: round half up of fraction * n, within [1, n - 1]; a singleton trains.
        (0.5, {"a": 1, "b": 1, "c": 2, "d": 3, "e": 3, "f": 4}),
        (0.25, {"a": 1, "b": 1, "c": 1, "d": 1, "e": 2, "f": 2}),
        (0.9, {"a": 1, "b": 1, "c": 2, "d": 4, "e": 5, "f": 6}),
        (0.0, {"a": 1, "b": 1, "c": 1, "d": 1, "e": 1, "f": 1}),
    ],
)
def test_split_per_class_counts(fraction, expected_train):
    labels = split_labels()
    tr, te = train_test_split(labels, fraction, seed=0)
    assert Counter(labels[i] for i in tr) == Counter(expected_train)
    sizes = Counter(labels)
    expected_test = {k: sizes[k] - v for k, v in expected_train.items() if sizes[k] > v}
    assert Counter(labels[i] for i in te) == Counter(expected_test)


@pytest.mark.parametrize("fraction", [-0.1, 1.5, float("nan"), True, "0.5"])
def test_split_rejects_bad_fraction(fraction):
    with pytest.raises(ParameterError):
        train_test_split(["a", "a"], fraction)


def test_a_dataset_takes_its_classes_from_a_tsv_of_file_names(tmp_path):
    from owks_cli.io.dataset import load_dataset

    from conftest import icosphere, write_off

    V, F = icosphere(1)
    for name in ("a1", "a2", "b1", "b2"):
        write_off(tmp_path / "shapes" / f"{name}.off", V, F)
    tsv = tmp_path / "classes.tsv"
    tsv.write_text("# file\tclass\na1.off\tcup\na2\tcup\nb1.off\tvase\nb2.off\tvase\n", encoding="utf-8")
    ds = load_dataset([tmp_path / "shapes"], tsv, 0.5, 0)
    assert dict(zip(ds.ids, ds.labels)) == {"a1": "cup", "a2": "cup", "b1": "vase", "b2": "vase"}
