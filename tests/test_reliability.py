"""Concurrent runs on one work folder, and a full disk."""

import json
import resource
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from owks_cli.demo.generator import generate_dataset
from owks_cli.io.artefacts import artefact_key, read_artefact

CMD = [sys.executable, "-c", "from owks_cli.cli import main; main()"]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("rel")
    generate_dataset(root / "data", classes=["star", "snake"], poses=4, resolution=30)
    cfg = root / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: work\njobs: 1\neigen: {k: 20}\n"
                   "mpso: {swarm_size: 4, iterations: 5, runs: 1}\nbaselines: {gps_pairs: 500}\n")
    return root, cfg


def all_artefacts_valid(folder):
    for f in folder.rglob("*.h5"):
        with h5py.File(f) as h5:
            stage = h5.attrs["stage"]
        assert artefact_key(f, stage) is not None, f


@pytest.mark.slow  # three whole runs, two at once
def test_two_concurrent_runs_on_one_workdir(small):
    root, cfg = small
    ref = subprocess.run(CMD + ["run", str(cfg), "--set", f"workdir={root / 'ref'}"], capture_output=True, text=True)
    assert ref.returncode == 0, ref.stderr
    procs = [subprocess.Popen(CMD + ["run", str(cfg), "--set", f"workdir={root / 'shared'}"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    all_artefacts_valid(root / "shared")
    load = lambda w: json.loads((w / "evaluation" / "metrics.json").read_text())  # noqa: E731
    assert load(root / "shared") == load(root / "ref")


def _limit_file_size(nbytes):
    def set_limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes then fail with EFBIG instead of killing us
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return set_limit


@pytest.mark.slow  # whole processes under a file-size limit
def test_full_disk_gives_a_clear_error_and_keeps_previous_artefacts(small):
    root, _ = small
    w = root / "disk"
    first = subprocess.run(CMD + ["eigen", str(root / "data"), "-w", str(w), "--k", "10"], capture_output=True,
                           text=True)
    assert first.returncode == 0, first.stderr
    before = {f: f.read_bytes() for f in w.rglob("eigen.h5")}
    # k = 60 eigenvectors of ~700 vertices need ~340 kB per file: more than the 150 kB allowed.
    r = subprocess.run(CMD + ["eigen", str(root / "data"), "-w", str(w), "--k", "60"], capture_output=True,
                       text=True, preexec_fn=_limit_file_size(150_000))
    assert r.returncode == 1
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr
    assert r.stderr.count("cannot write (File too large)") == 8, r.stderr
    assert {f: f.read_bytes() for f in w.rglob("eigen.h5")} == before
    assert not list(w.rglob("*.tmp"))
    for f in before:
        art = read_artefact(f, "eigen")
        assert art["evals"].shape == (10,) and np.isfinite(art["evecs"]).all()


@pytest.mark.slow  # a whole run, signalled
def test_sigterm_leaves_no_worker_running(tmp_path):
    """SIGTERM is an exit (143) that shuts the loky pool down: no worker is left for the minutes of its idle
    timeout (they are in the command's process group, which must be empty a few seconds later)."""
    import os
    import time

    generate_dataset(tmp_path / "d", poses=3, resolution=40)
    p = subprocess.Popen([*CMD, "eigen", str(tmp_path / "d"), "-w", str(tmp_path / "w"), "-j", "2"],
                         stderr=subprocess.PIPE, start_new_session=True)
    out = b""
    while b"1/24" not in out and p.poll() is None:  # the workers have started and finished a mesh
        out += p.stderr.read1(4096)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 143
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)
    pytest.fail("workers of the terminated command were still running 10 s later")
