"""``owks run`` end to end on a tiny generated dataset: results, reuse, resume after SIGKILL, dask backend."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from owks_cli.core.mesh.perturb import perturb
from owks_cli.demo.generator import generate_dataset
from owks_cli.io.mesh_io import read_mesh

from conftest import run_owks, write_off

# owks-global is owks in a run (owks is described at the global alpha): computed once, named in the report
DESCRIPTORS = {"owks", "owks-paper", "owks-global-discriminative", "owks-multi-alpha", "wks",
               "wks-multiscale", "hks", "hks-multiscale", "sihks", "gps", "shapedna", "area", "bof-wks", "bof-hks",
               "lda", "owks-fused"}


owks = run_owks  # in-process; a real process only where one matters (SIGKILL below)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    generate_dataset(root / "data", classes=["biped", "star", "snake"], poses=4, resolution=30)
    # one shape with a speck beside it, as a scanner delivers: flagged in the report, ranked like the others
    V, polygons = read_mesh(root / "data" / "star1.off")
    write_off(root / "data" / "star1.off", *perturb(V, polygons[0], "extra-components", 1, seed=0))
    cfg = root / "tiny.yaml"
    cfg.write_text("dataset: data\nworkdir: work\njobs: 2\neigen: {k: 40}\n"
                   "mpso: {swarm_size: 6, iterations: 8, runs: 2}\nbaselines: {gps_pairs: 2000}\n")
    first = owks("run", cfg)
    assert first.returncode == 0, first.stderr
    return root, cfg, first


def test_the_configs_list_of_descriptors_is_what_a_run_computes():
    from owks_cli.core.retrieval.names import DESCRIPTORS as KNOWN

    assert set(KNOWN) == DESCRIPTORS | {"owks-global"}  # owks-global: computed as owks in a run (an alias)


def metrics(workdir):
    return json.loads((workdir / "evaluation" / "metrics.json").read_text())


def test_run_writes_every_result(tiny):
    root, _, first = tiny
    w = root / "work"
    assert not (w / "cache").exists()  # the optimize stage's shared bases: removed when it ended
    m = metrics(w)
    assert set(m) == DESCRIPTORS
    for name, row in m.items():
        assert set(row) == {"NN", "FT", "ST", "E", "DCG"}
        assert all(0 <= v <= 1 for v in row.values()), name
    for target in ["biped", "star", "snake", "global", "global-discriminative"]:
        res = json.loads((w / "optimize" / "train" / f"{target}.json").read_text())
        assert 1.0 <= res["alpha_opt"] <= 30.0 and len(res["alpha_runs"]) == 2
        assert res["fitness"] <= res["fitness_at_default_alpha"] + 1e-15
    with h5py.File(w / "retrieval" / "distances.h5") as h5:
        D = h5["D/owks-paper"][()]
        assert D.shape == (12, 12) and np.allclose(D, D.T) and np.all(np.diag(D) == 0)
    report = (w / "evaluation" / "report.md").read_text()
    for png in ["pr_curves.png", "mds_shapes.png", "mds_keypoints.png", "keypoints.png", "mpso_star.png"]:
        assert (w / "evaluation" / png).stat().st_size > 1000 and png in report
    # the paper's SHREC'15 table only where the config names that benchmark (published: shrec15), not here
    assert "OWKS (paper)" not in report and "time per stage" in first.stderr
    unlinked = [f.name for f in (w / "evaluation").glob("*.png") if f"({f.name})" not in report]
    assert not unlinked and (w / "evaluation" / "ranked_owks.png").exists()
    assert "| owks (= owks-global) |" in report
    ids = [p.stem for p in (root / "data").glob("*.off")]
    assert len(ids) == 12
    for mid in ids:  # owks run writes the keypoint files describe --help promises
        assert (w / "keypoints" / f"{mid}.ply").exists() and (w / "keypoints" / f"{mid}.png").exists()
    assert "labels from cla" in first.stderr  # demo.cla found in the dataset folder
    flagged = report[report.index("## Shapes flagged"):].split("\n## ")[0]
    assert "| star1 | star | 2 connected components (2 zero eigenvalues) |" in flagged
    assert flagged.count("\n| ") == 2  # the header and star1's row: the other shapes are clean


def test_fusion_is_chosen_on_training_folds_and_never_loses_to_a_component_there(tiny):
    from owks_cli.core.retrieval.fusion import fused_distance
    from owks_cli.core.retrieval.metrics import retrieval_metrics
    from owks_cli.io.artefacts import read_artefact

    root, _, _ = tiny
    art = read_artefact(root / "work" / "retrieval" / "distances.h5", "retrieve")
    fusion = art.attrs["info"]["fusion"]
    names = fusion["components"]
    assert "owks-paper" not in names and {"shapedna", "area", "bof-wks", "lda"} <= set(names)
    assert names[-1] == "lda"  # blended in last, its share chosen by the folds
    train = np.asarray(art["train"])
    labels = np.asarray(art["labels"])[train]

    def train_score(D):
        m = retrieval_metrics(D[np.ix_(train, train)], labels)
        return (m["FT"] + m["DCG"]) / 2

    # a component alone is scored on the training queries (it fits nothing), as the fusion recorded it
    alone = fusion["estimates"]["alone"]
    for n in alone:
        assert alone[n] == pytest.approx(train_score(art["D"][n]), abs=1e-12), n
    if fusion["chosen"].endswith(" alone") and fusion["chosen"] != "the learnt metric alone":
        assert alone[fusion["chosen"].removesuffix(" alone")] == max(alone.values()) == fusion["estimate"]
    else:  # the fusion's held-out estimate is at least every component alone's
        kept = fusion["estimates"]["blend"][str(float(fusion["blend"]))]
        assert kept == fusion["estimate"] and kept >= max(alone.values())
    # among the shares of the best estimate, the one of the widest held-out margin
    blends, margins = fusion["estimates"]["blend"], fusion["estimates"]["blend margin"]
    best = [b for b, v in blends.items() if v == max(blends.values())]
    assert str(float(fusion["blend"])) in best
    assert margins[str(float(fusion["blend"]))] == max(margins[b] for b in best)
    fz = read_artefact(root / "work" / "retrieval" / "fusion.h5", "fusion")
    Ds = np.stack([art["D"][n] for n in names])
    np.testing.assert_allclose(fused_distance(Ds, fz["scales"], fz["weights"]), art["D"]["owks-fused"], rtol=1e-12)
    runs = 2 if len(fusion["kept"]) > 1 and fusion["chosen"] == "fusion" and fusion["blend"] < 1 else 0
    assert fz["gbest_fitness"].shape == (runs, 9)  # runs x (iterations + 1) of the tiny config
    report = (root / "work" / "evaluation" / "report.md").read_text()
    assert "Choices made on the training split" in report
    tied = any(sum(v == max(by.values()) for v in by.values()) > 1
               for by in (fusion["estimates"]["blend"], fusion["estimates"]["shrinkage"]))
    assert ("told apart by the held-out margin" in report) == tied
    assert ("mpso_fusion.png" in report) == bool(runs)
    for row in ("| owks-paper | uses the query's label |", "| owks-fused | tuned on the training split |",
                "| shapedna | tuned on the training split |", "| lda | tuned on the training split |"):
        assert row in report, row


def test_second_run_reuses_everything(tiny):
    _, cfg, _ = tiny
    r = owks("run", cfg)
    assert r.returncode == 0, r.stderr
    for stage in ["laplacian", "eigen", "describe"]:
        assert f"{stage}: 0 built, 12 reused" in r.stderr
    assert "optimize: 0 built, 5 reused" in r.stderr
    assert "the 12 meshes' artefacts and every alpha are fresh" in r.stderr and "nothing redrawn" in r.stderr


def test_a_retrieval_to_redo_verifies_the_descriptors_first(tiny, tmp_path):
    """Fresh per-mesh keys do not spare the verification when the retrieval must be redone: it reads every describe
    artefact, so a damaged one (values edited under its key) is rebuilt first, not read."""
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    with h5py.File(w / "meshes" / "star0" / "describe.h5", "a") as h5:
        h5["owks"][0] = h5["owks"][0] + 1.0  # the stored CRC no longer matches
    for f in (w / "keypoints").glob("star0.*"):  # the keypoint files stay newer than the artefact: fresh by keys
        os.utime(f)
    r = owks("run", cfg, "-w", w, "--set", "retrieval.metric=l2", "--retune")
    assert r.returncode == 0, r.stderr
    assert "are fresh (decided from their keys)" not in r.stderr and "replaced a corrupt artefact" in r.stderr


def test_a_rerun_missing_one_keypoint_picture_verifies_and_redraws_it(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    picture = next((w / "keypoints").glob("*.png"))
    picture.unlink()
    r = owks("run", cfg, "-w", w)
    assert r.returncode == 0, r.stderr
    assert "are fresh (decided from their keys)" not in r.stderr and picture.exists()
    assert "describe: 0 built, 12 reused" in r.stderr and "optimize: 0 built, 5 reused" in r.stderr


def test_changed_mpso_parameter_redoes_no_eigendecomposition(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    shutil.copytree(root / "work", tmp_path / "w")  # its own folder: the module's stays as the fixture made it
    refused = owks("run", cfg, "--set", "mpso.iterations=9", "-w", tmp_path / "w")  # never re-tuned unasked
    assert refused.returncode == 2 and "parameters mpso.iterations 8 -> 9. Rerun with --retune" in refused.stderr
    r = owks("run", cfg, "--set", "mpso.iterations=9", "-w", tmp_path / "w", "--retune")
    assert r.returncode == 0, r.stderr
    assert "re-tuning the collection (parameters mpso.iterations 8 -> 9)" in r.stderr
    assert "eigen: 0 built, 12 reused" in r.stderr and "optimize: 5 built, 0 reused" in r.stderr


def test_evaluate_runs_from_cached_artefacts_only(tiny, tmp_path):
    root, _, _ = tiny
    import shutil

    w = tmp_path / "copy"
    shutil.copytree(root / "work", w)
    for f in (w / "meshes").rglob("eigen.h5"):
        f.unlink()
    r = owks("evaluate", "-w", w)
    assert r.returncode == 0, r.stderr
    assert metrics(w) == metrics(root / "work")


def test_query_prints_ranked_lists_and_writes_tsv(tiny):
    root, cfg, _ = tiny
    r = owks("retrieve", root / "data", "-c", cfg, "--query", "star1", "--top", "3")
    assert r.returncode == 0, r.stderr
    assert "query star1 (class star)" in r.stdout and "owks-paper" in r.stdout
    rows = (root / "work" / "retrieval" / "query_star1.tsv").read_text().splitlines()
    assert rows[0].split("\t") == ["descriptor", "rank", "id", "label", "distance", "relevant"]
    assert len(rows) == 1 + 3 * len(DESCRIPTORS)
    bad = owks("retrieve", root / "data", "-c", cfg, "--query", "nosuch")
    assert bad.returncode == 2 and "'nosuch' is neither a mesh id of this dataset" in bad.stderr


def test_optimize_command_and_its_errors(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    train = (w / "optimize" / "train" / "star.json").read_bytes()
    r = owks("optimize", root / "data", "-c", cfg, "--class", "star", "--runs", "2", "-w", w)
    assert r.returncode == 0, r.stderr
    # all shapes' result lives beside the run's training-split result and does not replace it
    assert json.loads((w / "optimize" / "all" / "star.json").read_text())["subset"] == "all"
    assert (w / "optimize" / "train" / "star.json").read_bytes() == train
    assert "star: alpha_opt" in r.stderr
    r = owks("optimize", root / "data", "-c", cfg, "--class", "dragon", "-w", root / "refused")
    assert r.returncode == 2 and "no class 'dragon'" in r.stderr and "biped, snake, star" in r.stderr
    r = owks("optimize", root / "data", "-c", cfg, "--class", "stra", "-w", root / "refused")
    assert r.returncode == 2 and "did you mean star?" in r.stderr
    assert not (root / "refused").exists()  # refused before any spectral work


def test_optimize_computes_only_the_eigenpairs_its_objective_reads(tiny, tmp_path):
    root, cfg, _ = tiny
    r = owks("optimize", root / "data", "-c", cfg, "--class", "star", "--train-split", "--runs", "1", "-w", tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "optimize" / "train" / "star.json").read_text())
    assert len(res["members"]) == 2 and res["subset"] == "train"
    assert sorted(p.parent.name for p in (tmp_path / "meshes").rglob("eigen.h5")) == sorted(res["members"])
    r = owks("optimize", root / "data", "-c", cfg)
    assert r.returncode == 2 and "name a --class" in r.stderr


@pytest.mark.slow  # three killed runs and a resumed one
def test_sigkill_at_random_moments_resumes_to_the_same_metrics(tiny, tmp_path):
    root, cfg, _ = tiny
    w = tmp_path / "killed"
    rng = np.random.default_rng(7)
    for delay in rng.uniform(0.5, 5.0, size=3):  # the tiny run takes ~6 s: kills fall in every stage
        p = subprocess.Popen([sys.executable, "-c", "from owks_cli.cli import main; main()", "run", str(cfg),
                              "--set", f"workdir={w}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        time.sleep(delay)
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    r = owks("run", cfg, "--set", f"workdir={w}")
    assert r.returncode == 0, r.stderr
    assert metrics(w) == metrics(root / "work")
    from owks_cli.io.artefacts import artefact_key

    for f in w.rglob("*.h5"):  # a kill mid-write may leave a hidden temporary, never a corrupt artefact
        with h5py.File(f) as h5:
            stage = h5.attrs["stage"]
        assert artefact_key(f, stage) is not None, f


@pytest.mark.slow
def test_dask_backend_gives_the_same_metrics(tiny, tmp_path):
    distributed = pytest.importorskip("distributed")
    root, cfg, _ = tiny
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        r = owks("run", cfg, "--set", f"workdir={tmp_path / 'dask'}", "--set", "backend=dask",
                 "--set", f"scheduler={cl.scheduler_address}")
    assert r.returncode == 0, r.stderr
    assert metrics(tmp_path / "dask") == metrics(root / "work")


def test_describe_command_exports_keypoints(tiny, tmp_path):
    root, cfg, _ = tiny
    w = root / "work"
    r = owks("describe", root / "data" / "star0.off", root / "data" / "star1.off", "-c", cfg, "-w", tmp_path,
             "--alpha-from", w / "optimize" / "train" / "star.json")
    assert r.returncode == 0, r.stderr
    alpha = json.loads((w / "optimize" / "train" / "star.json").read_text())["alpha_opt"]
    for mid in ("star0", "star1"):
        with h5py.File(tmp_path / "meshes" / mid / "describe.h5") as h5:
            info = json.loads(h5.attrs["info"])
            owks_vals = h5["owks"][()]
            assert "hist" not in h5  # histograms depend on the collection: retrieve builds them
            kp = h5["keypoints"][()]
        with h5py.File(tmp_path / "meshes" / mid / "laplacian.h5") as h5:
            mass = h5["mass"][()]
        assert info["alpha"] == pytest.approx(alpha) and info["sigma"] == pytest.approx(alpha * info["delta"])
        # area-weighted mean of WKS is 1, to the float32 rounding of the stored eigenvectors (M-norms 1 +- ~1e-7)
        assert (mass * owks_vals).sum() == pytest.approx(1.0, rel=1e-6)
        raw = (tmp_path / "keypoints" / f"{mid}.ply").read_bytes()
        body = raw[raw.index(b"end_header\n") + len(b"end_header\n"):]
        verts = np.frombuffer(body, dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)], count=len(mass))
        assert np.flatnonzero((verts["rgb"] == (220, 20, 20)).all(axis=1)).tolist() == sorted(kp.tolist())
        assert len(kp) > 0
        assert (tmp_path / "keypoints" / f"{mid}.png").stat().st_size > 1000
    r = owks("describe", root / "data" / "star0.off", "-w", tmp_path, "--alpha", "5", "--alpha-from", "x.json")
    assert r.returncode == 2 and "give one of them" in r.stderr


def test_optimize_is_bit_reproducible_and_writes_table_and_traces(tiny, tmp_path):
    root, cfg, _ = tiny
    runs = []
    for w in ("a", "b"):
        r = owks("optimize", root / "data", "-c", cfg, "-w", tmp_path / w, "--class", "snake", "--train-split")
        assert r.returncode == 0, r.stderr
        runs.append(json.loads((tmp_path / w / "optimize" / "train" / "snake.json").read_text()))
    assert runs[0]["alpha_runs"] == runs[1]["alpha_runs"] and runs[0]["fitness_runs"] == runs[1]["fitness_runs"]
    assert runs[0]["subset"] == "train" and len(runs[0]["members"]) == 2
    folder = tmp_path / "a" / "optimize" / "train"
    assert "| [snake](mpso_snake.png) |" in (folder / "summary.md").read_text() and (folder / "mpso_snake.png").exists()


def test_targets_on_workers_equal_one_process_and_the_range_may_exclude_alpha_7(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    out = {}
    for jobs in (1, 2):  # one process (step bars) against the targets on two workers, the global ones first
        w = tmp_path / f"jobs{jobs}"
        shutil.copytree(root / "work" / "meshes", w / "meshes")  # the eigenpairs, reused
        r = owks("optimize", root / "data", "-c", cfg, "--global", "--class", "star", "--train-split", "-j", str(jobs),
                 "--set", "mpso.bounds=[10.0, 20.0]", "-w", w)
        assert r.returncode == 0, r.stderr
        out[jobs] = {t: json.loads((w / "optimize" / "train" / f"{t}.json").read_text())
                     for t in ("global", "global-discriminative", "star")}
    for t, res in out[1].items():
        assert res["alpha_runs"] == out[2][t]["alpha_runs"] and res["fitness_runs"] == out[2][t]["fitness_runs"]
        assert all(10.0 <= a <= 20.0 for a in res["alpha_runs"])
        # the summary's fitness at alpha = 7, outside the search range: the bases were fitted to cover it
        assert res["fitness_at_default_alpha"] == out[2][t]["fitness_at_default_alpha"] >= 0


def test_optimize_flat_fitness_and_single_shape_class(tmp_path):
    from conftest import icosphere, write_off

    V, F = icosphere(2)
    write_off(tmp_path / "d" / "twin0.off", V, F)
    write_off(tmp_path / "d" / "twin1.off", V, F)
    write_off(tmp_path / "d" / "solo0.off", V * [1, 1, 2], F)
    args = ["-w", tmp_path / "w", "--set", "eigen.k=20", "--set", "mpso.runs=2", "--set", "mpso.iterations=5"]
    r = owks("optimize", tmp_path / "d", "--class", "twin", *args)
    assert r.returncode == 0, r.stderr
    assert "fitness constant over every evaluated alpha" in r.stderr
    res = json.loads((tmp_path / "w" / "optimize" / "all" / "twin.json").read_text())
    assert res["fitness"] == 0.0 and all(res["flat_fitness"]) and np.isfinite(res["alpha_opt"])
    r = owks("optimize", tmp_path / "d", "--class", "solo", *args)
    assert r.returncode == 1 and "class 'solo': needs at least 2 shapes in the all set, has 1" in r.stderr


def test_hostile_artefacts_are_verified_and_rebuilt(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    # keypoint indices out of range under a valid key: rebuilt on reuse, never used
    with h5py.File(w / "meshes" / "star1" / "describe.h5", "a") as h5:
        n = h5["owks"].shape[0]
        del h5["keypoints"]
        h5["keypoints"] = np.array([0, n + 5, -1])
    # a malformed optimization result and an edited one: rebuilt by run, refused by describe --alpha-from
    (w / "optimize" / "train" / "star.json").write_text("{not json")
    snake = json.loads((w / "optimize" / "train" / "snake.json").read_text())
    (w / "optimize" / "train" / "snake.json").write_text(json.dumps(dict(snake, alpha_opt=None)))
    for name in ("star", "snake"):
        r = owks("describe", root / "data" / "star1.off", "-w", w, "--alpha-from",
                 w / "optimize" / "train" / f"{name}.json")
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert f"{name}.json: " in r.stderr
    assert "not a readable optimize result" in owks("describe", root / "data" / "star1.off", "-w", w,
                                                    "--alpha-from", w / "optimize" / "train" / "star.json").stderr
    r = owks("retrieve", root / "data", "-c", cfg, "-w", w)
    assert r.returncode == 0 and "note: not used:" in r.stderr and "star.json" in r.stderr, r.stderr
    assert "replaced a corrupt artefact" in r.stderr and "dataset keypoints holds indices outside" in r.stderr
    assert "re-tuning 2 classes whose results are stale (snake, star)" in r.stderr  # rebuilt, not left out
    assert "optimize: 2 built" in r.stderr and "rebuilt: " in r.stderr
    r = owks("run", cfg, "-w", w)
    assert r.returncode == 0, r.stderr
    assert "optimize: 0 built, 5 reused" in r.stderr
    assert metrics(w) == metrics(root / "work")


def test_a_work_folder_of_the_old_optimize_layout_is_named_and_recomputed(tiny, tmp_path):
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    for f in (w / "optimize" / "train").iterdir():
        f.rename(w / "optimize" / f.name)  # where owks 0.1 wrote them
    r = owks("run", cfg, "-w", w)
    assert r.returncode == 0, r.stderr
    assert "optimize results of an older owks" in r.stderr and "optimize: 5 built, 0 reused" in r.stderr
    assert metrics(w) == metrics(root / "work")


def test_descriptors_that_repeat_another_are_computed_once():
    from owks_cli.stages.retrieve import _aliases

    protocols = {"owks-paper": [3.0, 7.0], "owks-global": 12.5, "owks-global-discriminative": 20.0}
    assert _aliases(12.5, protocols) == {"owks-global": "owks"}
    assert _aliases(7.0, dict(protocols, **{"owks-global": 7.0})) == {"owks-global": "wks", "owks": "wks"}
    assert _aliases(9.0, protocols) == {}


def test_retrieval_on_two_workers_equals_one_process(tiny, tmp_path):
    # The workers finish in any order: ranges, rows and the vocabulary's k-means input must not depend on it.
    import shutil

    from owks_cli import pipeline
    from owks_cli.config import load_config
    from owks_cli.stages import retrieve
    from owks_cli.stages.optimize import load_alphas

    root, cfg, _ = tiny
    out = {}
    for jobs in (1, 2):
        w = tmp_path / f"w{jobs}"
        shutil.copytree(root / "work", w)
        c = load_config(cfg, [], {"workdir": w, "jobs": jobs})
        ds = pipeline.dataset_from(c)
        alphas, _, _ = load_alphas(ds, w, c)
        (w / "retrieval" / "distances.h5").unlink()
        (w / "retrieval" / "vocabulary.h5").unlink()
        path = retrieve.build_retrieval(ds, w, c, alphas, alphas["global"], progress=False)
        with h5py.File(path) as h5:
            out[jobs] = ({n: h5[f"X/{n}"][()] for n in h5["X"]}
                         | {f"range/{n}": h5[f"range/{n}"][()] for n in h5["range"]})
    assert out[1].keys() == out[2].keys() and "X/bof-wks" not in out[1] and "bof-wks" in out[1]
    for name in out[1]:
        np.testing.assert_array_equal(out[1][name], out[2][name], err_msg=name)


def test_retrieve_without_optimization_results_tunes_the_global_alpha_first(tiny, tmp_path):
    root, cfg, _ = tiny
    r = owks("retrieve", root / "data", "-c", cfg, "-w", tmp_path)
    assert r.returncode == 0, r.stderr
    assert "tuning it on the training split" in r.stderr
    res = json.loads((tmp_path / "optimize" / "train" / "global.json").read_text())
    with h5py.File(tmp_path / "retrieval" / "distances.h5") as h5:
        info = json.loads(h5.attrs["info"])
    assert info["describe_alpha"] == res["alpha_opt"] != 7.0 and info["aliases"] == {"owks-global": "owks"}
    # The report names what it left out, and why; and what the scored shapes saw.
    r = owks("evaluate", "-c", cfg, "-w", tmp_path)
    assert r.returncode == 0, r.stderr
    report = (tmp_path / "evaluation" / "report.md").read_text()
    assert ("- `owks-global-discriminative`: no global-discriminative optimize result: run "
            "`owks optimize --global --train-split`") in report
    assert "| owks (= owks-global) | tuned on the training split |" in report
    assert "owks-paper" not in json.loads((tmp_path / "evaluation" / "metrics.json").read_text())
    assert "- `owks-paper`: no class has an optimize result" in report
    assert "no ranking can score more than" in report


def test_every_dataset_of_every_artefact_describes_itself(tiny):
    root, _, _ = tiny
    w = root / "work"
    files = sorted(w.rglob("*.h5"))
    stages = {h5py.File(f, "r").attrs["stage"] for f in files}
    assert stages == {"laplacian", "eigen", "describe", "optimize", "retrieve", "vocabulary", "fusion", "index"}
    undescribed = []
    for f in files:
        with h5py.File(f, "r") as h5:
            h5.visititems(lambda name, node: undescribed.append(f"{f.relative_to(w)}:{name}")
                          if isinstance(node, h5py.Dataset) and not node.attrs.get("description") else None)
            if f.parent.parent.name == "meshes":
                assert h5.attrs["mesh_id"] == f.parent.name
                assert h5.attrs["source"] == str(root / "data" / f"{f.parent.name}.off")
    assert not undescribed


def test_keypoint_pictures_can_be_turned_off(tiny, tmp_path):
    root, cfg, _ = tiny
    r = owks("describe", root / "data" / "star0.off", "-c", cfg, "-w", tmp_path, "--set", "keypoints.pictures=false")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "keypoints" / "star0.ply").exists() and not (tmp_path / "keypoints" / "star0.png").exists()
    r = owks("describe", root / "data" / "star0.off", "-c", cfg, "-w", tmp_path)  # now wanted: written
    assert r.returncode == 0 and (tmp_path / "keypoints" / "star0.png").stat().st_size > 1000


def test_protocols_follow_the_subset_each_alpha_was_tuned_on():
    from owks_cli.stages.evaluate import TUNED, TUNED_ALL, protocol_of

    info = {"alphas": {"global": 12.0, "cat": 9.0}, "describe_alpha": 12.0,
            "tuned_on": {"global": "all", "cat": "train"}, "fusion": {"components": ["shapedna", "owks"]}}
    assert protocol_of("owks", info) == TUNED_ALL and protocol_of("owks-multi-alpha", info) == TUNED
    assert protocol_of("owks-fused", info) == TUNED_ALL  # built on owks, whose alpha saw the test split
    info["tuned_on"]["global"] = "train"
    assert protocol_of("owks-fused", info) == TUNED


def test_optimize_bases_are_shared_through_the_cache_and_never_misread(tiny, tmp_path, monkeypatch):
    """A shape's basis is built once for all targets of a stage (W/cache/owks_basis): read back bit for bit; a stale,
    damaged or missing one is built again; a shape another process has claimed is built at the end if still
    missing; the stage removes the folder when done."""
    import shutil

    from owks_cli.config import load_config
    from owks_cli.io.store import Store
    from owks_cli.pipeline import dataset_from
    from owks_cli.stages import bases

    root, cfg_path, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work" / "meshes", w / "meshes")
    cfg = load_config(cfg_path, [f"workdir={w}"])
    ds = dataset_from(cfg)
    idx = [int(i) for i in ds.train]
    built = []
    real = bases._built
    monkeypatch.setattr(bases, "_built", lambda mesh_id, *a: built.append(mesh_id) or real(mesh_id, *a))

    first = bases.bases_for(ds, w, idx, cfg)
    assert sorted(built) == sorted(ds.ids[i] for i in idx)
    assert not list((w / "cache").rglob("*.claim"))
    built.clear()
    again = bases.bases_for(ds, w, idx, cfg)
    assert built == []
    for a, b in zip(first, again):
        for name in ("Bt", "U", "colmax", "log_E", "mass"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        assert (a.e1, a.delta, a.alpha_range) == (b.e1, b.delta, b.alpha_range)

    other = load_config(cfg_path, [f"workdir={w}", "wks.n_energies=50"])  # another energy grid: stale
    bases.bases_for(ds, w, idx, other)
    assert len(built) == len(idx)
    built.clear()
    damaged, claimed = (Store(w).basis_cache(ds.ids[i]) for i in idx[:2])
    damaged.write_bytes(b"not a basis")
    claimed.unlink()
    claimed.with_name(claimed.name + ".claim").touch()  # as if another process were building it
    out = bases.bases_for(ds, w, idx[:3], other)
    assert built == [ds.ids[idx[0]], ds.ids[idx[1]]]  # the claimed one last
    assert np.array_equal(out[1].Bt, bases.bases_for(ds, w, idx[1:2], other)[0].Bt)
    bases.clear_bases(w)
    assert not (w / "cache").exists()


def test_shared_bases_outlive_a_stage_while_another_run_uses_them(tmp_path):
    """Two runs' optimize stages on one work folder: the first to end leaves the shared bases to the other, which
    removes them at its end (removing them under it failed its target once); a stage that raises keeps them."""
    from owks_cli.io.store import Store
    from owks_cli.stages import bases

    w = tmp_path / "w"
    cached = Store(w).basis_cache("a/b")
    with bases.shared_bases(w):
        with bases.shared_bases(w):
            cached.parent.mkdir(parents=True)
            cached.write_bytes(b"basis")
        assert cached.read_bytes() == b"basis"  # the inner stage ended while the outer one still runs
    assert not (w / "cache").exists()
    with pytest.raises(KeyboardInterrupt), bases.shared_bases(w):
        cached.parent.mkdir(parents=True)
        cached.write_bytes(b"basis")
        raise KeyboardInterrupt
    assert cached.read_bytes() == b"basis"  # kept for the next run
    with bases.shared_bases(w):
        pass
    assert not (w / "cache").exists()


def test_a_work_folder_without_file_locks_keeps_the_shared_bases_and_says_so(tiny, tmp_path, monkeypatch):
    """Where flock(2) is unsupported nothing tells whether another run still reads the bases: the stage completes,
    keeps them and notes where they are; any other error of flock is not taken for that."""
    import errno
    import shutil

    from owks_cli.stages import bases

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work" / "meshes", w / "meshes")

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(bases.fcntl, "flock", no_locks)
    r = owks("optimize", root / "data", "-c", cfg, "--class", "star", "--runs", "1", "-w", w)
    assert r.returncode == 0, r.stderr
    assert "does not support file locks (No locks available)" in r.stderr and "owks_basis are kept" in r.stderr
    assert list((w / "cache" / "owks_basis").iterdir())

    def bad_descriptor(fd, op):
        raise OSError(errno.EBADF, os.strerror(errno.EBADF))

    monkeypatch.setattr(bases.fcntl, "flock", bad_descriptor)
    with pytest.raises(OSError, match="Bad file descriptor"), bases.shared_bases(w):
        pass


def test_a_class_result_replaced_by_another_class_is_tuned_again(tiny, tmp_path):
    """Issue 38, section 5: the stale result was 'not used' and the class silently took the global alpha."""
    import shutil

    root, cfg, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    for suffix in (".json", ".h5"):
        shutil.copy(w / "optimize" / "train" / f"snake{suffix}", w / "optimize" / "train" / f"star{suffix}")
    r = owks("retrieve", root / "data", "-c", cfg, "-w", w)
    assert r.returncode == 0, r.stderr
    assert "note: not used:" in r.stderr and "re-tuning 1 class whose results are stale (star)" in r.stderr
    assert "optimize: 1 built" in r.stderr
    assert owks("evaluate", "-w", w).returncode == 0
    assert metrics(w)["owks-paper"] == metrics(root / "work")["owks-paper"]


def test_evaluate_redraws_nothing_on_unchanged_inputs_and_everything_otherwise(tiny, tmp_path):
    import shutil

    root, _, _ = tiny
    w = tmp_path / "w"
    shutil.copytree(root / "work", w)
    first = owks("evaluate", "-w", w)
    assert first.returncode == 0, first.stderr
    stamp = {f.name: f.stat().st_mtime_ns for f in (w / "evaluation").iterdir()}
    again = owks("evaluate", "-w", w)
    assert again.returncode == 0 and "nothing redrawn" in again.stderr and again.stdout == first.stdout
    assert {f.name: f.stat().st_mtime_ns for f in (w / "evaluation").iterdir()} == stamp
    (w / "evaluation" / "pr_curves.png").unlink()  # a file gone: drawn again
    redo = owks("evaluate", "-w", w)
    assert "nothing redrawn" not in redo.stderr and (w / "evaluation" / "pr_curves.png").exists()
    other = owks("evaluate", "-w", w, "--set", "published=shrec11")  # another input: drawn again
    assert "nothing redrawn" not in other.stderr and "SHREC'11" in (w / "evaluation" / "report.md").read_text()


def test_pinched_and_split_shapes_are_flagged_from_their_laplacian_artefacts():
    from owks_cli.core.mesh.validate import clean_mesh
    from owks_cli.stages.evaluate import shape_flags

    from conftest import icosphere

    V, F = icosphere(2)
    Vp, Fp = perturb(V, F, "shortcuts", 2, seed=0)
    kept, split = clean_mesh("p", Vp, [Fp]), clean_mesh("p", Vp, [Fp], split_pinches=True)
    assert shape_flags({"stats": kept.stats, "repairs": kept.repairs}) == [
        "2 pinch vertices (parts touching in a point: eigenvalues near zero)"]
    assert shape_flags({"stats": split.stats, "repairs": split.repairs}) == [
        "split 2 pinch vertices (faces meeting in a single point) into 4"]
    assert shape_flags({"stats": clean_mesh("s", V, [F]).stats, "repairs": []}) == []
