"""Class labels of shapes (Princeton Shape Benchmark ``.cla`` files, folders, file names) and splits.

The ``.cla`` format (PSB, also used by SHREC'15)::

    PSB 1
    <n_classes> <n_models>
    <class name> <parent class name or 0> <n>
    <model id>            (n lines)
    ...

Blank lines may appear anywhere. Classes with n = 0 (inner nodes of a hierarchy) are allowed.
"""

from __future__ import annotations

import re
from collections import Counter
from numbers import Real
from pathlib import Path, PurePosixPath
from typing import Sequence

import numpy as np

from owks_cli.errors import ConfigError, ParameterError
from owks_cli.io.atomic import write_text
from owks_cli.io.safe_names import check_class_name

#: Letters are Unicode letters (``café``, ``日本``): an ASCII-only rule once made ``café_0`` and ``cafè_0`` one
#: class.
_NAME_RULE = re.compile(r"[\W\d_]*([^\W\d_]+)")
_TRAILING_INT = re.compile(r"[A-Za-z_\-]*(\d+)")


def read_cla(path) -> dict[str, str]:
    """Parse a PSB ``.cla`` file into ``{model id: class name}`` (ids and names as written).

    Raises
    ------
    ConfigError
        ``"<file>:<line>: <defect>"`` for a malformed file: bad header or counts, a class line without
        three fields, a missing or repeated model id, totals that disagree with the second line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read class file: {exc}") from None
    lines = [(no, line.split()) for no, line in enumerate(text.splitlines(), start=1) if line.strip()]

    def fail(no: int, defect: str):
        raise ConfigError(f"{path}:{no}: {defect}")

    last = len(text.splitlines()) or 1
    if not lines:
        fail(1, "expected header 'PSB 1', got an empty file")
    if lines[0][1] != ["PSB", "1"]:
        fail(lines[0][0], f"expected header 'PSB 1', got {' '.join(lines[0][1])!r}")
    if len(lines) < 2:
        fail(last, "expected '<n_classes> <n_models>', reached end of file")
    no, tok = lines[1]
    if len(tok) != 2 or not all(t.isdigit() for t in tok):
        fail(no, f"expected '<n_classes> <n_models>' (two non-negative integers), got {' '.join(tok)!r}")
    n_classes, n_models = int(tok[0]), int(tok[1])

    labels: dict[str, str] = {}
    pos = 2
    for c in range(n_classes):
        if pos >= len(lines):
            fail(last, f"expected {n_classes} classes, reached end of file after {c}")
        no, tok = lines[pos]
        pos += 1
        if len(tok) != 3 or not tok[2].isdigit():
            fail(no, f"expected '<class name> <parent> <n_models>', got {' '.join(tok)!r}")
        name, n = tok[0], int(tok[2])
        for k in range(n):
            if pos >= len(lines):
                fail(last, f"class {name!r} declares {n} models, reached end of file after {k}")
            no, tok = lines[pos]
            pos += 1
            if len(tok) != 1:
                fail(no, f"expected one model id of class {name!r}, got {' '.join(tok)!r}")
            if tok[0] in labels:
                fail(no, f"model {tok[0]!r} listed again (already in class {labels[tok[0]]!r})")
            labels[tok[0]] = name
    if pos < len(lines):
        fail(lines[pos][0], f"unexpected content after the {n_classes} declared classes: {' '.join(lines[pos][1])!r}")
    if len(labels) != n_models:
        fail(lines[1][0], f"header declares {n_models} models, the classes list {len(labels)}")
    return labels


def read_labels_file(path) -> dict[str, str]:
    """Classes of meshes from a PSB ``.cla`` file (by its suffix) or a two-column ``FILE<TAB>CLASS`` TSV (blank
    lines and lines starting with ``#`` skipped): ``{mesh name or id: class}``.

    Raises
    ------
    ConfigError
        An unreadable file, or ``"<file>:<line>: <defect>"``: a line without two tab-separated fields, an empty
        name or class, a name given twice.
    """
    path = Path(path)
    if path.suffix.lower() == ".cla":
        return read_cla(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read labels file: {exc}") from None
    out: dict[str, str] = {}
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split("\t")]
        if len(fields) != 2 or not all(fields):
            raise ConfigError(f"{path}:{no}: expected FILE<TAB>CLASS, got {line[:80]!r}")
        if fields[0] in out:
            raise ConfigError(f"{path}:{no}: {fields[0]!r} given twice")
        check_class_name(fields[1], f"{path}:{no}")
        out[fields[0]] = fields[1]
    return out


def write_cla(path, labels: dict[str, str]) -> Path:
    """Write ``{model id: class name}`` as a flat PSB ``.cla`` file (parent 0), atomically.

    Classes appear in order of first appearance in ``labels``, models in ``labels``' order.
    """
    by_class: dict[str, list[str]] = {}
    for mid, name in labels.items():
        for what, s in (("model id", mid), ("class name", name)):
            if not isinstance(s, str) or not s or any(ch.isspace() for ch in s):
                raise ParameterError(f"labels: expected a non-empty {what} without whitespace, got {s!r}")
        by_class.setdefault(name, []).append(mid)
    out = [f"PSB 1\n{len(by_class)} {len(labels)}\n"]
    for name, ids in by_class.items():
        out.append(f"\n{name} 0 {len(ids)}\n" + "".join(f"{i}\n" for i in ids))
    return write_text(path, "".join(out))


def _stem(mesh_id: str) -> str:
    """The last path component without its extension (``a/b/cat10.off`` -> ``cat10``)."""
    return PurePosixPath(str(mesh_id).replace("\\", "/")).stem


def label_from_name(mesh_id: str) -> str:
    """The name rule: the first run of (Unicode) letters of the file's stem, lower-cased.

    Leading non-letters (a numeric prefix, underscores, hyphens) are skipped: ``cat10`` -> ``cat``,
    ``8_gorilla_03`` -> ``gorilla``, ``centaur0`` -> ``centaur``, ``David_3`` -> ``david``, ``café_1`` -> ``café``,
    ``日本0`` -> ``日本``.
    """
    m = _NAME_RULE.match(_stem(mesh_id))
    if m is None:
        raise ParameterError(f"mesh_id: expected a file name containing letters, got {mesh_id!r}")
    return m.group(1).lower()


def _cla_candidates(mesh_id: str) -> list[str]:
    """Keys tried, in order, to find a shape in a ``.cla`` mapping."""
    stem = _stem(mesh_id)
    keys = [mesh_id, stem]
    m = _TRAILING_INT.fullmatch(stem)
    if m:
        keys += [m.group(1), str(int(m.group(1)))]
    return keys


def infer_labels(ids: Sequence[str], cla: dict[str, str] | None = None) -> tuple[list[str], str]:
    """Class label of each shape id and the rule used: ``"cla"``, ``"folder"`` or ``"name"``.

    - ``cla`` given: each id is looked up as written, then as its file stem (``shapes/T12.off`` ->
      ``T12``), then, when the stem is letters followed by digits, as those digits (``12``) and as
      their integer value without leading zeros; ``cla`` keys made of digits also match by integer value
      (``0012``). The first match wins.
    - else, when every id has a parent folder (``cat-poses/0001``): the immediate folder name, as written.
    - else, when no id has one, the name rule, :func:`label_from_name`; a mixture is refused (one stray file
      beside the class folders would otherwise switch every shape to the name rule).

    Raises
    ------
    ConfigError
        When ``cla`` lacks some ids (the message lists up to 5), or some ids have a folder and others not.
    """
    ids = [str(i) for i in ids]
    if not ids:
        raise ParameterError("ids: expected at least one shape id, got none")
    if cla is not None:
        lookup = dict(cla)
        for key, name in cla.items():
            if key.isdigit():
                lookup.setdefault(str(int(key)), name)
        labels, missing = [], []
        for mid in ids:
            hit = next((lookup[k] for k in _cla_candidates(mid) if k in lookup), None)
            if hit is None:
                missing.append(mid)
            else:
                labels.append(hit)
        if missing:
            more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            raise ConfigError(
                f"class file: no class for {len(missing)} of {len(ids)} shapes: {', '.join(missing[:5])}{more}"
            )
        return labels, "cla"
    parents = [PurePosixPath(mid.replace("\\", "/")).parent for mid in ids]
    loose = [mid for mid, p in zip(ids, parents) if p == PurePosixPath(".")]
    if not loose:
        return [p.name for p in parents], "folder"
    if len(loose) < len(ids):
        raise ConfigError(f"labels: {len(ids) - len(loose)} meshes are in class folders and {len(loose)} are not "
                          f"(e.g. {loose[0]}): move them into class folders, or give the classes in a .cla file "
                          "(labels.cla)")
    return [label_from_name(mid) for mid in ids], "name"


def train_test_split(labels: Sequence[str], train_fraction: float = 0.5, seed=0) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split by shape within each class; returns sorted (train_idx, test_idx) int arrays.

    A class of size n >= 2 gets ``floor(train_fraction * n + 0.5)`` training shapes (halves round up),
    kept within [1, n - 1]; a class of one goes to training. Classes are drawn in sorted order of their
    names from one ``numpy.random.default_rng(seed)``, so the split depends only on the labels and seed.
    """
    if isinstance(train_fraction, bool) or not isinstance(train_fraction, Real) or not 0.0 <= train_fraction <= 1.0:
        raise ParameterError(f"train_fraction: expected a number in [0, 1], got {train_fraction!r}")
    labels = list(labels)
    rng = np.random.default_rng(seed)
    train: list[int] = []
    for name in sorted(Counter(labels)):
        members = np.array([i for i, lab in enumerate(labels) if lab == name])
        n = len(members)
        k = n if n == 1 else min(max(int(np.floor(train_fraction * n + 0.5)), 1), n - 1)
        train.extend(rng.permutation(members)[:k].tolist())
    train_idx = np.array(sorted(train), dtype=np.intp)
    test_idx = np.setdiff1d(np.arange(len(labels), dtype=np.intp), train_idx)
    return train_idx, test_idx
