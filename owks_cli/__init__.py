"""owks: optimized wave kernel signature pipeline for deformable 3D shape retrieval.

The Python API (imported on first use, so that ``import owks_cli`` and the command line start quickly):

- ``open_collection(W)`` -> :class:`~owks_cli.api.Collection`: ``.query(path or (V, F), descriptor, top)``;
- array functions: ``cotangent_laplacian``, ``normalize_unit_area``, ``eigenpairs``, ``Spectrum`` (WKS / OWKS),
  ``hks``, ``sihks``, ``gps_embedding``, ``shape_dna``, ``pairwise_distances``, ``cross_distances``,
  ``retrieval_metrics``, ``per_query_metrics``, ``pr_curve``, ``read_mesh``.
"""

__version__ = "0.7.0"

_EXPORTS = {
    "open_collection": "owks_cli.api", "Collection": "owks_cli.api", "QueryResult": "owks_cli.api",
    "cotangent_laplacian": "owks_cli.core.mesh.laplacian", "normalize_unit_area": "owks_cli.core.mesh.laplacian",
    "eigenpairs": "owks_cli.core.spectral.eigen", "Spectrum": "owks_cli.core.signatures.wks",
    "hks": "owks_cli.core.signatures.hks", "sihks": "owks_cli.core.signatures.hks",
    "gps_embedding": "owks_cli.core.signatures.gps", "shape_dna": "owks_cli.core.signatures.shapedna",
    "pairwise_distances": "owks_cli.core.retrieval.distances", "cross_distances": "owks_cli.core.retrieval.distances",
    "retrieval_metrics": "owks_cli.core.retrieval.metrics", "per_query_metrics": "owks_cli.core.retrieval.metrics",
    "pr_curve": "owks_cli.core.retrieval.metrics", "read_mesh": "owks_cli.io.mesh_io",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'owks_cli' has no attribute {name!r}")
