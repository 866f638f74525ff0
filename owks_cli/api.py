"""The Python API: ask an indexed collection about new shapes, and the array functions behind every stage.

>>> import owks_cli as owks
>>> coll = owks.open_collection("runs/demo")            # the work folder of `owks run configs/demo.yaml`
>>> hit = coll.query("scan.ply", top=5)                 # or coll.query((V, F)) with V (n, 3), F (m, 3) arrays
>>> hit.predicted, hit.results[0]["id"], hit.distances.shape
('biped', 'biped3', (48,))

A query writes only under ``W/queries/`` (its cached artefacts), as ``owks query`` does.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from owks_cli.errors import check_array
from owks_cli.io.index import Index, read_index
from owks_cli.stages.query import check_descriptor, content_key, default_descriptor, place, ranked


@dataclasses.dataclass
class QueryResult:
    """One query's answer: the nearest shapes, the predicted class and the distances to every indexed shape."""

    source: str  #: the query's file (for arrays: the OFF file they were written to under ``W/queries/arrays``)
    descriptor: str
    results: list[dict]  #: ``{"rank", "id", "class", "distance"}``, best first
    predicted: str  #: class of the nearest labelled shape ("" when none is labelled)
    distances: np.ndarray  #: (N,) float, in the order of :attr:`Collection.ids`
    warnings: list[str]


class Collection:
    """An indexed collection (the work folder of ``owks run`` or ``owks retrieve``), opened for queries.

    Parameters
    ----------
    workdir : the work folder holding ``index.h5``
    """

    def __init__(self, workdir: str | os.PathLike):
        self.workdir = Path(workdir)
        self.index: Index = read_index(self.workdir)

    @property
    def ids(self) -> list[str]:
        return list(self.index.ids)

    @property
    def labels(self) -> list[str]:
        return list(self.index.labels)

    @property
    def descriptors(self) -> list[str]:
        """The names :meth:`query` accepts."""
        return self.index.descriptors

    def query(self, mesh, descriptor: str | None = None, top: int = 10) -> QueryResult:
        """Rank the collection by likeness to ``mesh``.

        Parameters
        ----------
        mesh : path of a mesh file (OFF/OBJ/PLY/STL), or ``(V, F)``: V (n, 3) float array, F (m, 3) int array
        descriptor : one of :attr:`descriptors`; None: ``owks-fused`` (``owks`` where the collection has no fusion)
        top : results to return (>= 1)

        Raises
        ------
        OwksError
            An unreadable or degenerate mesh, an unknown descriptor (the message names the ones there are).
        """
        from owks_cli.errors import check_int

        check_int("top", top)
        descriptor = default_descriptor(self.index) if descriptor is None else descriptor
        check_descriptor(self.index, descriptor)
        path = self._arrays_file(*mesh) if isinstance(mesh, tuple) else Path(mesh)
        placed = place(self.index, path, self.workdir, [], [descriptor])
        results, predicted, warnings = ranked(self.index, placed.distances[descriptor], top)
        return QueryResult(placed.source, descriptor, results, predicted, placed.distances[descriptor], warnings)

    def _arrays_file(self, V, F) -> Path:
        """``(V, F)`` as an OFF file under ``W/queries/arrays/`` named by its content (floats written exactly)."""
        from owks_cli.io.atomic import replacing

        V = check_array("V", V, ndim=2, shape=(None, 3)).astype(float)
        F = check_array("F", F, ndim=2, shape=(None, 3)).astype(np.int64)
        text = f"OFF\n{len(V)} {len(F)} 0\n" + "".join(" ".join(map(repr, map(float, v))) + "\n" for v in V) + \
            "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
        raw = text.encode("ascii")
        path = self.workdir / "queries" / "arrays" / f"{content_key(raw)[1]}.off"
        if not path.exists():
            with replacing(path) as tmp:
                tmp.write_bytes(raw)
        return path


def open_collection(workdir: str | os.PathLike) -> Collection:
    """The indexed collection of a work folder (see :class:`Collection`)."""
    return Collection(workdir)


__all__ = ["Collection", "QueryResult", "open_collection"]
