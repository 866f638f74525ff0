"""Shared test meshes, built from first principles (no owks code involved)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import pytest

TOSCA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tosca_5k"


def icosphere(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere: an icosahedron loop-subdivided ``level`` times, vertices projected to radius 1.

    Vertices: 10 * 4**level + 2 (level 3: 642, level 4: 2562).
    """
    V, F = igl.icosahedron()
    V = np.asarray(V, dtype=float)
    F = np.asarray(F, dtype=np.int64)
    for _ in range(level):
        V, F = igl.loop(V, F)
        V = np.asarray(V, dtype=float)
        F = np.asarray(F, dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, F


def flat_torus_grid(nu: int, nv: int, a: float = 1.0, b: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A periodic nu x nv grid of the flat torus [0,a) x [0,b), as a 4-D embedding (isometric).

    The Clifford-type embedding (a/2pi cos, a/2pi sin, b/2pi cos, b/2pi sin) is flat, so the cotangent
    Laplacian of a right-triangle grid approximates -Delta of the flat torus, whose eigenvalues are
    4 pi^2 (i^2/a^2 + j^2/b^2). Returned V has 4 columns.
    """
    u = np.arange(nu) / nu
    v = np.arange(nv) / nv
    U, W = np.meshgrid(u, v, indexing="ij")
    ra, rb = a / (2 * np.pi), b / (2 * np.pi)
    V = np.stack(
        [ra * np.cos(2 * np.pi * U), ra * np.sin(2 * np.pi * U),
         rb * np.cos(2 * np.pi * W), rb * np.sin(2 * np.pi * W)],
        axis=-1,
    ).reshape(-1, 4)
    idx = np.arange(nu * nv).reshape(nu, nv)
    i0, j0 = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    i1, j1 = (i0 + 1) % nu, (j0 + 1) % nv
    a_, b_, c_, d_ = idx[i0, j0], idx[i1, j0], idx[i1, j1], idx[i0, j1]
    F = np.concatenate([np.stack([a_, b_, c_], -1).reshape(-1, 3), np.stack([a_, c_, d_], -1).reshape(-1, 3)])
    return V, F.astype(np.int64)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random 3x3 rotation matrix (det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def write_off(path: Path, V: np.ndarray, F: np.ndarray) -> Path:
    """Write an ASCII OFF file by hand (independent of the reader under test)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(V)} {len(F)} 0\n")
        for v in V:
            fh.write(" ".join(repr(float(x)) for x in v[:3]) + "\n")
        for f in F:
            fh.write(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n")
    return path


@pytest.fixture(scope="session")
def sphere3():
    return icosphere(3)


@pytest.fixture(scope="session")
def sphere4():
    return icosphere(4)


def tosca_files() -> list[Path]:
    return sorted(TOSCA.glob("*.off")) if TOSCA.is_dir() else []


needs_tosca = pytest.mark.skipif(not tosca_files(), reason="../shared/data/tosca_5k not present")


@dataclass
class Ran:
    """What a command run printed and returned (like subprocess.CompletedProcess)."""

    returncode: int
    stdout: str
    stderr: str


def run_owks(*args, cwd=None) -> Ran:
    """The ``owks`` command line in this process: ``main()`` with its argv, output captured, exit status kept.

    Faster than a subprocess (no interpreter start, loky workers reused); the tests that need a real process
    (the installed console script, SIGKILL, concurrency, full disk, hangs) start one themselves.
    """
    import contextlib
    import io
    import os
    import sys

    from owks_cli.cli import main

    out, err = io.StringIO(), io.StringIO()
    argv, here = sys.argv, os.getcwd()
    sys.argv = ["owks", *map(str, args)]
    code = 0
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
        os.chdir(here)
    return Ran(code, out.getvalue(), err.getvalue())
