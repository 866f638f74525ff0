"""The laplacian and eigen stages of one mesh: ``W/meshes/<id>/laplacian.h5`` and ``eigen.h5``."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from owks_cli.config import Config
from owks_cli.errors import MeshError
from owks_cli.io.artefacts import artefact_info, artefact_key
from owks_cli.io.keys import make_key
from owks_cli.io.mesh_io import read_mesh, read_regular
from owks_cli.io.readers import joined_eigen
from owks_cli.io.store import Store
from owks_cli.stages.common import Outcome, ensure, guarded


def laplacian_params(cfg: Config) -> dict:
    """What the laplacian artefact depends on (the vertex limit is a guard, not part of the result). The operator
    and the mesh repairs enter only when they are not the defaults, so that the keys of every default artefact
    stay what they were before there was a choice (a collection's eigenpairs are its most expensive artefacts)."""
    op, small = cfg.laplacian.operator, cfg.mesh.min_component_area
    return ({"mass": cfg.laplacian.mass} if op == "cotangent" else {"operator": op}) | (
        {"min_component_area": small} if small > 0 else {}) | ({"split_pinches": True} if cfg.mesh.split_pinches
                                                                else {})


def eigen_params(cfg: Config) -> dict:
    return cfg.view("eigen")


def laplacian_key(digest: str, cfg: Config) -> str:
    """Key of a laplacian artefact from the sha256 of the mesh file's bytes."""
    return make_key("laplacian", laplacian_params(cfg), inputs=[digest])


def eigen_key(lap_key: str, cfg: Config) -> str:
    return make_key("eigen", eigen_params(cfg), parents=[lap_key])


def build_laplacian(mesh_path: Path, raw: bytes, digest: str, cfg: Config) -> tuple[dict, dict]:
    """Parse (``raw``: the file's bytes), validate, normalise to unit area and assemble one mesh's operator."""
    # here, as the solvers in build(): a command whose artefacts are fresh starts without igl and scipy
    from owks_cli.core.mesh.laplacian import laplacian, normalize_unit_area
    from owks_cli.core.mesh.validate import clean_mesh

    t0 = time.perf_counter()
    V, polygons = read_mesh(mesh_path, max_vertices=cfg.mesh.max_vertices, raw=raw)
    mesh = clean_mesh(mesh_path, V, polygons, min_component_area=cfg.mesh.min_component_area,
                      split_pinches=cfg.mesh.split_pinches)
    t1 = time.perf_counter()
    Vn, centroid, scale = normalize_unit_area(mesh.V, mesh.F)
    L, mass = laplacian(Vn, mesh.F, cfg.laplacian.operator, cfg.laplacian.mass)
    info = {
        "source": str(mesh_path),
        "source_sha256": digest,
        "repairs": mesh.repairs,
        "warnings": mesh.warnings,
        "stats": mesh.stats,
        "centroid": centroid.tolist(),
        "scale": scale,
        "read_seconds": round(t1 - t0, 6),
        "assemble_seconds": round(time.perf_counter() - t1, 6),
    }
    # int32 triangles: half the bytes, and no mesh owks reads has 2^31 vertices (read_mesh's limit is far below).
    return {"V": Vn, "F": mesh.F.astype(np.int32), "stiffness": L, "mass": mass}, info


def ensure_spectral(mesh_id: str, mesh_path: Path, workdir: Path, cfg: Config, outcomes: list[Outcome],
                    upto: str = "eigen") -> dict | None:
    """Bring laplacian.h5 (and, with ``upto="eigen"``, eigen.h5) of one mesh up to date.

    Returns what :func:`load_eigen` returns (None with ``upto="laplacian"``), without reading anything twice.
    """
    store = Store(workdir)
    # One read serves key and parse; read_regular refuses FIFOs and devices, which a plain open would block on.
    raw = read_regular(mesh_path)
    digest = hashlib.sha256(raw).hexdigest()
    lap_key = laplacian_key(digest, cfg)
    key = eigen_key(lap_key, cfg)
    lap_path, eig_path = store.mesh(mesh_id, "laplacian"), store.mesh(mesh_id, "eigen")

    def laplacian(out: list[Outcome], only: tuple[str, ...] | None = None) -> dict:
        return ensure(lap_path, "laplacian", lap_key, lambda: build_laplacian(mesh_path, raw, digest, cfg),
                      laplacian_params(cfg), out, mesh_id, mesh_path, only=only)

    # Fresh eigenpairs need no stiffness: the laplacian is then read without it (5.0 instead of 11.6 ms at 9.5k).
    fresh = upto == "eigen" and artefact_key(eig_path, "eigen") == key
    reported = len(outcomes)  # where the laplacian's outcome goes
    lap = laplacian(outcomes, ("V", "F", "mass") if fresh else None)
    _check_limit(mesh_path, lap.attrs["info"], cfg)
    if upto == "laplacian":
        return None

    def build() -> tuple[dict, dict]:
        # here: a command whose eigenpairs are fresh starts without the solvers and numba
        from owks_cli.core.spectral.checks import float32_orthogonality_bound
        from owks_cli.core.spectral.eigen import eigenpairs

        p = eigen_params(cfg)
        n = lap["mass"].shape[0]
        if "stiffness" in lap:
            L = lap["stiffness"]
        else:  # the eigenpairs looked fresh but did not read back whole: the whole laplacian, verified (or rebuilt)
            again: list[Outcome] = []
            L = laplacian(again)["stiffness"]
            if again[0].status != "reused":
                outcomes[reported] = again[0]
        res = eigenpairs(L, lap["mass"], k=p["k"], solver=p["solver"], seed=p["seed"], tol=p["tol"])
        info = {"solver": res.solver, "residual": res.residual, "orthogonality": res.orthogonality,
                "k_requested": p["k"], "k": int(res.evals.size), "n_vertices": int(n)}
        info["warnings"] = []
        if res.evals.size < p["k"]:
            info["warnings"].append(f"k clamped to {res.evals.size} (mesh has {n} vertices)")
        if res.solver.startswith("reference ("):
            info["warnings"].append(f"eigen solver: {res.solver}")
        # Stored in float32 (half the disk): the residuals above are of the float64 pairs; the rounding (relative
        # 6e-8 per entry) is far below every descriptor's resolution, and the swarm already works in float32.
        # The build returns what a reuse reads back, so a fresh and a resumed run describe the same numbers.
        evecs = res.evecs.astype(np.float32)
        info["stored"] = "float32"
        # A bound, not a measurement: measuring (a Gram matrix of the rounded values) costs ~30 ms a SHREC'11 mesh.
        info["float32_orthogonality_bound"] = float32_orthogonality_bound(res.orthogonality, n)
        return {"evals": res.evals, "evecs": evecs}, info

    # Eigenvectors of another vertex count than the laplacian's (a damaged file with a valid header) are rebuilt.
    eig = ensure(eig_path, "eigen", key, build, eigen_params(cfg), outcomes, mesh_id, mesh_path,
                 check=lambda found: joined_eigen(eig_path, lap, found, key))
    return joined_eigen(eig_path, lap, eig, key)


def fresh_by_keys(mesh_id: str, mesh_path: Path, workdir: Path, cfg: Config, upto: str = "eigen") -> bool:
    """Whether one mesh's laplacian (and with ``upto="eigen"`` eigen) artefacts are fresh by their keys alone.

    Reads the mesh file (its sha256 is in the keys) and the artefacts' attributes, no array: the per-mesh commands
    recognise a fresh mesh at this cost, and the stages that read the arrays verify them as they read them
    (:func:`~owks_cli.stages.common.ensure` rebuilds a corrupt one there).
    """
    store = Store(workdir)
    lap_key = laplacian_key(hashlib.sha256(read_regular(mesh_path)).hexdigest(), cfg)
    lap_path = store.mesh(mesh_id, "laplacian")
    if artefact_key(lap_path, "laplacian") != lap_key:
        return False
    _check_limit(mesh_path, artefact_info(lap_path, "laplacian") or {}, cfg)
    return upto == "laplacian" or artefact_key(store.mesh(mesh_id, "eigen"), "eigen") == eigen_key(lap_key, cfg)


def _check_limit(mesh_path: Path, info: dict, cfg: Config) -> None:
    """Refuse a cached mesh above ``mesh.max_vertices`` (the limit is a guard, not in the key: lowered after the
    artefacts were built, it still holds)."""
    n = info.get("stats", {}).get("n_vertices", 0)
    if n > cfg.mesh.max_vertices:
        raise MeshError(mesh_path, f"{n} vertices, more than mesh.max_vertices = {cfg.mesh.max_vertices}")


def spectral_task(mesh_id: str, mesh_path: str, workdir: str, cfg: Config, upto: str = "eigen",
                  by_keys: bool = False) -> list[Outcome]:
    """Picklable per-mesh entry point for the batch runner. ``by_keys``: fresh artefacts are recognised by their keys
    (:func:`fresh_by_keys`), for the per-mesh commands; the stages before one that reads the eigenpairs of every
    mesh without rebuilding them (the optimizer's bases) verify them whole."""
    def work(out: list[Outcome]) -> None:
        if by_keys and fresh_by_keys(mesh_id, Path(mesh_path), Path(workdir), cfg, upto):
            out += [Outcome(mesh_id, stage, "reused") for stage in ("laplacian", "eigen")[:2 if upto == "eigen" else 1]]
        else:
            ensure_spectral(mesh_id, Path(mesh_path), Path(workdir), cfg, out, upto)

    return guarded(upto, mesh_id, mesh_path, work)
