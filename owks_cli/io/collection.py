"""The collection a work folder belongs to (``W/collection.json``), and the checks that keep W's artefacts its own.

The first command that works on a whole dataset (``run``, ``retrieve``, ``optimize``) binds W to it: the
dataset's folders, every mesh id with the sha256 of its file, its label and the rule that gave it, the split and
the parameters every artefact depends on. From then on:

- a command given the same shapes (wherever the folder now lives) works as before;
- a command given some of them (by content) works on those without rewriting anything of the collection's;
- a command given other shapes under the same ids, shapes that are not the collection's, or other parameters is
  refused with one line that says what differs and what to do, before any work. The collection itself may change
  (meshes added to or removed from its folder, new labels, new parameters) only when the user says so
  (``--retune``), and the command then says what it re-tunes.

A work folder holds the marker file ``OWKS-WORKDIR``; mesh discovery never reads a folder that holds it, so a
work folder inside the dataset folder is never taken for data.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from owks_cli.config import Config, result_settings
from owks_cli.errors import ConfigError, OwksError
from owks_cli.io.atomic import write_text
from owks_cli.io.mesh_io import read_regular
from owks_cli.io.store import Store

SCHEMA = 1
#: Settings that change what is printed or drawn, not any artefact: they may differ between commands.
_FREE = {("keypoints", "pictures"), ("retrieval", "top"), ("mesh", "max_vertices")}
#: The sections the per-mesh artefacts (laplacian, eigen, describe) depend on.
PER_MESH = ("laplacian", "eigen", "wks", "baselines")


def file_digest(path: str | os.PathLike) -> str | None:
    """sha256 of a mesh file's bytes, or None when it cannot be read (its stage then reports why)."""
    try:
        return hashlib.sha256(read_regular(path)).hexdigest()
    except OwksError:
        return None


def parameters(cfg: Config) -> dict[str, object]:
    """The parameters a collection's artefacts depend on, flattened to ``section.key`` -> value."""
    return {f"{section}.{key}": v for section, values in result_settings(cfg).items()
            if section != "labels"  # the record holds each mesh's own label
            for key, v in values.items() if (section, key) not in _FREE}


def identity(ds, cfg: Config, roots: list[str]) -> dict:
    """The record ``collection.json`` holds for dataset ``ds`` (given as ``roots``) run with ``cfg``."""
    return {"schema": SCHEMA, "roots": [str(Path(r).resolve()) for r in roots], "label_rule": ds.rule,
            "meshes": {mid: {"sha256": file_digest(p), "label": label, "path": str(Path(p).resolve())}
                       for mid, p, label in zip(ds.ids, ds.paths, ds.labels)},
            "train": [ds.ids[i] for i in ds.train], "test": [ds.ids[i] for i in ds.test],
            "parameters": parameters(cfg)}


#: Parameters owks gained after a record could have been written, with what a record without them meant: the
#: value that reproduces what that owks did. A record is read with them, so that a parameter that changes nothing
#: for a collection (the cotangent operator) does not count as a change, and one that does (the folds' choices,
#: off before they existed) asks for --retune.
IMPLIED = {"laplacian.operator": "cotangent", "mesh.min_component_area": 0.0, "mesh.split_pinches": False,
           "selection.spectrum": False, "selection.learned": False, "selection.metrics": False, "selection.folds": 5,
           "selection.seed": 0, "robustness.augment": []}


def read_collection(workdir: str | os.PathLike) -> dict | None:
    """The collection W is bound to, or None for a folder no collection-level command has worked in; its
    ``parameters`` completed by :data:`IMPLIED`."""
    path = Store(workdir).collection()
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{path}: unreadable ({exc}); it records which collection {workdir} belongs to: restore "
                          "it, or work in another folder (-w)") from None
    if not isinstance(record, dict) or record.get("schema") != SCHEMA or not isinstance(record.get("meshes"), dict):
        raise ConfigError(f"{path}: not a collection record of this owks (schema {SCHEMA}); work in another folder "
                          "(-w)")
    record["parameters"] = IMPLIED | record.get("parameters", {})
    return record


def mark_workdir(workdir: str | os.PathLike) -> None:
    """Create W with its marker file (mesh discovery skips a folder that holds it)."""
    if os.path.exists(workdir) and not os.path.isdir(workdir):
        raise ConfigError(f"{workdir}: the work folder is a file; give a folder (-w)")
    marker = Store(workdir).marker()
    if not marker.exists():
        write_text(marker, "This folder is an owks work folder: its files are artefacts, never input meshes.\n")


def _changes(old: dict, new: dict) -> list[str]:
    """What differs between two records, as short phrases (empty when they are the same collection)."""
    a, b = old["meshes"], new["meshes"]
    added, removed = sorted(set(b) - set(a)), sorted(set(a) - set(b))
    other = sorted(m for m in set(a) & set(b) if a[m]["sha256"] != b[m]["sha256"])
    relabelled = sorted(m for m in set(a) & set(b) if a[m]["label"] != b[m]["label"])
    out = []
    for what, ids in (("added", added), ("removed", removed), ("with other content", other),
                      ("relabelled", relabelled)):
        if ids:
            out.append(f"{len(ids)} mesh{'es' if len(ids) > 1 else ''} {what} ({', '.join(ids[:3])}"
                       f"{', ...' if len(ids) > 3 else ''})")
    if not out and (old["train"], old["test"]) != (new["train"], new["test"]):
        out.append("another train/test split")
    params = _parameter_changes(old, new)
    if params:
        out.append("parameters " + ", ".join(params[:4]) + (", ..." if len(params) > 4 else ""))
    return out


def _parameter_changes(old: dict, new: dict) -> list[str]:
    """``key old -> new`` for every parameter that differs between two records."""
    return [f"{k} {old['parameters'].get(k)!r} -> {new['parameters'].get(k)!r}"
            for k in sorted(set(old["parameters"]) | set(new["parameters"]))
            if old["parameters"].get(k) != new["parameters"].get(k)]


def bind(workdir: str | os.PathLike, ds, cfg: Config, roots: list[str], retune: bool = False,
         whole: bool = True) -> tuple[str, list[str]]:
    """Check that ``ds`` (given as ``roots``) may work in W, bind W to it when W has no collection yet; returns
    ``("collection" | "subset", notes)``.

    ``whole``: the command works on the collection as a whole (its results are collection-level); a subset is
    then refused. ``retune``: the user accepts a changed collection (its results are re-tuned on it).

    Raises
    ------
    ConfigError
        Another collection's shapes, a changed collection without ``retune``, or a subset where the whole
        collection is needed; the message says what differs and what to do.
    """
    mark_workdir(workdir)
    new = identity(ds, cfg, roots)
    old = read_collection(workdir)
    path = Store(workdir).collection()
    if old is None:
        write_text(path, json.dumps(new, indent=1, sort_keys=True) + "\n")
        return "collection", []
    where = f"{workdir} is the work folder of the collection {', '.join(old['roots'])} ({len(old['meshes'])} meshes)"
    a, b = old["meshes"], new["meshes"]
    # Some of the collection's files, given one by one (the same folder with fewer meshes is a changed collection)
    subset = new["roots"] != old["roots"] and set(b) < set(a) and all(a[m]["sha256"] == b[m]["sha256"] for m in b)
    if subset:
        if whole:
            raise ConfigError(f"{where}; this command works on a whole collection and was given {len(b)} of its "
                              "shapes: give the collection's folder, or use another work folder (-w)")
        differ = _parameter_changes(old, new)
        if differ:
            raise ConfigError(f"{where}; these {len(b)} of its shapes were asked with other parameters "
                              f"({', '.join(differ[:4])}): their artefacts would be replaced; use another work "
                              "folder (-w)")
        return "subset", [f"{len(b)} of the {len(a)} shapes of W's collection: its collection-level artefacts "
                          "(distances, index, tuned alphas) are left as they are"]
    changes = _changes(old, new)
    if not changes:
        if old["roots"] != new["roots"]:
            write_text(path, json.dumps(new, indent=1, sort_keys=True) + "\n")
            return "collection", [f"the collection moved: {', '.join(old['roots'])} -> {', '.join(new['roots'])}"]
        return "collection", []
    shared = {m for m in set(a) & set(b) if a[m]["sha256"] == b[m]["sha256"]}
    if new["roots"] != old["roots"] and not shared:
        raise ConfigError(f"{where}; {', '.join(new['roots'])} is another collection (no shape in common): use "
                          "another work folder (-w)")
    if not retune:
        raise ConfigError(f"{where}, which has changed: {'; '.join(changes)}. Rerun with --retune to re-tune the "
                          "collection on what it is now, or use another work folder (-w)")
    write_text(path, json.dumps(new, indent=1, sort_keys=True) + "\n")
    return "collection", [f"re-tuning the collection ({'; '.join(changes)}): its alphas, bins, vocabularies, fusion, "
                          "distances and index are rebuilt"]


def check_meshes(workdir: str | os.PathLike, ids: list[str], paths: list, cfg: Config,
                 alpha: float | None = None) -> float | None:
    """Refuse, before any work, per-mesh work in a bound W that would replace its collection's artefacts: a mesh
    that is not the collection's (by id and content), parameters other than the collection's, or (describe) an
    alpha other than the one the collection is described at. Returns the alpha to describe at: ``alpha``, or the
    collection's when W has one and ``alpha`` is None.

    Raises
    ------
    ConfigError
        What would be replaced, and what to do instead.
    """
    mark_workdir(workdir)
    old = read_collection(workdir)
    if old is None:
        return alpha
    meshes = old["meshes"]
    for mid, p in zip(ids, paths):
        if mid not in meshes:
            raise ConfigError(f"{p}: not a shape of {workdir}'s collection ({', '.join(old['roots'])}): owks query "
                              "ranks a new shape, owks add appends it to the index; or use another work folder (-w)")
        digest = file_digest(p)
        if digest is not None and digest != meshes[mid]["sha256"]:
            raise ConfigError(f"{p}: {workdir} holds the artefacts of another {mid} ({meshes[mid]['path']}, other "
                              "content): use another work folder (-w)")
    now = parameters(cfg)
    differ = [f"{k} {old['parameters'].get(k)!r} -> {now.get(k)!r}" for k in sorted(now)
              if k.split(".")[0] in PER_MESH and k != "wks.alpha" and old["parameters"].get(k) != now.get(k)]
    if differ:
        raise ConfigError(f"{workdir}'s collection was built with other parameters ({', '.join(differ[:4])}): its "
                          "artefacts would be replaced; use another work folder (-w)")
    described = old.get("describe_alpha")
    if alpha is not None and described is not None and float(alpha) != float(described):
        raise ConfigError(f"--alpha {alpha:g}: {workdir}'s collection is described at alpha {described:g} and its "
                          "describe artefacts would be replaced: use another work folder (-w) to describe at another "
                          "alpha")
    return alpha if alpha is not None else described


def record_describe_alpha(workdir: str | os.PathLike, alpha: float) -> None:
    """Note in ``collection.json`` the alpha the collection's shapes are described at (what ``describe`` defaults
    to in W)."""
    old = read_collection(workdir)
    if old is not None and old.get("describe_alpha") != float(alpha):
        write_text(Store(workdir).collection(), json.dumps(old | {"describe_alpha": float(alpha)}, indent=1,
                                                           sort_keys=True) + "\n")
