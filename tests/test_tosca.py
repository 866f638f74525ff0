"""Real TOSCA meshes (../shared/data/tosca_5k, research licence: read in place, never copied here)."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import TOSCA, needs_tosca

CMD = [sys.executable, "-c", "from owks_cli.cli import main; main()"]


@needs_tosca
@pytest.mark.slow
def test_poses_of_a_class_are_closer_than_other_classes(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for name in ["cat0", "cat1", "cat2", "horse0", "horse5", "horse6"]:
        os.symlink(TOSCA / f"{name}.off", data / f"{name}.off")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: w\njobs: 2\neigen: {k: 100}\n"
                   "mpso: {swarm_size: 5, iterations: 10, runs: 2}\nbaselines: {gps_pairs: 5000}\n")
    r = subprocess.run(CMD + ["run", str(cfg)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(tmp_path / "w/retrieval/distances.h5") as h5:
        labels = np.array([x.decode() if isinstance(x, bytes) else x for x in h5["labels"][()]])
        same = labels[:, None] == labels[None, :]
        off = ~np.eye(len(labels), dtype=bool)
        for name in ["owks", "wks", "owks-paper", "owks-global-discriminative"]:
            D = h5[f"D/{name}"][()]
            assert D[same & off].mean() < D[~same].mean(), name
    for cls in ["cat", "horse"]:
        res = json.loads((tmp_path / f"w/optimize/train/{cls}.json").read_text())
        assert res["fitness"] <= res["fitness_at_default_alpha"]


@needs_tosca
@pytest.mark.slow
def test_full_tosca_run(tmp_path):
    cfg = tmp_path / "t.yaml"
    cfg.write_text(f"dataset: {TOSCA}\nworkdir: {tmp_path / 'w'}\njobs: 2\n")
    r = subprocess.run(CMD + ["run", str(cfg)], capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, r.stderr[-3000:]
    m = json.loads((tmp_path / "w/evaluation/metrics_all.json").read_text())
    # An independent computation of the area-weighted 10-bin histogram of WKS(s, e_1), alpha = 7, gave
    # NN 0.91 / FT 0.76 on these 81 meshes.
    assert m["wks"]["NN"] == pytest.approx(0.91, abs=0.05) and m["wks"]["FT"] == pytest.approx(0.76, abs=0.06)
    for f in (tmp_path / "w/optimize").glob("*.json"):
        res = json.loads(f.read_text())
        assert res["fitness"] <= res["fitness_at_default_alpha"], f.stem
