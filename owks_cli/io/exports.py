"""Files for people: keypoint PLY/PNG of a mesh and a query's ranked lists (table and TSV)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from owks_cli.core.retrieval.distances import ranked_list
from owks_cli.errors import ParameterError
from owks_cli.io.artefacts import read_artefact
from owks_cli.io.atomic import write_text
from owks_cli.io.mesh_io import write_ply
from owks_cli.io.store import Store


def _keypoint_files(store: Store, mesh_id: str, picture: bool) -> list[Path]:
    """``W/keypoints/<id>.ply`` and, with ``picture``, ``.png``."""
    return [store.keypoints(mesh_id, ".ply")] + ([store.keypoints(mesh_id, ".png")] if picture else [])


def keypoints_fresh(workdir: Path, mesh_id: str, picture: bool = True) -> bool:
    """Whether ``W/keypoints/<id>.ply`` (and, with ``picture``, ``.png``) exist and are newer than its describe.h5."""
    store = Store(workdir)
    source = store.mesh(mesh_id, "describe")
    return source.exists() and all(f.exists() and f.stat().st_mtime >= source.stat().st_mtime
                                   for f in _keypoint_files(store, mesh_id, picture))


def export_keypoints(workdir: Path, mesh_id: str, picture: bool = True, held=None) -> list[Path] | None:
    """``W/keypoints/<id>.ply`` (grey mesh, keypoints red) and, with ``picture``, ``<id>.png`` (OWKS colours,
    keypoints), unless they are newer than the mesh's describe.h5 (then None: nothing to redo).

    ``held``: the mesh's vertices, triangles and describe artefact, (V, F, art), where the caller has them (else they
    are read).
    """
    from owks_cli.io import figures

    store = Store(workdir)
    wanted = _keypoint_files(store, mesh_id, picture)
    ply, png = store.keypoints(mesh_id, ".ply"), store.keypoints(mesh_id, ".png")
    source = store.mesh(mesh_id, "describe")
    if keypoints_fresh(workdir, mesh_id, picture):
        return None
    if held is None:
        lap = read_artefact(store.mesh(mesh_id, "laplacian"), "laplacian")
        held = lap["V"], lap["F"], read_artefact(source, "describe")
    V, F, art = held
    kp = np.asarray(art["keypoints"], dtype=int)
    colours = np.full((len(V), 3), 190, dtype=np.uint8)
    colours[kp] = (220, 20, 20)
    write_ply(ply, V, F, colours)
    if picture:
        figures.keypoint_picture(V, F, art["owks"], kp, png,
                                 f"{mesh_id}: OWKS(s, e1), alpha {art.attrs['info']['alpha']:.3g}, {len(kp)} keypoints")
    return wanted


def query_lists(workdir: Path, query: str, top: int) -> tuple[list[str], Path]:
    """The ranked list of ``query`` for every descriptor (like the paper's Table 5) as printable lines, and
    the same lists written to ``W/retrieval/query_<id>.tsv``; returns (lines, TSV path)."""
    store = Store(workdir)
    art = read_artefact(store.retrieval(), "retrieve", require=("ids", "labels", "D"))
    ids, labels = [str(i) for i in art["ids"]], [str(c) for c in art["labels"]]
    q = _query_id(workdir, query, ids)
    i = ids.index(q)
    rows = ["descriptor\trank\tid\tlabel\tdistance\trelevant"]
    lines = [f"query {q} (class {labels[i]}); * = same class"]
    width = max(len(n) for n in art["D"])
    for name in sorted(art["D"], key=lambda n: (not n.startswith("owks"), n)):
        idx, dist = ranked_list(art["D"][name], i, top)
        cells = [f"{ids[j]}{'*' if labels[j] == labels[i] else ''}" for j in idx]
        lines.append(f"{name:<{width}}  " + "  ".join(f"{c:<12}" for c in cells))
        rows += [f"{name}\t{r + 1}\t{ids[j]}\t{labels[j]}\t{d:.6g}\t{int(labels[j] == labels[i])}"
                 for r, (j, d) in enumerate(zip(idx, dist))]
    out = store.query(q)
    write_text(out, "\n".join(rows) + "\n")
    return lines, out


def _query_id(workdir: Path, query: str, ids: list[str]) -> str:
    """The collection id ``query`` names: a mesh id, or a mesh file matched by its content (never by its name).

    Raises
    ------
    ParameterError
        An empty query, an unknown id, or a file whose content is none of the collection's shapes.
    """
    from owks_cli.io.collection import file_digest, read_collection

    if not query.strip():
        raise ParameterError("--query: expected a mesh id or a mesh file, got an empty string")
    if query in ids:
        return query
    if Path(query).is_file():
        digest = file_digest(query)
        record = read_collection(workdir) or {"meshes": {}}
        same = [mid for mid, m in record["meshes"].items() if m["sha256"] == digest and mid in ids]
        if same:
            return same[0]
        raise ParameterError(f"--query {query}: not a shape of this collection (no mesh has its content); "
                             f"owks query {query} -w {workdir} ranks a new shape")
    raise ParameterError(f"--query: {query!r} is neither a mesh id of this dataset (e.g. {ids[0]!r}) nor a file")
