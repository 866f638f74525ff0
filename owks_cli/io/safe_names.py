"""Names that become paths: mesh ids, class names and optimization targets, checked before any work.

owks refuses an unsafe name (one clear line, exit 2) rather than mapping it to another file name: a
refused name is visible and fixable in the user's data, while a silent mapping would make artefact names
differ from the names in the user's labels. A name is safe when it is one path component that cannot
leave or alias its folder: not empty, not ``.``/``..``, no ``/`` or ``\\``, no control characters, not
hidden (a leading ``.`` is what owks' temporary files use), at most 200 bytes (file systems stop at 255,
and owks adds prefixes and suffixes). Class names also may not be one of :data:`RESERVED`, the targets
owks tunes for itself.
"""

from __future__ import annotations

import os
import unicodedata
from pathlib import Path

from owks_cli.errors import ArtefactError, ConfigError

#: Optimization targets owks names itself; a class may not take these names.
RESERVED = ("global", "global-discriminative")

MAX_BYTES = 200


def name_defect(name: str) -> str | None:
    """Why ``name`` cannot be one path component of owks' work folder, or None when it can."""
    if not isinstance(name, str) or not name:
        return "is empty"
    if name in (".", ".."):
        return "is a relative folder reference"
    if "/" in name or "\\" in name:
        return "contains a path separator"
    if any(unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp") for ch in name):
        return "contains a control character"
    if name.startswith("."):
        return "starts with '.'"
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:  # file-name bytes that are not UTF-8 (Python's surrogate escapes)
        return "is not valid UTF-8 text"
    if len(name.encode("utf-8", "surrogatepass")) > MAX_BYTES:
        return f"is longer than {MAX_BYTES} bytes"
    return None


def check_class_name(name: str, source: str) -> str:
    """Return ``name`` when it is a safe, unreserved class name, else raise ConfigError naming ``source``."""
    defect = name_defect(name)
    if defect is None and name in RESERVED:
        defect = f"is reserved by owks for its own targets ({', '.join(RESERVED)})"
    if defect is not None:
        raise ConfigError(f"{source}: class name {name!r} {defect}; rename the class")
    return name


def check_mesh_id(mesh_id: str, source: str) -> str:
    """Return ``mesh_id`` (``/``-separated components) when every component is safe, else raise ConfigError."""
    for part in mesh_id.split("/"):
        defect = name_defect(part)
        if defect is not None:
            raise ConfigError(f"{source}: mesh id {mesh_id!r} cannot name an artefact folder: component "
                              f"{part!r} {defect}; rename the file")
    return mesh_id


def inside(workdir: str | os.PathLike, *parts: str) -> Path:
    """``workdir/parts...``, refused (ArtefactError) unless it stays inside ``workdir``, lexically and once
    symbolic links are resolved (a link ``W/keypoints -> /elsewhere`` must not take owks' files out of W).

    The last line of defence behind the name checks: every path owks builds from a name goes through here.
    """
    base = os.path.normpath(os.path.abspath(workdir))
    target = os.path.normpath(os.path.join(base, *parts))
    if os.path.commonpath([base, target]) != base or target == base:
        raise ArtefactError(f"{os.path.join(*parts)!r}: refused, it would be written outside the work folder {base}")
    real_base, real_target = os.path.realpath(base), os.path.realpath(target)
    if os.path.commonpath([real_base, real_target]) != real_base:
        raise ArtefactError(f"{target}: refused, a symbolic link takes it outside the work folder {base} (to "
                            f"{real_target}): remove the link")
    return Path(workdir).joinpath(*parts)
