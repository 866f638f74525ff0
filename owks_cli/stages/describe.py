"""The describe stage of one mesh: ``W/meshes/<id>/describe.h5``.

Holds what the retrieval descriptors are built from: the eigenvalues (ShapeDNA), the surface area before the
normalisation to unit area (an isometry invariant, the shape's size), and the per-vertex signatures
OWKS at the alpha used, WKS at alpha = 7 (first energy), SI-HKS, the GPS pair distances, and the OWKS
keypoints. The multi-scale WKS and HKS are not stored: :func:`owks_cli.io.readers.read_described` computes them from
the eigenpairs
where they are needed.
Histograms depend on the collection (their bin ranges are shared), so the retrieve stage builds them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from owks_cli.config import Config
from owks_cli.core.signatures.gps import gps_embedding, gps_pair_distances
from owks_cli.core.signatures.hks import sihks
from owks_cli.core.signatures.keypoints import local_maxima
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.io.artefacts import Artefact
from owks_cli.io.keys import make_key
from owks_cli.io.readers import timer
from owks_cli.io.store import Store
from owks_cli.stages.common import Outcome, ensure


def describe_params(cfg: Config, alpha: float) -> dict:
    b = cfg.baselines
    return {"alpha": float(alpha), "n_energies": cfg.wks.n_energies, "hks_times": b.hks_times,
            "sihks_frequencies": b.sihks_frequencies, "gps_components": b.gps_components,
            "gps_pairs": b.gps_pairs, "seed": b.seed}


def signatures(eig: dict, p: dict) -> tuple[dict, dict]:
    """The stored per-vertex signatures of one shape from its eigenpairs (see the module docstring); the info
    holds the seconds each took (``signature_seconds``, for the report's cost column)."""
    evals, evecs, mass = eig["evals"], eig["evecs"], eig["mass"]
    seconds: dict[str, float] = {}
    timed = timer(seconds)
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
    """Bring describe.h5 of one mesh up to date from its eigenpairs (see :func:`owks_cli.io.readers.joined_eigen`);
    returns it."""
    p = describe_params(cfg, alpha)
    key = describe_key(cfg, alpha, eig["eigen_key"])
    return ensure(Store(workdir).mesh(mesh_id, "describe"), "describe", key, lambda: signatures(eig, p), p,
                  outcomes, mesh_id, eig["source"])
