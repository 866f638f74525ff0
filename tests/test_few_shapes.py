"""A run with too few good shapes says why it stops, and every failure is listed (issue 38, section 1)."""

import shutil

import pytest

from owks_cli.demo.generator import generate_dataset

from conftest import run_owks as owks

CFG = "dataset: data\nworkdir: w\njobs: 2\neigen: {k: 30}\nmpso: {swarm_size: 4, iterations: 3, runs: 1}\n"


def test_a_mostly_bad_dataset_lists_every_failure_and_says_which_stages_it_skipped(tmp_path):
    generate_dataset(tmp_path / "data", classes=["biped", "star", "snake"], poses=4, resolution=22)
    (tmp_path / "data" / "demo.cla").unlink()  # labels from the names
    bad = [f"{c}{i}" for c in ("biped", "star", "snake") for i in (1, 2, 3)]
    for name in bad:
        (tmp_path / "data" / f"{name}.off").write_text("OFF garbage\n")
    (tmp_path / "c.yaml").write_text(CFG)
    r = owks("run", tmp_path / "c.yaml")
    assert r.returncode == 1 and "internal error" not in r.stderr, r.stderr
    assert "9 failed:" in r.stderr and all(f"{name}.off: line 1:" in r.stderr for name in bad)
    assert "global alphas not tuned: no class has 2 training shapes" in r.stderr
    assert "the run stopped before its report" in r.stderr


def test_a_dataset_of_one_mesh_stops_after_its_eigenpairs(tmp_path):
    generate_dataset(tmp_path / "all", classes=["star"], poses=1, resolution=22)
    (tmp_path / "data").mkdir()
    shutil.copy(tmp_path / "all" / "star0.off", tmp_path / "data")
    (tmp_path / "c.yaml").write_text(CFG)
    r = owks("run", tmp_path / "c.yaml")
    assert r.returncode == 1 and "internal error" not in r.stderr, r.stderr
    assert "optimize, describe, retrieve and evaluate skipped: 1 of the 1 shapes have eigenpairs" in r.stderr
    assert "eigen: 1 built" in r.stderr


@pytest.mark.slow  # a whole run at the default parameters
def test_run_takes_a_dataset_folder_with_the_defaults(tmp_path):
    generate_dataset(tmp_path / "my coll", classes=["biped", "star", "snake"], poses=4, resolution=22)
    r = owks("run", tmp_path / "my coll", "--set", "eigen.k=30", "--set", "mpso.runs=1", "--set", "mpso.iterations=3",
             "--set", "mpso.swarm_size=4", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "runs" / "my coll" / "index.h5").exists()
    assert (tmp_path / "runs" / "my coll" / "evaluation" / "report.md").exists()
