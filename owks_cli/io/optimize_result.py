"""An optimization result: ``W/optimize/<subset>/<target>.json``, verified against its ``.h5`` trace."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from owks_cli.errors import ArtefactError
from owks_cli.io.artefacts import read_artefact


def read_optimize_result(json_path: str | os.PathLike, key: str | None = None) -> dict:
    """A verified optimization result: the JSON, equal to the provenance of its verified ``.h5`` trace.

    Raises
    ------
    ArtefactError
        Unreadable or malformed JSON, a trace that is missing, corrupt, of another schema or another run,
        a JSON that differs from its trace (edited), ``alpha_opt`` not a finite number > 0, or (with
        ``key``) a result made for other shapes or parameters.
    """
    json_path = Path(json_path)
    try:
        summary = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ArtefactError(f"{json_path}: not a readable optimize result ({exc})") from None
    if not isinstance(summary, dict):
        raise ArtefactError(f"{json_path}: expected a JSON object, got {type(summary).__name__}")
    trace = read_artefact(json_path.with_suffix(".h5"), "optimize", require=("gbest", "best_fitness"))
    if key is not None and trace.attrs["key"] != key:
        raise ArtefactError(f"{json_path}: stale (made for other shapes or parameters)")
    if {k: v for k, v in summary.items() if k != "members"} != trace.attrs["info"] or \
            summary.get("members") != trace.attrs["params"].get("members"):
        raise ArtefactError(f"{json_path}: differs from its trace {json_path.with_suffix('.h5').name} "
                            "(edited, or of another run)")
    alpha = summary.get("alpha_opt")
    if not isinstance(alpha, (int, float)) or isinstance(alpha, bool) or not math.isfinite(alpha) or alpha <= 0:
        raise ArtefactError(f"{json_path}: alpha_opt expected a finite number > 0, got {str(alpha)[:40]}")
    return summary
