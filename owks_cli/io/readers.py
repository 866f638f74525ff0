"""Verified reads of one mesh's artefacts, joined as the later stages use them: eigenpairs with the laplacian's
mass and mesh (:func:`load_eigen`), and a describe artefact with the signatures describe does not store
(:func:`read_described`).

Every stage that reads another stage's per-mesh artefacts reads them here, so that what a stage wrote and how it is
read back stay in one place.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import Artefact, read_artefact
from owks_cli.io.store import Store

if TYPE_CHECKING:
    from owks_cli.core.signatures.wks import Spectrum


def load_eigen(workdir: Path, mesh_id: str, mesh: bool = True) -> dict:
    """A mesh's verified eigen artefact, with its laplacian's mass (and, with ``mesh``, vertices and faces) attached."""
    store = Store(workdir)
    eig = read_artefact(store.mesh(mesh_id, "eigen"), "eigen")
    lap = read_artefact(store.mesh(mesh_id, "laplacian"), "laplacian", only=None if mesh else ("mass",))
    return joined_eigen(store.mesh(mesh_id, "eigen"), lap, eig, eig.attrs["key"])


def joined_eigen(path: Path, lap: dict, eig: dict, eig_key: str) -> dict:
    """Eigenpairs with the laplacian's ``mass``, ``V`` and ``F`` (where read), the surface's ``area`` before its
    normalisation to unit area, the eigen key and the seconds the eigenpairs took (what describe and optimize read)."""
    if eig["evecs"].shape[0] != lap["mass"].shape[0]:
        raise ArtefactError(f"{path}: {eig['evecs'].shape[0]} rows, the mesh has "
                            f"{lap['mass'].shape[0]} vertices")
    return {"evals": eig["evals"], "evecs": np.asarray(eig["evecs"]), "mass": lap["mass"],
            **{name: lap[name] for name in ("V", "F") if name in lap},
            "area": float(lap.attrs["info"]["scale"]) ** -2, "eigen_key": eig_key,
            "eigen_seconds": eig.attrs["info"].get("seconds"), "source": lap.attrs["info"]["source"]}


def timer(seconds: dict[str, float]):
    """``timed(name, compute)``: ``compute()``, its seconds recorded in ``seconds[name]``."""

    def timed(name: str, compute):
        t0 = time.perf_counter()
        value = compute()
        seconds[name] = round(time.perf_counter() - t0, 6)
        return value

    return timed


class Described(NamedTuple):
    """What :func:`read_described` returns for one mesh."""

    art: Artefact  #: the verified describe.h5
    eig: dict  #: its eigenpairs (:func:`load_eigen`)
    basis: Spectrum  #: the WKS basis at the artefact's n_energies (float64)
    signatures: dict  #: ``wks_multiscale`` (n, M) at alpha = 7 and ``hks`` (n, T), float32
    seconds: dict  #: the seconds the basis (``wks``) and each signature took


def read_described(workdir: Path, mesh_id: str) -> Described:
    """A mesh's describe artefact with what describe no longer stores: the multi-scale WKS and HKS, computed
    from the eigenpairs at the artefact's parameters.

    They take ~19 ms (WKS) and ~30 ms (HKS) at 9.5k vertices (median of 5 SHREC'11 meshes), about what reading
    their compressed (n, 100) float32 columns would take, and stored they would be 4.5 of describe.h5's 5.2 MB a
    SHREC'11 mesh. They are rounded to float32, so the descriptors built from them equal those of stored float32
    columns.
    """
    art = read_artefact(Store(workdir).mesh(mesh_id, "describe"), "describe")
    return described(art, load_eigen(workdir, mesh_id, mesh=False))


def described(art: Artefact, eig: dict) -> Described:
    """:func:`read_described` of a describe artefact and its eigenpairs held in memory (as :func:`ensure_describe`
    and :func:`~owks_cli.stages.spectral.ensure_spectral` return them, built or read back alike)."""
    # here: reading eigenpairs (the eigen and query stages) imports no signature code
    from owks_cli.core.signatures.hks import hks, hks_times
    from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum

    p = art.attrs["params"]
    seconds: dict[str, float] = {}
    timed = timer(seconds)
    evals, evecs = eig["evals"], eig["evecs"]
    basis = timed("wks", lambda: Spectrum.from_eigen(evals, evecs, eig["mass"], p["n_energies"]))
    data = {
        "wks_multiscale": timed("wks_multiscale", lambda: basis.multiscale(STANDARD_ALPHA).astype(np.float32)),
        "hks": timed("hks", lambda: hks(evals, evecs, hks_times(evals, p["hks_times"]),
                                        mass=eig["mass"]).astype(np.float32)),
    }
    return Described(art, eig, basis, data, seconds)
