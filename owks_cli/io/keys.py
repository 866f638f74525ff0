"""Content keys and provenance: what makes an artefact reusable.

An artefact is reused only when its ``key`` attribute equals the key the current inputs give:
``sha256(canonical JSON of {stage, schema version, parameters, parent keys, input hashes})``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from owks_cli import __version__

#: Bump a stage's number when the meaning or layout of its artefact changes.
SCHEMA_VERSIONS = {"laplacian": 2, "eigen": 5, "describe": 3, "optimize": 4, "retrieve": 4, "vocabulary": 1,
                   "fusion": 3, "index": 2}

_DEPENDENCIES = ("numpy", "scipy", "libigl", "h5py", "numba")


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys, no spaces and floats in repr form: equal content gives equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _jsonable(obj: Any):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return obj.as_posix()
    if isinstance(obj, (tuple, set, frozenset)):
        return sorted(obj) if isinstance(obj, (set, frozenset)) else list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def make_key(stage: str, params: dict, parents: Iterable[str] = (), inputs: Iterable[str] = ()) -> str:
    """Content key of a stage's artefact from its parameters, parent keys and input hashes."""
    payload = {
        "stage": stage,
        "schema": SCHEMA_VERSIONS[stage],
        "params": params,
        "parents": list(parents),
        "inputs": list(inputs),
    }
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def versions() -> dict[str, str]:
    """owks, Python and dependency versions, for provenance (a fresh dict each call)."""
    return dict(_versions())


@functools.lru_cache(maxsize=None)
def _versions() -> dict[str, str]:
    # Once a process: the modules it imported stay those versions, and the metadata lookups took ~7 ms an artefact.
    out = {"owks": __version__, "python": platform.python_version()}
    for dist in _DEPENDENCIES:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "absent"
    return out


#: Hex digits of a mesh file's sha256 that name the artefacts of a shape known by its content (a query, a copy).
KEY_DIGITS = 16


def content_key(raw: bytes) -> tuple[str, str]:
    """(sha256 hex digest of ``raw``, the key naming the artefacts of a shape known by its bytes)."""
    digest = hashlib.sha256(raw).hexdigest()
    return digest, digest[:KEY_DIGITS]
