"""HDF5 artefacts: atomic writes with provenance, verified reads (keys in :mod:`owks_cli.io.keys`, layouts in
:mod:`owks_cli.io.layouts`).

Writes go to a temporary file in the target folder and are renamed over the target, so a reader never sees a
half-written file and an interrupted run leaves at worst a stray ``.tmp`` file that the next write replaces.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import platform
import re
import time
import zlib
from pathlib import Path
from typing import Any, Iterable

import h5py
import numpy as np

from owks_cli import __version__
from owks_cli.errors import ArtefactError
from owks_cli.io.atomic import replacing
from owks_cli.io.keys import SCHEMA_VERSIONS, canonical_json, versions
from owks_cli.io.layouts import LAYOUTS, description


def write_artefact(
    path: str | os.PathLike,
    stage: str,
    key: str,
    datasets: dict[str, Any],
    params: dict | None = None,
    info: dict | None = None,
    subject: dict[str, str] | None = None,
) -> Path:
    """Write an HDF5 artefact atomically with its provenance.

    Parameters
    ----------
    path : target file; its folder is created
    stage : key of :data:`SCHEMA_VERSIONS`
    key : content key (see :func:`make_key`)
    datasets : name -> numpy array, scipy sparse matrix, or str (stored as a scalar string dataset)
    params : the stage's parameters (stored as canonical JSON)
    info : timings, residuals, repairs and other provenance (stored as JSON)
    subject : what the artefact is of, stored as attributes: per-mesh artefacts give ``mesh_id`` and
        ``source`` (the mesh file)

    Every dataset gets a ``description`` attribute (:data:`DESCRIPTIONS`).
    """
    path = Path(path)
    # Built in memory, then written with plain file I/O: a failing write (disk full, file too large) is then
    # one OSError here, not HDF5 failing again as its chunked datasets are freed later (a traceback on stderr).
    buffer = io.BytesIO()
    with _hdf5_io_errors(), h5py.File(buffer, "w") as h5:
        h5.attrs["stage"] = stage
        h5.attrs["schema_version"] = SCHEMA_VERSIONS[stage]
        h5.attrs["key"] = key
        h5.attrs["owks_version"] = __version__
        h5.attrs["versions"] = canonical_json(versions())
        h5.attrs["params"] = canonical_json(params or {})
        h5.attrs["info"] = canonical_json(info or {})
        h5.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        h5.attrs["host"] = platform.node()
        for k, v in (subject or {}).items():
            h5.attrs[k] = str(v)
        for name, value in datasets.items():
            _put(h5, name, value, COMPRESSED.get(stage))
        h5.visititems(lambda name, node: _describe(stage, name, node))
    with replacing(path) as tmp, open(tmp, "wb") as f:
        f.write(buffer.getbuffer())
        f.flush()
        os.fsync(f.fileno())
    return path


@contextlib.contextmanager
def _hdf5_io_errors():
    """HDF5 reports I/O failures (disk full, file too large) as RuntimeError: make them OSErrors."""
    try:
        yield
    except RuntimeError as exc:
        found = re.search(r"error message = '([^']+)'", str(exc))
        raise OSError(found.group(1) if found else str(exc)) from exc


#: Datasets written gzip-compressed with HDF5's byte shuffle, by HDF5 path, and the level: the signatures (level 4);
#: the laplacian's integer arrays at level 1 (triangles and the stiffness's row indices shrink to a third), its floats
#: raw: deflate barely shrinks them and took most of the write, in the eigen stage's hot loop. The eigenvectors are
#: raw float32 too: shuffle + deflate saved 15 % of their bytes but made each write ~0.3 s and each read ~4x slower
#: (docs/method.md §12), and an eigen.h5 is written once and read by optimize, describe and retrieve.
COMPRESSED = {"describe": {"sihks": 4, "gps_distances": 4},
              "laplacian": {"F": 1, "stiffness/indices": 1, "stiffness/indptr": 1}}


def _describe(stage: str, name: str, node) -> None:
    text = description(stage, name)
    if text:
        node.attrs["description"] = text


def _put(h5: h5py.File, name: str, value: Any, levels: dict[str, int] | None = None, path: str | None = None) -> None:
    """``value`` as dataset (or sparse group) ``name``, gzip-compressed where ``levels`` names its HDF5 ``path``."""
    import scipy.sparse as sp  # here: reading keys and plain arrays needs no scipy

    path = name if path is None else path
    if sp.issparse(value):
        m = sp.csc_matrix(value)
        g = h5.create_group(name)
        g.attrs["sparse"] = "csc"
        g.attrs["shape"] = m.shape
        for part in ("data", "indices", "indptr"):
            _put(g, part, getattr(m, part), levels, f"{path}/{part}")
        return
    level = (levels or {}).get(path)
    if isinstance(value, str):
        h5.create_dataset(name, data=value, dtype=h5py.string_dtype())
    else:
        arr = np.asarray(value)
        if arr.dtype.kind == "U":
            h5.create_dataset(name, data=arr.astype(object), dtype=h5py.string_dtype())
            return
        if level is not None and arr.size:
            ds = h5.create_dataset(name, data=arr, compression="gzip", compression_opts=level, shuffle=True)
        else:
            ds = h5.create_dataset(name, data=arr)
        # Of the values as stored (the dataset's dtype), so a reader compares like with like.
        ds.attrs[CHECKSUM] = _crc32(arr.astype(ds.dtype, copy=False))


def artefact_key(path: str | os.PathLike, stage: str) -> str | None:
    """The key stored in a readable artefact of the right stage and schema, else None.

    Remembered for the file as it is (device, inode, size, modification time): artefacts are replaced by a rename,
    never rewritten in place, so another file gets another entry; a run's freshness checks ask for the same eigen key
    once per target that reads the shape.
    """
    try:
        st = os.stat(path)
    except OSError:
        return None
    return _stored_key(os.fspath(path), stage, (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns))


@functools.lru_cache(maxsize=4096)
def _stored_key(path: str, stage: str, stamp: tuple) -> str | None:
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("stage") != stage or int(h5.attrs.get("schema_version", -1)) != SCHEMA_VERSIONS[stage]:
                return None
            return str(h5.attrs["key"])
    except (OSError, KeyError, ValueError):
        return None


def artefact_info(path: str | os.PathLike, stage: str) -> dict | None:
    """The ``info`` attribute of a readable artefact of the right stage and schema (no dataset read), else None."""
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("stage") != stage or int(h5.attrs.get("schema_version", -1)) != SCHEMA_VERSIONS[stage]:
                return None
            return json.loads(h5.attrs["info"])
    except (OSError, KeyError, ValueError):
        return None


def older_schema(path: str | os.PathLike, stage: str) -> int | None:
    """The schema version of a readable ``stage`` artefact written with an older layout, else None."""
    try:
        with h5py.File(path, "r") as h5:
            version = int(h5.attrs.get("schema_version", -1))
            return version if h5.attrs.get("stage") == stage and 0 <= version < SCHEMA_VERSIONS[stage] else None
    except (OSError, KeyError, ValueError):
        return None


class Artefact(dict):
    """A loaded artefact: its datasets as a dict, plus ``attrs`` (key, params, info, versions)."""

    attrs: dict[str, Any]


def read_artefact(
    path: str | os.PathLike, stage: str, key: str | None = None, require: Iterable[str] = (),
    only: Iterable[str] | None = None,
) -> Artefact:
    """Load and verify an artefact: stage, schema version, key, the stage's layout (:data:`LAYOUTS`: required
    datasets, shapes, index ranges), ``require``'d extra datasets, finite floats.

    ``only``: load just these top-level datasets, those the file has (every required one must still be present;
    shapes and index ranges are checked among those loaded): the laplacian's ``mass`` alone reads in ~1.4 ms, the
    whole file in ~11.

    Raises
    ------
    ArtefactError
        Missing, truncated or corrupt file, wrong stage or schema, key mismatch, missing dataset, wrong
        shape, index out of range or non-finite values; the message names the file and the defect.
    """
    path = Path(path)
    shapes, indices = LAYOUTS[stage]
    if not path.exists():
        raise ArtefactError(f"{path}: artefact missing")
    try:
        with h5py.File(path, "r") as h5:
            got_stage = h5.attrs.get("stage")
            if got_stage != stage:
                raise ArtefactError(f"{path}: expected a {stage} artefact, got {got_stage!r}")
            schema = int(h5.attrs.get("schema_version", -1))
            if schema != SCHEMA_VERSIONS[stage]:
                raise ArtefactError(f"{path}: schema version {schema}, expected {SCHEMA_VERSIONS[stage]}")
            if key is not None and h5.attrs.get("key") != key:
                raise ArtefactError(f"{path}: stale (key does not match the current inputs)")
            missing = [name.removesuffix("/*") for name in (*require, *shapes) if name.removesuffix("/*") not in h5]
            if missing:
                raise ArtefactError(f"{path}: missing datasets {', '.join(missing)}")
            names = list(h5) if only is None else [name for name in only if name in h5]
            out = Artefact({name: _get(h5[name]) for name in names})
            out.attrs = {
                "key": str(h5.attrs["key"]),
                "params": json.loads(h5.attrs["params"]),
                "info": json.loads(h5.attrs["info"]),
                "versions": json.loads(h5.attrs["versions"]),
            }
    except ArtefactError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise ArtefactError(f"{path}: unreadable or corrupt artefact ({exc})") from None
    for name, value in leaves(out):
        if isinstance(value, np.ndarray) and value.dtype.kind == "f" and not np.isfinite(value).all():
            raise ArtefactError(f"{path}: dataset {name} has NaN or inf values")
    if only is not None:
        shapes = {n: want for n, want in shapes.items() if n.split("/")[0] in out}
        indices = {n: axis for n, axis in indices.items() if n in out}
    sizes = _check_shapes(path, out, shapes)
    for name, axis in indices.items():
        values = np.asarray(out[name])
        if values.size and (values.dtype.kind not in "iu" or values.min() < 0 or values.max() >= sizes[axis]):
            raise ArtefactError(f"{path}: dataset {name} holds indices outside 0..{sizes[axis] - 1} "
                                f"(or is not integer: {values.dtype})")
    return out


def leaves(group: dict, prefix: str = ""):
    """(path, value) of every dataset of a loaded artefact, groups included."""
    for name, value in group.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{name}/")
        else:
            yield f"{prefix}{name}", value


def _at(art: dict, name: str):
    """The dataset or group at an HDF5 path ``a/b`` of a loaded artefact (groups load as dicts)."""
    node = art
    for part in name.split("/"):
        node = node[part]
    return node


def _check_shapes(path: Path, art: dict, shapes: dict[str, tuple]) -> dict[str, int]:
    """Check the layout; return the size of each named axis."""
    sizes: dict[str, int] = {}
    named = [(n, want, _at(art, n)) for n, want in shapes.items() if not n.endswith("/*")]
    for n, want in shapes.items():
        if n.endswith("/*"):
            group = _at(art, n[:-2])
            if not isinstance(group, dict):
                raise ArtefactError(f"{path}: {n[:-2]} is not a group")
            named += [(f"{n[:-2]}/{member}", want, group[member]) for member in sorted(group)]
    for name, want, value in named:
        got = tuple(getattr(value, "shape", ()))
        ok = len(got) == len(want)
        for w, g in zip(want, got) if ok else ():
            if isinstance(w, str):
                ok = ok and sizes.setdefault(w, g) == g
            else:
                ok = ok and w == g
        if not ok:
            raise ArtefactError(f"{path}: dataset {name} has shape {got}, expected {want} with {sizes}")
    return sizes


#: The attribute holding the CRC-32 of a numeric dataset's values: an edit that keeps the key (eigenvalues x3, a
#: reversed signature) is found on reading and the artefact rebuilt, never used. Datasets without it (written by an
#: earlier owks) are read unchecked.
CHECKSUM = "crc32"


def _crc32(values: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(values).view(np.uint8).ravel()) if np.size(values) else 0


def _read(node: h5py.Dataset):
    """A dataset's values, checked against its :data:`CHECKSUM` where it has one (ValueError on a mismatch)."""
    value = node[()]
    want = node.attrs.get(CHECKSUM)
    if want is not None and isinstance(value, np.ndarray) and _crc32(value) != int(want):
        raise ValueError(f"dataset {node.name} does not match its checksum (edited or damaged)")
    return value


def _get(node):
    if isinstance(node, h5py.Group):
        if node.attrs.get("sparse") == "csc":
            import scipy.sparse as sp

            return sp.csc_matrix((_read(node["data"]), _read(node["indices"]), _read(node["indptr"])),
                                 shape=tuple(node.attrs["shape"]))
        return {name: _get(node[name]) for name in node}
    value = _read(node)
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.dtype.kind == "O":
        return np.array([v.decode() if isinstance(v, bytes) else v for v in value.ravel()]).reshape(value.shape)
    return value
