"""The benchmark scripts still run (their smoke modes, seconds): `make bench` is not part of the tests, and a
change of a stage's inputs once broke bench.py's stage table unseen. Nothing here is timed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("script, expect", [
    ("bench.py", ["## histograms of rows", "## one MPSO class budget", "lockstep"]),
    ("bench_eigen.py", ["t_fast", "quick"]),
    # The two that run whole owks processes take most of the smoke runs' time: make test-all runs them.
    pytest.param("bench_query.py", ["in-process  whole process", "ranking alone", "owks-fused"],
                 marks=pytest.mark.slow),
    pytest.param("bench_process.py", ["owks cold  owks no-op  in-process  first solve  igl+eigsh",
                                          "first / in-process", "owks --version"],
                 marks=pytest.mark.slow),
    pytest.param("bench_robust.py", ["| noise | 1 |", "(b) Perturbed collections", "| clean | 0 |"],
                 marks=pytest.mark.slow),
])
def test_benchmark_smoke_run(script, expect, tmp_path):
    # In a scratch folder: a benchmark's relative outputs (bench_robust's runs/robust) never land in the checkout.
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--quick"], capture_output=True,
                         text=True, timeout=600, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    for text in expect:
        assert text in out.stdout, out.stdout[-2000:]
