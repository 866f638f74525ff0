"""Freeing a work folder's disk: the cached per-mesh artefacts of past queries, least recently used first.

``owks query`` keeps each query's laplacian, eigenpairs and signatures under ``W/queries/meshes/<key>/`` (about 12 MB
for a 10k-vertex mesh, the eigenpairs most of it), so that asking it again is instant; a collection asked often
grows without bound. Pruning removes those folders. It never removes the artefacts of a shape ``owks add`` appended
(``W/queries/added/<key>.*`` names them), a ranked list, a picture or a query evaluation, nor anything outside
``W/queries/meshes``. A pruned query asked again is described again, with the same result.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from pathlib import Path

from owks_cli.io.store import Store

#: A folder used this recently may belong to a query in flight in another process, whose folder's time is that of
#: its last artefact (a large mesh's eigensolve takes minutes): it is never removed.
IN_USE_SECONDS = 3600.0
#: A folder is renamed to this prefix before it is deleted, so that a reader sees it whole or not at all; one an
#: interrupted prune left is removed by the next.
REMOVING = ".removing-"


@dataclasses.dataclass
class CachedQuery:
    key: str
    path: Path
    size: int  #: bytes of its files
    used: float  #: when it was last used: the folder's modification time, which every query of it renews


@dataclasses.dataclass
class Pruned:
    removed: list[CachedQuery]
    kept: list[CachedQuery]
    in_use: list[CachedQuery]  #: kept although over the limit: used in the last IN_USE_SECONDS

    @property
    def freed(self) -> int:
        return sum(q.size for q in self.removed)


def _folder_size(path: str) -> int:
    return sum(f.stat(follow_symlinks=False).st_size for f in os.scandir(path) if f.is_file(follow_symlinks=False))


def cached_queries(workdir: Path) -> list[CachedQuery]:
    """The query folders of ``W/queries/meshes/`` that pruning may remove, least recently used first, with the
    leftovers of an interrupted prune first of all (the shapes ``owks add`` appended are not among them)."""
    folder = Store(workdir).queries() / "meshes"
    if not folder.is_dir():
        return []
    added = Store(workdir).queries() / "added"
    appended = {p.name.split(".")[0] for p in added.iterdir()} if added.is_dir() else set()
    found = []
    for entry in os.scandir(folder):
        if entry.is_dir(follow_symlinks=False) and entry.name not in appended and (
                entry.name.startswith(REMOVING) or not entry.name.startswith(".")):
            used = 0.0 if entry.name.startswith(REMOVING) else entry.stat(follow_symlinks=False).st_mtime
            found.append(CachedQuery(entry.name, Path(entry.path), _folder_size(entry.path), used))
    return sorted(found, key=lambda q: (q.used, q.key))


def prune_queries(workdir: Path, keep_bytes: int, dry_run: bool = False, now: float | None = None) -> Pruned:
    """Remove the least recently used query folders of ``workdir`` until at most ``keep_bytes`` of them are left,
    keeping those in use whatever their size; with ``dry_run`` only say which. A folder another prune removed first
    is left out of ``removed``."""
    now = time.time() if now is None else now
    queries = cached_queries(workdir)
    total = sum(q.size for q in queries)
    removed, kept, in_use = [], [], []
    for q in queries:
        if total <= keep_bytes:
            kept.append(q)
        elif now - q.used < IN_USE_SECONDS:
            in_use.append(q)
        else:
            if dry_run or _remove(q.path):
                removed.append(q)
            total -= q.size
    return Pruned(removed, kept, in_use)


def _remove(path: Path) -> bool:
    """Whether this call removed the folder ``path`` (False: another process had moved it away first)."""
    gone = path if path.name.startswith(REMOVING) else path.with_name(f"{REMOVING}{path.name}-{os.getpid()}")
    try:
        if gone != path:
            os.replace(path, gone)
        shutil.rmtree(gone)
    except FileNotFoundError:
        return False
    return True
