"""What every per-mesh stage shares: where artefacts live, outcomes, the reuse-or-build step."""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from owks_cli.errors import ArtefactError, OwksError
from owks_cli.io.artefacts import Artefact, artefact_key, older_schema, read_artefact, write_artefact
from owks_cli.io.keys import SCHEMA_VERSIONS


@dataclass
class Outcome:
    """What one stage did for one mesh: status is "built", "reused" or "failed"."""

    mesh_id: str
    stage: str
    status: str
    seconds: float = 0.0
    message: str = ""
    notes: list[str] = field(default_factory=list)
    detail: str = ""  # traceback of an unexpected error, shown with --debug


def ensure(
    path: Path,
    stage: str,
    key: str,
    build: Callable[[], tuple[dict[str, Any], dict[str, Any]]],
    params: dict,
    outcomes: list[Outcome],
    mesh_id: str,
    source: str | os.PathLike,
    only: tuple[str, ...] | None = None,
    check: Callable[[Artefact], object] | None = None,
) -> dict[str, Any]:
    """Reuse the artefact at ``path`` when its key matches and it reads back whole (``only``: these datasets of it,
    verified as :func:`read_artefact` verifies them), else build and write it (naming ``mesh_id`` and its ``source``
    file in its attributes).

    ``build`` returns (datasets, info); the artefact is verified on reuse (see read_artefact, then ``check``, which
    raises ArtefactError where it disagrees with what else is known of the mesh), so that a corrupt file is rebuilt,
    never used. Appends an Outcome; returns the artefact (as read back, or as built:
    datasets, and ``attrs`` with key, params and info), so that callers need not read it again.
    """
    found = artefact_key(path, stage)
    problem = "replaced an unreadable artefact" if found is None and path.exists() else ""
    old = older_schema(path, stage) if problem else None
    if old is not None:
        problem = f"rebuilt: written by an older owks ({stage} schema {old}, now {SCHEMA_VERSIONS[stage]})"
    if found == key:
        try:
            found_data = read_artefact(path, stage, key=key, only=only)
            if check is not None:
                check(found_data)
            outcomes.append(Outcome(mesh_id, stage, "reused"))
            return found_data
        except ArtefactError as exc:
            problem = f"replaced a corrupt artefact ({exc})"
    t0 = time.perf_counter()
    try:
        datasets, info = build()
    except Exception as exc:
        exc.owks_stage = stage  # so that the batch summary names the stage that failed
        raise
    info = dict(info, seconds=round(time.perf_counter() - t0, 6))
    write_artefact(path, stage, key, datasets, params=params, info=info,
                   subject={"mesh_id": mesh_id, "source": os.fspath(source)})
    datasets = Artefact(datasets)
    datasets.attrs = {"key": key, "params": params, "info": info}
    out = Outcome(mesh_id, stage, "built", seconds=info["seconds"])
    if problem:
        out.notes.append(problem)
    out.notes.extend(info.get("repairs", []) + info.get("warnings", []))
    outcomes.append(out)
    return datasets


def guarded(stage: str, mesh_id: str, source: str, work: Callable[[list[Outcome]], None]) -> list[Outcome]:
    """Run ``work`` for one mesh; turn any error into a failed Outcome so that a batch goes on.

    Expected errors (OwksError) keep their one-line message, prefixed with the source file when they do not
    name it already; anything else is reported as an internal error with its traceback kept for ``--debug``.
    """
    outcomes: list[Outcome] = []
    t0 = time.perf_counter()
    try:
        work(outcomes)
    except OwksError as exc:
        message = str(exc) if source in str(exc) else f"{source}: {exc}"
        outcomes.append(Outcome(mesh_id, getattr(exc, "owks_stage", stage), "failed", time.perf_counter() - t0,
                                message))
    except Exception as exc:  # noqa: BLE001 - reported, never swallowed: the batch summary lists it
        outcomes.append(
            Outcome(mesh_id, getattr(exc, "owks_stage", stage), "failed", time.perf_counter() - t0,
                    f"internal error {type(exc).__name__}: {exc}", detail=traceback.format_exc())
        )
    return outcomes
