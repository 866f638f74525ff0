"""Reading triangle meshes (OFF, OBJ, PLY, STL) into (V, F) arrays; nothing else.

Every format is parsed here, so that every defect gets a precise message with a line number: libigl's readers
abort the whole process (C++ abort, not an exception) on fuzzed OBJ and PLY files, which a batch cannot
survive.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from owks_cli.errors import MeshError
from owks_cli.io.atomic import replacing
from owks_cli.io.store import MARKER

SUFFIXES = (".off", ".obj", ".ply", ".stl")
#: A UTF-8 byte-order mark, which Windows editors put before text; no mesh format uses it.
_BOM = b"\xef\xbb\xbf"
_NOT_REGULAR = {stat.S_IFIFO: "FIFO", stat.S_IFDIR: "directory", stat.S_IFSOCK: "socket",
                stat.S_IFCHR: "character device", stat.S_IFBLK: "block device"}
#: Face indices must fit int64; anything larger is out of range however many vertices a file has.
_INDEX_LIMIT = 2**63


def read_mesh(path: str | os.PathLike, max_vertices: int | None = None,
              raw: bytes | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """Read a mesh file into vertices and polygon faces (0-based indices, unchecked).

    Parameters
    ----------
    path : path to an OFF, OBJ, PLY or STL file
    max_vertices : refuse a mesh with more vertices (for OFF before parsing its body); None: no limit
    raw : the file's bytes when the caller has read them already (with :func:`read_regular`)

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
    raw = read_regular(path) if raw is None else raw
    if not raw.strip():
        raise MeshError(path, "empty file")
    parse = {".off": _parse_off, ".obj": _parse_obj, ".stl": _parse_stl, ".ply": _parse_ply}[suffix]
    # Each parser enforces max_vertices itself, as early as its format allows.
    return parse(path, raw, max_vertices)


def read_regular(path: str | os.PathLike) -> bytes:
    """The bytes of a regular file, or a MeshError: a FIFO would block the read forever and a device never
    end, so anything else is refused before it is opened. Whatever reads a mesh file should read it so."""
    try:
        mode = os.stat(path).st_mode
        if stat.S_ISREG(mode):
            # O_NONBLOCK and the fstat: a FIFO swapped in after the stat can neither block the open nor be read.
            with open(os.open(path, os.O_RDONLY | os.O_NONBLOCK), "rb") as fh:
                mode = os.fstat(fh.fileno()).st_mode
                if stat.S_ISREG(mode):
                    return fh.read()
    except OSError as exc:
        raise MeshError(path, f"cannot read file ({exc.strerror or exc})") from None
    raise MeshError(path, f"not a regular file ({_NOT_REGULAR.get(stat.S_IFMT(mode), 'special file')})")


def _parse_off(path: Path, raw: bytes, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]]:
    try:
        text = raw.removeprefix(_BOM).decode("ascii")
    except UnicodeDecodeError:
        raise MeshError(path, "not an ASCII OFF file (binary content)") from None
    fast = _parse_plain_off(text, max_vertices)
    if fast is not None:
        return fast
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
        raise MeshError(path, f"line {no}: expected 'n_vertices n_faces n_edges', got "
                              f"{' '.join(counts)[:40]!r}") from None
    if nv < 0 or nf < 0:
        raise MeshError(path, f"line {no}: negative counts in header ({nv} vertices, {nf} faces)")
    if max_vertices is not None and nv > max_vertices:
        raise MeshError(path, f"{nv} vertices exceed the configured limit of {max_vertices}")
    if len(rest) < nv + nf:
        raise MeshError(
            path, f"truncated: header declares {nv} vertices and {nf} faces, file has {len(rest)} data lines"
        )
    try:
        V = np.array([tok[:3] for _, tok in rest[:nv]], dtype=float).reshape(nv, 3)
    except ValueError:
        bad = next(n for n, tok in rest[:nv] if len(tok) < 3 or not _all_float(tok[:3]))
        raise MeshError(path, f"line {bad}: expected 3 vertex coordinates") from None
    # Colour and normal columns after x y z (COFF, NOFF) are ignored.
    groups: dict[int, list[list[int]]] = {}
    for no, tok in rest[nv : nv + nf]:
        try:
            d = int(tok[0])
            idx = [int(t) for t in tok[1 : 1 + d]]
        except ValueError:
            raise MeshError(path, f"line {no}: expected integer face indices, got {' '.join(tok)[:40]!r}") from None
        if d < 3 or len(idx) != d:
            raise MeshError(path, f"line {no}: face declares {d} vertices, has {len(idx)} (need >= 3)")
        _check_indices(path, f"line {no}", idx)
        groups.setdefault(d, []).append(idx)
    if len(rest) > nv + nf and nf > 0:
        extra = rest[nv + nf]
        raise MeshError(path, f"line {extra[0]}: more data than the header declares ({nv} vertices, {nf} faces)")
    return V, [np.array(g, dtype=np.int64) for _, g in sorted(groups.items())]


def _parse_plain_off(text: str, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]] | None:
    """The common OFF file at numpy's speed: ``OFF`` alone on the first line, the counts on the second, then
    exactly the declared vertex and triangle lines, no comment or blank line; else None.

    Anything else, and anything numpy's ``loadtxt`` refuses, goes to the line-by-line parser, which reads what
    this accepts to the same arrays (tests/test_mesh_io.py) and names any defect with its line. SHREC'11's and
    TOSCA's 681 files: 6.9 ms a file instead of 60.8.
    """
    if "#" in text:
        return None
    lines = text.splitlines()
    if len(lines) < 3 or lines[0].strip() != "OFF" or not all(map(str.strip, lines)):  # a blank line: the slow path
        return None
    counts = lines[1].split()
    if len(counts) != 3 or not all(c.isdigit() for c in counts[:2]):
        return None
    nv, nf = int(counts[0]), int(counts[1])
    if not (nv and nf) or len(lines) != 2 + nv + nf or (max_vertices is not None and nv > max_vertices):
        return None
    try:
        V = np.loadtxt(lines[2:2 + nv], dtype=float, usecols=(0, 1, 2), ndmin=2)
        F = np.loadtxt(lines[2 + nv:], dtype=np.int64, ndmin=2)
    except ValueError:
        return None
    if F.shape != (nf, 4) or np.any(F[:, 0] != 3) or F.min() <= -_INDEX_LIMIT:
        return None
    return V, [np.ascontiguousarray(F[:, 1:])]


def _parse_obj(path: Path, raw: bytes, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]]:
    text = raw.decode("utf-8-sig", "replace")
    verts: list[list[str]] = []
    groups: dict[int, list[list[int]]] = {}
    for no, line in enumerate(text.splitlines(), start=1):
        tok = line.split("#", 1)[0].split()
        if not tok:
            continue
        if tok[0] == "v":
            if len(tok) < 4 or not _all_float(tok[1:4]):
                raise MeshError(path, f"line {no}: expected 'v x y z'")
            verts.append(tok[1:4])
            if max_vertices is not None and len(verts) > max_vertices:
                raise MeshError(path, f"more than {max_vertices} vertices exceed the configured limit")
        elif tok[0] == "f":
            try:
                # OBJ indices are 1-based; negative ones count back from the last vertex read so far.
                idx = [int(t.split("/", 1)[0]) for t in tok[1:]]
            except ValueError:
                raise MeshError(path, f"line {no}: expected integer face indices") from None
            if len(idx) < 3 or 0 in idx:
                raise MeshError(path, f"line {no}: a face needs >= 3 nonzero 1-based indices")
            _check_indices(path, f"line {no}", idx)
            bad = [i for i in idx if i < 0 and -i > len(verts)]
            if bad:  # counted back from the vertices read so far, it names none of them
                raise MeshError(path, f"line {no}: face index {bad[0]} counts back past the first vertex ({len(verts)} "
                                      "vertices read before this line)")
            groups.setdefault(len(idx), []).append([i - 1 if i > 0 else len(verts) + i for i in idx])
    if not verts:
        raise MeshError(path, "no vertices ('v' lines)")
    V = np.array(verts, dtype=float)
    return V, [np.array(g, dtype=np.int64) for _, g in sorted(groups.items())]


def _parse_stl(path: Path, raw: bytes, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]]:
    # Binary STL: 80-byte header, uint32 count, 50 bytes per triangle; anything else is read as ASCII.
    m = int(np.frombuffer(raw, "<u4", 1, 80)[0]) if len(raw) >= 84 else -1
    if m >= 0 and 84 + 50 * m == len(raw):
        rec = np.frombuffer(raw, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), m, 84)
        corners = rec["v"].reshape(-1, 3).astype(float)
    else:
        text = raw.removeprefix(_BOM).decode("ascii", "replace")
        if not text.lstrip().lower().startswith("solid"):
            raise MeshError(path, "not an STL file (no 'solid' header, size does not match binary STL)")
        rows = []
        for no, line in enumerate(text.splitlines(), start=1):
            tok = line.split()
            if tok and tok[0].lower() == "vertex":
                if len(tok) < 4 or not _all_float(tok[1:4]):
                    raise MeshError(path, f"line {no}: expected 'vertex x y z'")
                rows.append(tok[1:4])
        if not rows or len(rows) % 3:
            if m >= 0 and "facet" not in text[:4096].lower():  # binary, its header starting with "solid"
                raise MeshError(path, f"a binary STL (its header starts with 'solid') of {m} triangles should have "
                                      f"{84 + 50 * m} bytes, has {len(raw)}: truncated or padded")
            raise MeshError(path, f"expected 3 vertices per facet, got {len(rows)} vertex lines")
        corners = np.array(rows, dtype=float)
    # STL repeats shared corners per triangle: merge exact duplicates to recover the connectivity.
    V, inverse = np.unique(corners, axis=0, return_inverse=True)
    if max_vertices is not None and len(V) > max_vertices:
        raise MeshError(path, f"{len(V)} vertices exceed the configured limit of {max_vertices}")
    return V, [inverse.reshape(-1, 3).astype(np.int64)]


def _check_indices(path: Path, where: str, idx: list[int]) -> None:
    # Only what int64 cannot hold stops here; indices past the vertex count are clean_mesh's to report.
    if max(idx) >= _INDEX_LIMIT or min(idx) <= -_INDEX_LIMIT:
        bad = str(next(i for i in idx if abs(i) >= _INDEX_LIMIT))
        raise MeshError(path, f"{where}: face index {bad if len(bad) <= 24 else bad[:21] + '...'} out of range")


def _all_float(tokens) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _parse_ply(path: Path, raw: bytes, max_vertices: int | None) -> tuple[np.ndarray, list[np.ndarray]]:
    raw = raw.removeprefix(_BOM)
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise MeshError(path, "not a PLY file (no 'ply' ... 'end_header' header)")
    body_start = raw.index(b"\n", end) + 1 if b"\n" in raw[end:] else len(raw)
    fmt, elements = None, []  # elements: [name, count, [(prop, dtype) or (prop, count dtype, item dtype)]]
    for no, line in enumerate(raw[:end].decode("ascii", "replace").splitlines(), start=1):
        tok = line.split()
        try:
            if not tok or tok[0] in ("ply", "comment", "obj_info"):
                continue
            if tok[0] == "format":
                fmt = {"ascii": "ascii", "binary_little_endian": "<", "binary_big_endian": ">"}[tok[1]]
            elif tok[0] == "element":
                if int(tok[2]) < 0:
                    raise MeshError(path, f"header line {no}: negative element count {tok[2][:20]}")
                if any(e[0] == tok[1] for e in elements):
                    raise MeshError(path, f"header line {no}: element {tok[1][:20]!r} declared twice")
                elements.append([tok[1], int(tok[2]), []])
            elif tok[0] == "property" and tok[1] == "list":
                if _PLY_TYPES[tok[2]][0] == "f":
                    raise MeshError(path, f"header line {no}: PLY list count type must be an integer type, "
                                          f"got {tok[2]!r}")
                elements[-1][2].append((tok[4], _PLY_TYPES[tok[2]], _PLY_TYPES[tok[3]]))
            elif tok[0] == "property":
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise KeyError(tok[0])
        except (KeyError, IndexError, ValueError):
            raise MeshError(path, f"header line {no}: cannot parse {line.strip()[:40]!r}") from None
    if fmt is None:
        raise MeshError(path, "PLY header has no format line")
    counts = {name: n for name, n, _ in elements}
    if "vertex" not in counts or "face" not in counts:
        raise MeshError(path, "PLY file needs 'vertex' and 'face' elements")
    if max_vertices is not None and counts["vertex"] > max_vertices:
        raise MeshError(path, f"{counts['vertex']} vertices exceed the configured limit of {max_vertices}")
    body = raw[body_start:]
    reader = _PlyAscii(path, body) if fmt == "ascii" else _PlyBinary(path, body, fmt)
    V, faces = None, []
    for name, n, props in elements:
        # Records without properties take no bytes: skipped, whatever their count, with no row built.
        rows = reader.element(name, n, props) if props else []
        if name == "vertex":
            names = [p[0] for p in props]
            if not {"x", "y", "z"} <= set(names):
                raise MeshError(path, "PLY vertex element lacks x, y or z")
            V = np.array([[r[names.index(c)] for c in "xyz"] for r in rows], dtype=float).reshape(-1, 3)
        elif name == "face":
            # The index list by its usual names, else the first list (a face may also carry texcoord lists).
            lists = [(p[0] not in ("vertex_indices", "vertex_index"), i) for i, p in enumerate(props) if len(p) == 3]
            if not lists:
                raise MeshError(path, "PLY face element has no index list")
            i = min(lists)[1]
            if props[i][2][0] == "f":
                raise MeshError(path, f"PLY face index list {props[i][0]!r} has float items (need an integer type)")
            faces = [r[i] for r in rows]
    groups: dict[int, list] = {}
    for no, f in enumerate(faces):
        if len(f) < 3:
            raise MeshError(path, f"face {no} has {len(f)} vertices (need >= 3)")
        _check_indices(path, f"PLY face {no}", f)
        groups.setdefault(len(f), []).append(f)
    return V, [np.array(g, dtype=np.int64) for _, g in sorted(groups.items())]


class _PlyAscii:
    def __init__(self, path: Path, body: bytes):
        self.path, self.tokens, self.pos = path, body.decode("ascii", "replace").split(), 0

    def _take(self, dtype: str):
        if self.pos >= len(self.tokens):
            raise MeshError(self.path, "truncated PLY body")
        tok = self.tokens[self.pos]
        self.pos += 1
        try:
            return float(tok) if dtype[0] == "f" else int(tok)
        except ValueError:
            raise MeshError(self.path, f"PLY body: expected a number, got {tok[:20]!r}") from None

    def element(self, name: str, n: int, props) -> list:
        # Each property takes at least one token, so the tokens left bound the count before any row is built.
        left = len(self.tokens) - self.pos
        if n * len(props) > left:
            raise MeshError(self.path, f"truncated PLY body: {n} {name} records need at least {n * len(props)} "
                                       f"numbers, {left} left")
        rows = []
        for _ in range(n):
            row = []
            for p in props:
                if len(p) == 3:
                    m = self._take(p[1])
                    if not 0 <= m <= 1000:
                        raise MeshError(self.path, f"PLY body: list length {m} out of range")
                    row.append([self._take(p[2]) for _ in range(m)])
                else:
                    row.append(self._take(p[1]))
            rows.append(row)
        return rows


class _PlyBinary:
    def __init__(self, path: Path, body: bytes, order: str):
        self.path, self.body, self.pos, self.order = path, body, 0, order

    def _take(self, dtype, count: int = 1) -> np.ndarray:
        dt = np.dtype(self.order + dtype) if isinstance(dtype, str) else dtype
        end = self.pos + dt.itemsize * count
        if count < 0 or end > len(self.body):
            raise MeshError(self.path, "truncated PLY body")
        out = np.frombuffer(self.body, dt, count, self.pos)
        self.pos = end
        return out

    def element(self, name: str, n: int, props) -> list:
        # A record holds at least its scalars and list counts, so the bytes left bound the count up front.
        least, left = n * sum(np.dtype(p[1]).itemsize for p in props), len(self.body) - self.pos
        if least > left:
            raise MeshError(self.path, f"truncated PLY body: {n} {name} records need at least {least} bytes, "
                                       f"{left} left")
        if all(len(p) == 2 for p in props):  # fixed-size records: one read
            dt = np.dtype([(f"p{i}", self.order + p[1]) for i, p in enumerate(props)])
            return [list(r) for r in self._take(dt, n).tolist()]
        rows = []
        for _ in range(n):
            row = []
            for p in props:
                if len(p) == 3:
                    m = int(self._take(p[1])[0])
                    if m < 0:
                        raise MeshError(self.path, f"PLY body: list length {m} out of range")
                    row.append(self._take(p[2], m).tolist())
                else:
                    row.append(self._take(p[1])[0].item())
            rows.append(row)
        return rows


def write_ply(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write a binary little-endian PLY (float32 positions, int32 triangles), optionally with per-vertex RGB
    colours ((n, 3) uint8), atomically. Half the size of ASCII at 9.4k vertices (~0.39 MB against ~0.8)."""
    path = Path(path)
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {len(V)}", "property float x",
             "property float y", "property float z"]
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    lines += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    verts = np.empty(len(V), dtype=fields)
    for i, c in enumerate("xyz"):
        verts[c] = V[:, i]
    if colors is not None:
        for i, c in enumerate(("red", "green", "blue")):
            verts[c] = colors[:, i]
    faces = np.empty(len(F), dtype=[("count", "u1"), ("v", "<i4", (3,))])
    faces["count"], faces["v"] = 3, F
    with replacing(path) as tmp:
        tmp.write_bytes(("\n".join(lines) + "\n").encode("ascii") + verts.tobytes() + faces.tobytes())


def discover(paths: list[str | os.PathLike], exclude: tuple[str | os.PathLike, ...] = ()) -> list[tuple[str, Path]]:
    """Mesh files under the given files or folders, as sorted (mesh id, path) pairs.

    A file's id is its stem; a file found in a folder has its path relative to that folder, without suffix,
    as id (``cat-poses/0001``). Hidden files and folders are skipped, and so are owks work folders (a folder
    holding the marker file :data:`~owks_cli.io.store.MARKER`) and the folders in ``exclude`` (the work folder
    of the command, which may have no marker yet) and what they hold.

    Raises
    ------
    MeshError
        A path that does not exist, a file with another suffix, a folder without meshes, or two meshes
        with the same id.
    """
    found: dict[str, Path] = {}
    for p in map(Path, paths):
        if p.is_dir():
            # owks' own work folders (their marker file) hold artefacts and keypoint exports, never input meshes
            work = {m.parent for m in p.rglob(MARKER)} | {Path(os.path.abspath(e)) for e in exclude}
            items = [
                (f.relative_to(p).with_suffix("").as_posix(), f)
                for f in sorted(p.rglob("*"))
                # Anything but a real folder is kept (a broken or looping link, a FIFO, a device), so that
                # reading it fails loudly instead of the mesh vanishing.
                if (f.is_symlink() or not f.is_dir()) and f.suffix.lower() in SUFFIXES
                and not any(part.startswith(".") for part in f.relative_to(p).parts)
                and not any(parent in work for parent in Path(os.path.abspath(f)).parents)
            ]
            if not items:
                raise MeshError(p, f"folder contains no {'/'.join(s[1:].upper() for s in SUFFIXES)} meshes")
        elif os.path.lexists(p):
            if p.suffix.lower() not in SUFFIXES:
                raise MeshError(p, f"unsupported suffix {p.suffix!r} (expected one of {', '.join(SUFFIXES)})")
            items = [(p.stem, p)]
        else:
            raise MeshError(p, "no such file or folder")
        for mesh_id, f in items:
            # realpath, not Path.resolve: a symlink loop raises there (RuntimeError) and is read_mesh's to report.
            if mesh_id in found and os.path.realpath(found[mesh_id]) != os.path.realpath(f):
                raise MeshError(f, f"mesh id {mesh_id!r} also used by {found[mesh_id]}")
            found[mesh_id] = f
    return sorted(found.items())
