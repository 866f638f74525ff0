"""Batch bookkeeping: collect per-mesh outcomes, print the closing summary, decide the exit status."""

from __future__ import annotations

from collections import Counter, defaultdict
from typing import Iterable

import typer

from .stages.common import Outcome


STAGE_ORDER = ("laplacian", "eigen", "describe", "optimize", "retrieve", "evaluate")


class Summary:
    """Outcomes of a batch, grouped by stage."""

    def __init__(self) -> None:
        self._by_key: dict[tuple[str, str], Outcome] = {}

    @property
    def outcomes(self) -> list[Outcome]:
        return list(self._by_key.values())

    def add(self, outcomes: Iterable[Outcome]) -> None:
        """Record outcomes; a later stage re-checking a parent counts once, the most telling status kept."""
        rank = {"reused": 0, "built": 1, "failed": 2}
        for o in outcomes:
            key = (o.mesh_id, o.stage)
            if key not in self._by_key or rank[o.status] > rank[self._by_key[key].status]:
                self._by_key[key] = o

    def failed_ids(self) -> set[str]:
        return {o.mesh_id for o in self.outcomes if o.status == "failed"}

    def print(self, debug: bool = False) -> None:
        by_stage: dict[str, Counter] = defaultdict(Counter)
        seconds: dict[str, float] = defaultdict(float)
        for o in self.outcomes:
            by_stage[o.stage][o.status] += 1
            seconds[o.stage] += o.seconds
        for stage in sorted(by_stage, key=lambda s: STAGE_ORDER.index(s) if s in STAGE_ORDER else 99):
            c = by_stage[stage]
            typer.echo(f"{stage:>10}: {c['built']} built, {c['reused']} reused, {c['failed']} failed"
                       f" ({seconds[stage]:.1f} s of work)", err=True)
        for o in self.outcomes:
            for note in o.notes:
                typer.echo(f"  note {o.mesh_id}: {note}", err=True)
        failed = [o for o in self.outcomes if o.status == "failed"]
        if failed:
            typer.secho(f"{len(failed)} failed:", err=True, fg="red")
            for o in failed:
                typer.echo(f"  {o.mesh_id}: {o.message}", err=True)
                if debug and o.detail:
                    typer.echo(o.detail, err=True)
