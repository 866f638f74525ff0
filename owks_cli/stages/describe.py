"""The describe stage of one mesh: ``W/meshes/<id>/describe.h5``.

Holds what every retrieval descriptor is built from: the eigenvalues (ShapeDNA), the surface area before the
normalisation to unit area (an isometry invariant, the shape's size), and the per-vertex signatures
OWKS at the alpha used, WKS at alpha = 7 (first energy and all M energies), HKS, SI-HKS, the GPS pair
distances, and the OWKS keypoints.
Histograms depend on the collection (their bin ranges are shared), so the retrieve stage builds them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from owks_cli.config import Config
from owks_cli.core.signatures.gps import gps_embedding, gps_pair_distances
from owks_cli.core.signatures.hks import hks, hks_times, sihks
from owks_cli.core.signatures.keypoints import local_maxima
from owks_cli.core.signatures.wks import STANDARD_ALPHA, Spectrum
from owks_cli.io.artefacts import make_key
from owks_cli.io.store import Store
from owks_cli.stages.common import Outcome, ensure


def describe_params(cfg: Config, alpha: float) -> dict:
    b = cfg.baselines
    return {"alpha": float(alpha), "n_energies": cfg.wks.n_energies, "hks_times": b.hks_times,
            "sihks_frequencies": b.sihks_frequencies, "gps_components": b.gps_components,
            "gps_pairs": b.gps_pairs, "seed": b.seed}


def signatures(eig: dict, p: dict) -> tuple[dict, dict]:
    """Every per-vertex signature of one shape from its eigenpairs (see the module docstring); the info holds
    the seconds each took (``signature_seconds``, for the report's cost column)."""
    evals, evecs, mass = eig["evals"], eig["evecs"], eig["mass"]
    seconds: dict[str, float] = {}

    def timed(name: str, compute):
        t0 = time.perf_counter()
        value = compute()
        seconds[name] = round(time.perf_counter() - t0, 6)
        return value

    basis = timed("wks", lambda: Spectrum.from_eigen(evals, evecs, mass, p["n_energies"]))
    first = timed("owks", lambda: basis.owks(np.array([p["alpha"], STANDARD_ALPHA])))
    owks = first[:, 0]
    data = {
        "evals": np.asarray(evals, dtype=float),
        "area": np.float64(eig["area"]),
        "owks": owks,
        "keypoints": timed("keypoints", lambda: local_maxima(owks, eig["F"])),
        "wks7": first[:, 1],
        "wks_multiscale": timed("wks_multiscale", lambda: basis.multiscale(STANDARD_ALPHA).astype(np.float32)),
        "hks": timed("hks", lambda: hks(evals, evecs, hks_times(evals, p["hks_times"])).astype(np.float32)),
        "sihks": timed("sihks", lambda: sihks(evals, evecs, n_freqs=p["sihks_frequencies"]).astype(np.float32)),
        "gps_distances": timed("gps", lambda: gps_pair_distances(gps_embedding(evals, evecs, p["gps_components"]),
                                                                 mass, p["gps_pairs"], seed=p["seed"])
                               .astype(np.float32)),
        "mass": mass,
    }
    info = {"alpha": p["alpha"], "sigma": float(basis.sigma(p["alpha"])[0]), "delta": basis.delta, "e1": basis.e1,
            "energies": [float(basis.energies[0]), float(basis.energies[-1])],
            "n_keypoints": int(data["keypoints"].size), "signature_seconds": seconds,
            "eigen_seconds": eig.get("eigen_seconds")}
    return data, info


def ensure_describe(mesh_id: str, eig: dict, workdir: Path, cfg: Config, alpha: float,
                    outcomes: list[Outcome]) -> None:
    """Bring describe.h5 of one mesh up to date from its eigenpairs (see :func:`joined_eigen`)."""
    p = describe_params(cfg, alpha)
    key = make_key("describe", p, parents=[eig["eigen_key"]])
    ensure(Store(workdir).mesh(mesh_id, "describe"), "describe", key, lambda: signatures(eig, p), p,
           outcomes, mesh_id, eig["source"])
