"""Nothing owks writes may land outside its work folder, whatever the mesh ids, class names and configs say.

Unsafe names are refused before any work, with one line naming the file and the name (README, "Names").
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from owks_cli.errors import ArtefactError, ConfigError
from owks_cli.io.safe_names import RESERVED, check_class_name, check_mesh_id, inside, name_defect

from conftest import icosphere

OWKS = Path(sys.executable).parent / "owks"
V, F = icosphere(1)
OFF = "OFF\n%d %d 0\n" % (len(V), len(F)) + "".join("%r %r %r\n" % tuple(map(float, v)) for v in V) + "".join(
    "3 %d %d %d\n" % tuple(f) for f in F)


def owks(*args):
    return subprocess.run([str(OWKS), *map(str, args)], capture_output=True, text=True, timeout=300)


def snapshot(root: Path, skip: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in root.rglob("*") if skip not in p.parents and p != skip}


def cla(classes: dict[str, list[str]]) -> str:
    blocks = [f"{name} 0 {len(ids)}\n" + "".join(f"{i}\n" for i in ids) for name, ids in classes.items()]
    return f"PSB 1\n{len(classes)} {sum(map(len, classes.values()))}\n\n" + "\n".join(blocks)


@pytest.mark.parametrize("name, defect", [
    ("", "is empty"), (".", "relative folder"), ("..", "relative folder"), ("../../../outside/pwn", "separator"),
    ("/tmp/victim", "separator"), ("a\\b", "separator"), ("a\x07b", "control character"), ("a\u202eb", "control"),
    (".hidden", "starts with '.'"), ("x" * 201, "longer than 200 bytes"), ("é" * 101, "longer than 200 bytes"),
])
def test_unsafe_names_are_named(name, defect):
    assert defect in name_defect(name)


@pytest.mark.parametrize("name", ["cat", "Cat-2", "8_gorilla_03", "é" * 100, "a b", "x..", "-x"])
def test_safe_names_pass(name):
    assert name_defect(name) is None and check_class_name(name, "f.cla") == name


def test_reserved_class_names_and_mesh_id_components():
    for name in RESERVED:
        with pytest.raises(ConfigError, match=f"class name '{name}' is reserved"):
            check_class_name(name, "f.cla")
    assert check_mesh_id("cat-poses/0001", "x") == "cat-poses/0001"
    assert check_mesh_id("global", "x") == "global"  # a mesh may be called so; only classes name targets
    for bad in ["a/../b", "a//b", "/abs", "a/.b"]:
        with pytest.raises(ConfigError, match="cannot name an artefact folder"):
            check_mesh_id(bad, "x")


def test_inside_refuses_escapes(tmp_path):
    assert inside(tmp_path, "optimize", "cat.h5") == tmp_path / "optimize" / "cat.h5"
    for parts in [("..", "x"), ("/tmp/victim.h5",), ("a", "..", "..", "x"), ("",)]:
        with pytest.raises(ArtefactError, match="outside the work folder"):
            inside(tmp_path, *parts)


@pytest.mark.parametrize("bad", ["../../../outside/pwn", "/tmp/victim", "global", "global-discriminative",
                                 "cat\x07"])
@pytest.mark.parametrize("command", ["optimize", "run"])
def test_hostile_class_names_are_refused_before_any_work(tmp_path, bad, command):
    data = tmp_path / "data"
    data.mkdir()
    for i in range(4):
        (data / f"m{i}.off").write_text(OFF)
    (data / "labels.cla").write_text(cla({"ok": ["m0", "m1"], bad: ["m2", "m3"]}))
    w = tmp_path / "deep" / "w"
    (tmp_path / "c.yaml").write_text(f"dataset: {data}\nworkdir: {w}\neigen: {{k: 10}}\n")
    before = snapshot(tmp_path, w)
    if command == "run":
        r = owks("run", tmp_path / "c.yaml")
    else:
        r = owks("optimize", data, "--all-classes", "-w", w, "--set", "eigen.k=10")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "labels.cla" in r.stderr and f"class name {bad!r}" in r.stderr and "rename the class" in r.stderr
    assert snapshot(tmp_path, w) == before and not w.exists()


def test_unsafe_folder_labels_and_file_names_are_refused(tmp_path):
    (tmp_path / "d1" / "global").mkdir(parents=True)
    (tmp_path / "d1" / "global" / "a.off").write_text(OFF)
    r = owks("optimize", tmp_path / "d1", "--global", "-w", tmp_path / "w")
    assert r.returncode == 2 and "labels from folder" in r.stderr and "class name 'global' is reserved" in r.stderr
    (tmp_path / "d2").mkdir()
    (tmp_path / "d2" / "cat\x1b.off").write_text(OFF)
    r = owks("laplacian", tmp_path / "d2", "-w", tmp_path / "w")
    assert r.returncode == 2 and "contains a control character" in r.stderr and "rename the file" in r.stderr
    # a file named "...off" has the stem "..": it would make W/meshes/.. the mesh's folder
    (tmp_path / "...off").write_text(OFF)
    r = owks("laplacian", tmp_path / "...off", "-w", tmp_path / "w")
    assert r.returncode == 2 and "mesh id '..'" in r.stderr
    assert not (tmp_path / "w").exists()


def test_an_unwritable_work_folder_is_a_one_line_error(tmp_path):
    (tmp_path / "a.off").write_text(OFF)
    (tmp_path / "file").write_text("not a folder")
    r = owks("laplacian", tmp_path / "a.off", "-w", tmp_path / "file" / "w")
    # refused before any work: the work folder's marker is its first file
    assert r.returncode == 2 and "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    assert "cannot create its folder (Not a directory)" in r.stderr and len(r.stderr.splitlines()) == 1
    if os.geteuid() == 0:
        pytest.skip("root ignores permission bits: the read-only case needs another user")
    w = tmp_path / "ro"
    w.mkdir(mode=0o555)
    r = owks("laplacian", tmp_path / "a.off", "-w", w)
    assert r.returncode == 2 and "Permission denied" in r.stderr, r.stderr


def test_a_symlink_inside_the_work_folder_cannot_take_files_out_of_it(tmp_path):
    from owks_cli.errors import ArtefactError
    from owks_cli.io.safe_names import inside

    w, elsewhere = tmp_path / "w", tmp_path / "elsewhere"
    w.mkdir()
    elsewhere.mkdir()
    (w / "keypoints").symlink_to(elsewhere)
    with pytest.raises(ArtefactError, match="a symbolic link takes it outside the work folder"):
        inside(w, "keypoints", "cat0.ply")
    from conftest import write_off

    write_off(tmp_path / "a.off", *icosphere(2))
    r = owks("describe", tmp_path / "a.off", "-w", w, "--set", "eigen.k=20")
    assert "a symbolic link takes it outside the work folder" in r.stderr and r.returncode != 0
    assert list(elsewhere.iterdir()) == []
    # a work folder that is itself a link (to a bigger disk, say) is fine
    (tmp_path / "w2").symlink_to(elsewhere)
    assert inside(tmp_path / "w2", "meshes", "a", "eigen.h5") == tmp_path / "w2" / "meshes" / "a" / "eigen.h5"


def test_a_work_folder_that_is_a_file_is_one_line(tmp_path):
    from conftest import write_off

    write_off(tmp_path / "a.off", *icosphere(1))
    (tmp_path / "w").write_text("not a folder")
    r = owks("eigen", tmp_path / "a.off", "-w", tmp_path / "w")
    assert r.returncode == 2 and r.stderr.strip() == f"owks: error: {tmp_path / 'w'}: the work folder is a file; " \
                                                     "give a folder (-w)"
