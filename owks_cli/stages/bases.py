"""The optimize stage's OWKS bases (docs/method.md §4): each shape's built once a stage and shared by its targets.

On SHREC'11 three targets read every training shape (``global``, ``global-discriminative`` and, between them, the
30 classes): 900 bases of ~60 ms each (reading eigen.h5, phi^2, the rank search), against ~1.3 ms to read a stored
one. The first target to need a shape's basis builds it and leaves it in ``W/cache/owks_basis/<id>.npz`` for the
others, keyed by the eigen artefact's key and the basis parameters; while one process builds a basis (a claim file
beside it), the others go on with their other shapes and come back for it at the end (building it themselves if it
is still missing: a claim left by a killed process only delays the shape). :func:`shared_bases` removes the folder
when the stage ends, so it costs no disk beyond the stage (SHREC'11: 0.59 MB a basis on 40 training shapes, ~0.2 GB
for the 300), unless another run's optimize stage on the same work folder still uses it: that run removes it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import shutil
import zipfile
from pathlib import Path
from typing import Iterator

import numpy as np

from owks_cli import __version__
from owks_cli.config import Config
from owks_cli.core.signatures import owks_basis
from owks_cli.core.signatures.owks_basis import OwksBasis
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.io.artefacts import artefact_key
from owks_cli.io.atomic import replacing
from owks_cli.io.dataset import Dataset
from owks_cli.io.keys import canonical_json
from owks_cli.io.readers import load_eigen
from owks_cli.io.store import Store

_ARRAYS = ("Bt", "U", "colmax", "log_E")
# flock(2)'s errors where the file system has no locks (some network and FUSE file systems).
_NO_FLOCK = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL, errno.ENOSYS}


def basis_span(cfg: Config) -> tuple[float, float]:
    """The alphas a basis is fitted to: the search range of alpha and the default alpha (the summary's fitness)."""
    lo, hi = (float(b) for b in cfg.mpso.bounds)
    return min(lo, STANDARD_ALPHA), max(hi, STANDARD_ALPHA)


def basis_key(eigen_key: str, cfg: Config) -> str:
    """Content key of a shape's basis: its eigen artefact, the fit's parameters and the code's version."""
    params = {"span": basis_span(cfg), "n_energies": cfg.wks.n_energies, "phi2": "float32",
              "bound": owks_basis.PROJECTION_BOUND, "grid": owks_basis.GRID, "margin": owks_basis.RANK_MARGIN,
              "owks": __version__}
    return hashlib.sha256(canonical_json({"basis": params, "eigen": eigen_key}).encode()).hexdigest()


def bases_for(ds: Dataset, workdir: Path, idx: list[int], cfg: Config) -> list[OwksBasis]:
    """The OWKS bases of the shapes ``idx`` (module docstring), one eigen artefact read at a time.

    One float64 artefact and its float32 phi^2 at a time: SHREC'11's 300 training shapes would otherwise need 6.6 GB
    of artefacts (3.4 GB of phi^2); their rank-r bases take ~0.5 GB.
    """
    store = Store(workdir)
    where = {i: (store.basis_cache(ds.ids[i]), _key(store, ds.ids[i], cfg)) for i in idx}
    out: dict[int, OwksBasis] = {}
    later = []
    for i in idx:
        path, key = where[i]
        found = _read(path, key)
        if found is not None:
            out[i] = found
        elif _claim(path):
            try:
                out[i] = _built(ds.ids[i], workdir, cfg, path, key)
            finally:
                _claim_file(path).unlink(missing_ok=True)
        else:
            later.append(i)
    for i in later:  # claimed by another process: built by now, or built here
        path, key = where[i]
        found = _read(path, key)
        out[i] = found if found is not None else _built(ds.ids[i], workdir, cfg, path, key)
    return [out[i] for i in idx]


@contextlib.contextmanager
def shared_bases(workdir: Path) -> Iterator[str | None]:
    """An optimize stage's use of the shared bases: when its block completes, they are removed (:func:`clear_bases`)
    unless another process's block is still running on the same work folder; a block that raises keeps them for the
    next run to reuse.

    Each block holds a shared ``flock`` on the work folder itself (no lock file to clean up); the removal needs the
    exclusive lock, tried without waiting: else the first run to end could remove the folder while the other is
    writing a basis into it, which fails that target (the test of two concurrent runs can show it). On a file
    system without ``flock`` nothing tells whether another run uses them, so they are kept: the block gets a note
    saying so (else None).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    fd = os.open(workdir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH)
        except OSError as exc:
            if exc.errno not in _NO_FLOCK:
                raise
            yield (f"{workdir} does not support file locks ({os.strerror(exc.errno)}): the shared OWKS bases in "
                   f"{Store(workdir).basis_cache_folder()} are kept; remove them when no run uses the folder")
            return
        yield None
        # Not atomic after the shared lock (flock(2)): a run starting meanwhile either waits for the removal or, if
        # it got its shared lock first, keeps the bases and removes them at its own end.
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return  # another run's stage is still reading them: it removes them
        clear_bases(workdir)
    finally:
        os.close(fd)


def clear_bases(workdir: Path) -> None:
    """Remove the stage's shared bases (``W/cache/owks_basis``, and ``W/cache`` if that leaves it empty), if any;
    under :func:`shared_bases`' exclusive lock when other runs may use the work folder."""
    folder = Store(workdir).basis_cache_folder()
    if folder.is_dir():
        shutil.rmtree(folder)
    if folder.parent.is_dir() and not any(folder.parent.iterdir()):  # W/cache, when nothing else is cached
        folder.parent.rmdir()


def _key(store: Store, mesh_id: str, cfg: Config) -> str:
    return basis_key(artefact_key(store.mesh(mesh_id, "eigen"), "eigen") or "missing", cfg)


def _built(mesh_id: str, workdir: Path, cfg: Config, path: Path, key: str) -> OwksBasis:
    e = load_eigen(workdir, mesh_id, mesh=False)
    spectrum = Spectrum.from_eigen(e["evals"], e["evecs"], e["mass"], cfg.wks.n_energies, np.float32)
    basis = OwksBasis.from_spectrum(spectrum, basis_span(cfg))
    with replacing(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, key=np.array(key), scalars=np.array([basis.e1, basis.delta, *basis.alpha_range]),
                 mass=np.empty(0) if basis.mass is None else basis.mass, has_mass=np.array(basis.mass is not None),
                 **{name: getattr(basis, name) for name in _ARRAYS})
    return basis


def _read(path: Path, key: str) -> OwksBasis | None:
    """The basis stored at ``path`` under ``key``; None when there is none, or another key, or a damaged file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            Bt, U, colmax, log_E = (z[name] for name in _ARRAYS)
            e1, delta, lo, hi = (float(x) for x in z["scalars"])
            mass = z["mass"] if bool(z["has_mass"]) else None
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    r, n = Bt.shape if Bt.ndim == 2 else (-1, -1)
    K = colmax.size
    if U.shape != (K, r) or log_E.shape != (K,) or (mass is not None and mass.shape != (n,)):
        return None
    return OwksBasis(Bt, U, colmax, log_E, e1, delta, (lo, hi), mass)


def _claim_file(path: Path) -> Path:
    return path.with_name(path.name + ".claim")


def _claim(path: Path) -> bool:
    """Whether this process may build the basis at ``path`` (no other has claimed it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.close(os.open(_claim_file(path), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True
