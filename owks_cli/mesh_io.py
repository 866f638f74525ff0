"""Reading triangle meshes (OFF, OBJ, PLY, STL) into (V, F) arrays; nothing else.

OFF, the format of TOSCA and SHREC, is parsed here so that every defect gets a precise message with a
line number; the other formats go through libigl, whose own diagnostics are captured into the error.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import MeshError

SUFFIXES = (".off", ".obj", ".ply", ".stl")


def read_mesh(path: str | os.PathLike, max_vertices: int | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """Read a mesh file into vertices and polygon faces (0-based indices, unchecked).

    Parameters
    ----------
    path : path to an OFF, OBJ, PLY or STL file
    max_vertices : refuse a mesh with more vertices (for OFF before parsing its body); None: no limit

    Returns
    -------
    V : (n, 3) float array
    polygons : list of int arrays
        Faces grouped by size: each entry is an (m_j, d_j) array of d_j-gons (triangles have d = 3).

    Raises
    ------
    MeshError
        Unreadable file, unknown suffix or malformed content; the message names the file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise MeshError(path, f"unsupported suffix {path.suffix!r} (expected one of {', '.join(SUFFIXES)})")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MeshError(path, f"cannot read file ({exc.strerror or exc})") from None
    if not raw.strip():
        raise MeshError(path, "empty file")
    V, polygons = _parse_off(path, raw, max_vertices) if suffix == ".off" else _read_with_igl(path)
    if max_vertices is not None and len(V) > max_vertices:
        raise MeshError(path, f"{len(V)} vertices exceed the configured limit of {max_vertices}")
    return V, polygons


def _parse_off(path: Path, raw: bytes, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]]:
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise MeshError(path, "not an ASCII OFF file (binary content)") from None
    # Keep original line numbers for messages; drop comments and blank lines.
    lines = []
    for no, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].split()
        if line:
            lines.append((no, line))
    if not lines:
        raise MeshError(path, "empty file")
    no, head = lines[0]
    keyword = head[0].upper()
    if not keyword.endswith("OFF"):
        raise MeshError(path, f"line {no}: expected the keyword OFF, got {head[0][:20]!r}")
    if "4" in keyword or keyword.startswith("ND") or "BINARY" in (t.upper() for t in head[1:]):
        raise MeshError(path, f"line {no}: unsupported OFF variant {' '.join(head)[:20]!r} (3-D ASCII only)")
    counts, rest = head[1:], lines[1:]
    if not counts:
        if not rest:
            raise MeshError(path, "truncated: no vertex/face counts after OFF")
        (no, counts), rest = rest[0], rest[1:]
    try:
        nv, nf = int(counts[0]), int(counts[1])
    except (ValueError, IndexError):
        raise MeshError(path, f"line {no}: expected 'n_vertices n_faces n_edges', got {' '.join(counts)[:40]!r}") from None
    if nv < 0 or nf < 0:
        raise MeshError(path, f"line {no}: negative counts in header ({nv} vertices, {nf} faces)")
    if max_vertices is not None and nv > max_vertices:
        raise MeshError(path, f"{nv} vertices exceed the configured limit of {max_vertices}")
    if len(rest) < nv + nf:
        raise MeshError(
            path, f"truncated: header declares {nv} vertices and {nf} faces, file has {len(rest)} data lines"
        )
    try:
        V = np.array([tok[:3] for _, tok in rest[:nv]], dtype=float)
    except ValueError:
        bad = next(n for n, tok in rest[:nv] if len(tok) < 3 or not _all_float(tok[:3]))
        raise MeshError(path, f"line {bad}: expected 3 vertex coordinates") from None
    # Colour and normal columns after x y z (COFF, NOFF) are ignored.
    if V.shape != (nv, 3):
        raise MeshError(path, "malformed vertex block")
    groups: dict[int, list[list[int]]] = {}
    for no, tok in rest[nv : nv + nf]:
        try:
            d = int(tok[0])
            idx = [int(t) for t in tok[1 : 1 + d]]
        except ValueError:
            raise MeshError(path, f"line {no}: expected integer face indices, got {' '.join(tok)[:40]!r}") from None
        if d < 3 or len(idx) != d:
            raise MeshError(path, f"line {no}: face declares {d} vertices, has {len(idx)} (need >= 3)")
        groups.setdefault(d, []).append(idx)
    if len(rest) > nv + nf and nf > 0:
        extra = rest[nv + nf]
        raise MeshError(path, f"line {extra[0]}: more data than the header declares ({nv} vertices, {nf} faces)")
    return V, [np.array(g, dtype=np.int64) for _, g in sorted(groups.items())]


def _all_float(tokens) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def _read_with_igl(path: Path) -> tuple[np.ndarray, list[np.ndarray]]:
    import igl

    # libigl reports parse errors on the C stderr; capture them so the user sees one line.
    with tempfile.TemporaryFile(mode="w+b") as err:
        saved = os.dup(2)
        os.dup2(err.fileno(), 2)
        try:
            V, F = igl.read_triangle_mesh(str(path))
            failure = None
        except (RuntimeError, ValueError) as exc:
            failure = str(exc)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        err.seek(0)
        said = err.read().decode("utf-8", "replace").strip().splitlines()
    if failure is not None:
        detail = said[-1][:120] if said else failure
        raise MeshError(path, f"unreadable {path.suffix.lstrip('.').upper()} file ({detail})")
    V = np.asarray(V, dtype=float)
    F = np.asarray(F, dtype=np.int64)
    if V.size == 0:
        raise MeshError(path, f"unreadable {path.suffix.lstrip('.').upper()} file (no vertices read)")
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(path, f"expected 3-D vertices, got array of shape {V.shape}")
    return V, [F.reshape(-1, 3)] if F.size else []


def write_ply(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write an ASCII PLY, optionally with per-vertex RGB colours ((n, 3) uint8), atomically."""
    path = Path(path)
    lines = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
             "property float z"]
    if colors is not None:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    lines += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    if colors is None:
        body = [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in V]
    else:
        body = [f"{x:.9g} {y:.9g} {z:.9g} {r} {g} {b}" for (x, y, z), (r, g, b) in zip(V, colors)]
    body += [f"3 {a} {b} {c}" for a, b, c in F]
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text("\n".join(lines + body) + "\n")
    os.replace(tmp, path)


def discover(paths: list[str | os.PathLike]) -> list[tuple[str, Path]]:
    """Mesh files under the given files or folders, as sorted (mesh id, path) pairs.

    A file's id is its stem; a file found in a folder has its path relative to that folder, without suffix,
    as id (``cat-poses/0001``). Hidden files and folders are skipped.

    Raises
    ------
    MeshError
        A path that does not exist, a file with another suffix, a folder without meshes, or two meshes
        with the same id.
    """
    found: dict[str, Path] = {}
    for p in map(Path, paths):
        if p.is_dir():
            items = [
                (f.relative_to(p).with_suffix("").as_posix(), f)
                for f in sorted(p.rglob("*"))
                if f.is_file() and f.suffix.lower() in SUFFIXES
                and not any(part.startswith(".") for part in f.relative_to(p).parts)
            ]
            if not items:
                raise MeshError(p, f"folder contains no {'/'.join(s[1:].upper() for s in SUFFIXES)} meshes")
        elif p.is_file():
            if p.suffix.lower() not in SUFFIXES:
                raise MeshError(p, f"unsupported suffix {p.suffix!r} (expected one of {', '.join(SUFFIXES)})")
            items = [(p.stem, p)]
        else:
            raise MeshError(p, "no such file or folder")
        for mesh_id, f in items:
            if mesh_id in found and found[mesh_id].resolve() != f.resolve():
                raise MeshError(f, f"mesh id {mesh_id!r} also used by {found[mesh_id]}")
            found[mesh_id] = f
    return sorted(found.items())
