"""The describe stage of one mesh: ``W/meshes/<id>/describe.h5``.

Holds what the retrieval descriptors are built from: the eigenvalues (ShapeDNA), the surface area before the
normalisation to unit area (an isometry invariant, the shape's size), and the per-vertex signatures
OWKS at the alpha used, WKS at alpha = 7 (first energy), SI-HKS, the GPS pair distances, and the OWKS
keypoints. The multi-scale WKS and HKS are not stored: :func:`read_described` computes them from the eigenpairs
where they are needed.
Histograms depend on the collection (their bin ranges are shared), so the retrieve stage builds them.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from owks_cli.config import Config
from owks_cli.core.signatures.gps import gps_embedding, gps_pair_distances
from owks_cli.core.signatures.hks import hks, hks_times, sihks
from owks_cli.core.signatures.keypoints import local_maxima
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.io.artefacts import Artefact, make_key, read_artefact
from owks_cli.io.store import Store
from owks_cli.stages.common import Outcome, ensure, load_eigen


def describe_params(cfg: Config, alpha: float) -> dict:
    b = cfg.baselines
    return {"alpha": float(alpha), "n_energies": cfg.wks.n_energies, "hks_times": b.hks_times,
            "sihks_frequencies": b.sihks_frequencies, "gps_components": b.gps_components,
            "gps_pairs": b.gps_pairs, "seed": b.seed}


def _timer(seconds: dict[str, float]):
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
    p = art.attrs["params"]
    seconds: dict[str, float] = {}
    timed = _timer(seconds)
    evals, evecs = eig["evals"], eig["evecs"]
    basis = timed("wks", lambda: Spectrum.from_eigen(evals, evecs, eig["mass"], p["n_energies"]))
    data = {
        "wks_multiscale": timed("wks_multiscale", lambda: basis.multiscale(STANDARD_ALPHA).astype(np.float32)),
        "hks": timed("hks", lambda: hks(evals, evecs, hks_times(evals, p["hks_times"])).astype(np.float32)),
    }
    return Described(art, eig, basis, data, seconds)


def signatures(eig: dict, p: dict) -> tuple[dict, dict]:
    """The stored per-vertex signatures of one shape from its eigenpairs (see the module docstring); the info
    holds the seconds each took (``signature_seconds``, for the report's cost column)."""
    evals, evecs, mass = eig["evals"], eig["evecs"], eig["mass"]
    seconds: dict[str, float] = {}
    timed = _timer(seconds)
    basis = timed("wks", lambda: Spectrum.from_eigen(evals, evecs, mass, p["n_energies"]))
    first = timed("owks", lambda: basis.owks(np.array([p["alpha"], STANDARD_ALPHA])))
    owks = first[:, 0]
    data = {
        "evals": np.asarray(evals, dtype=float),
        "area": np.float64(eig["area"]),
        "owks": owks,
        "keypoints": timed("keypoints", lambda: local_maxima(owks, eig["F"])),
        "wks7": first[:, 1],
        "sihks": timed("sihks", lambda: sihks(evals, evecs, n_freqs=p["sihks_frequencies"]).astype(np.float32)),
        "gps_distances": timed("gps", lambda: gps_pair_distances(gps_embedding(evals, evecs, p["gps_components"]),
                                                                 mass, p["gps_pairs"], seed=p["seed"])
                               .astype(np.float32)),
    }
    info = {"alpha": p["alpha"], "sigma": float(basis.sigma(p["alpha"])[0]), "delta": basis.delta, "e1": basis.e1,
            "energies": [float(basis.energies[0]), float(basis.energies[-1])],
            "n_keypoints": int(data["keypoints"].size), "signature_seconds": seconds,
            "eigen_seconds": eig.get("eigen_seconds")}
    return data, info


def describe_key(cfg: Config, alpha: float, eigen_key: str) -> str:
    """Content key of a describe artefact at ``alpha`` from the eigenpairs of key ``eigen_key``."""
    return make_key("describe", describe_params(cfg, alpha), parents=[eigen_key])


def ensure_describe(mesh_id: str, eig: dict, workdir: Path, cfg: Config, alpha: float,
                    outcomes: list[Outcome]) -> Artefact:
    """Bring describe.h5 of one mesh up to date from its eigenpairs (see :func:`joined_eigen`); returns it."""
    p = describe_params(cfg, alpha)
    key = describe_key(cfg, alpha, eig["eigen_key"])
    return ensure(Store(workdir).mesh(mesh_id, "describe"), "describe", key, lambda: signatures(eig, p), p,
                  outcomes, mesh_id, eig["source"])
