"""The work folder's layout: every file name owks writes under ``W``, in one place.

::

    W/meshes/<id>/laplacian.h5 | eigen.h5 | describe.h5     per-mesh artefacts
    W/optimize/<subset>/<target>.h5 | .json                   MPSO results; subset "train" or "all"
    W/optimize/<subset>/summary.md, mpso_<target>.png         Table 3 and traces of an optimize command
    W/retrieval/distances.h5, query_<id>.tsv                   descriptors, distances, ranked lists
    W/retrieval/vocabulary.h5, fusion.h5                       bag-of-features words, fusion weights and traces
    W/collection.json                                          the collection W belongs to (ids, contents, labels)
    W/index.h5                                                 the frozen index that places new shapes
    W/queries/meshes/<key>/*.h5, W/queries/<key>.*            a query's own artefacts, results and picture
                                                               (owks prune removes the artefacts, LRU first)
    W/queries/added/<key><suffix>                              a copy of each mesh ``owks add`` appended
    W/OWKS-WORKDIR                                             marks W as a work folder (never read as data)
    W/evaluation/<name>                                        metrics, figures, report.md
    W/keypoints/<id>.ply | .png                                keypoint exports
    W/cache/owks_basis/<id>.npz                                OWKS bases shared by the targets of one optimize stage
                                                               (removed when it ends)

Results of the training split (what ``owks run`` tunes) and of all shapes (``owks optimize`` without
``--train-split``) live side by side, so neither replaces the other. Every path goes through
:func:`~owks_cli.io.safe_names.inside`: none can leave ``W``.
"""

from __future__ import annotations

import os
from pathlib import Path

from owks_cli.io.safe_names import inside

MESH_STAGES = ("laplacian", "eigen", "describe")
#: The file that marks a work folder; mesh discovery never descends into a folder holding it.
MARKER = "OWKS-WORKDIR"
SUBSETS = ("train", "all")


class Store:
    """Paths of the artefacts and reports under one work folder."""

    def __init__(self, workdir: str | os.PathLike):
        self.root = Path(workdir)

    def mesh_folder(self, mesh_id: str) -> Path:
        return inside(self.root, "meshes", *mesh_id.split("/"))

    def mesh(self, mesh_id: str, stage: str) -> Path:
        """``W/meshes/<id>/<stage>.h5`` for stage laplacian, eigen or describe."""
        if stage not in MESH_STAGES:
            raise ValueError(f"stage: expected one of {', '.join(MESH_STAGES)}, got {stage!r}")
        return self.mesh_folder(mesh_id) / f"{stage}.h5"

    def basis_cache_folder(self) -> Path:
        return inside(self.root, "cache", "owks_basis")

    def basis_cache(self, mesh_id: str) -> Path:
        """``W/cache/owks_basis/<id>.npz``: a shape's OWKS basis while an optimize stage runs."""
        *folder, name = mesh_id.split("/")
        return inside(self.basis_cache_folder(), *folder, f"{name}.npz")

    def optimize_folder(self, subset: str) -> Path:
        if subset not in SUBSETS:
            raise ValueError(f"subset: expected one of {', '.join(SUBSETS)}, got {subset!r}")
        return inside(self.root, "optimize", subset)

    def optimize(self, target: str, subset: str) -> tuple[Path, Path]:
        """The ``.h5`` trace and ``.json`` summary of ``target`` tuned on ``subset``."""
        folder = self.optimize_folder(subset)
        return inside(folder, f"{target}.h5"), inside(folder, f"{target}.json")

    def legacy_optimize_results(self) -> list[Path]:
        """Results written by owks before 0.2 directly in ``W/optimize``: not read (their split is unknown)."""
        folder = self.root / "optimize"
        return sorted(folder.glob("*.json")) if folder.is_dir() else []

    def retrieval(self) -> Path:
        return inside(self.root, "retrieval", "distances.h5")

    def vocabulary(self) -> Path:
        return inside(self.root, "retrieval", "vocabulary.h5")

    def fusion(self) -> Path:
        return inside(self.root, "retrieval", "fusion.h5")

    def query(self, mesh_id: str) -> Path:
        return inside(self.root, "retrieval", f"query_{mesh_id.replace('/', '_')}.tsv")

    def collection(self) -> Path:
        return inside(self.root, "collection.json")

    def marker(self) -> Path:
        return inside(self.root, MARKER)

    def index(self) -> Path:
        return inside(self.root, "index.h5")

    def queries(self) -> Path:
        """``W/queries``: a work folder of its own for the queries' per-mesh artefacts (``meshes/<key>/``)."""
        return inside(self.root, "queries")

    def augment(self) -> Path:
        """``W/augment``: the perturbed copies of the training shapes (``robustness.augment``) and, as a work folder
        of its own, their per-mesh artefacts (``meshes/<key>/``)."""
        return inside(self.root, "augment")

    def query_result(self, key: str, suffix: str) -> Path:
        return inside(self.root, "queries", f"{key}{suffix}")

    def added_mesh(self, key: str, suffix: str) -> Path:
        return inside(self.root, "queries", "added", f"{key}{suffix}")

    def evaluation(self, name: str = "") -> Path:
        return inside(self.root, "evaluation", name) if name else inside(self.root, "evaluation")

    def keypoints(self, mesh_id: str, suffix: str) -> Path:
        *folder, name = mesh_id.split("/")
        return inside(self.root, "keypoints", *folder, f"{name}{suffix}")
